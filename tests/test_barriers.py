"""Contract tests for every barrier family: shapes, derivatives, properness, the band."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

import jointshield as js
from jointshield.barriers import Barrier

FAMILIES: list[Barrier] = [
    js.Arcsin(),
    js.Atanh(),
    js.Log(),
    js.Banded(0.05),
    js.Banded(0.2),
    js.Banded(0.5),
    js.Banded(1.0),
]
IDS = [repr(b) for b in FAMILIES]
BANDED = [b for b in FAMILIES if isinstance(b, js.Banded)]

# Interior grid, away from the limits where finite differences lose accuracy.
S = np.linspace(-0.98, 0.98, 1961)
H = 1e-6


def _fd(fun, x: np.ndarray, h: float = H) -> np.ndarray:
    return (fun(x + h) - fun(x - h)) / (2.0 * h)


@pytest.mark.parametrize("barrier", FAMILIES, ids=IDS)
def test_shapes_and_dtype(barrier: Barrier) -> None:
    for shape in [(), (5,), (3, 4), (2, 1, 3)]:
        s = np.random.default_rng(0).uniform(-0.9, 0.9, size=shape)
        out = barrier.derivatives(s)
        assert len(out) == 3
        for arr in out:
            assert np.shape(arr) == shape
            assert np.asarray(arr).dtype == np.float64
            assert np.all(np.isfinite(arr))
    assert np.shape(barrier.value(np.zeros(7))) == (7,)


@pytest.mark.parametrize("barrier", FAMILIES, ids=IDS)
def test_vectorised_equals_elementwise(barrier: Barrier) -> None:
    s = np.random.default_rng(1).uniform(-0.999, 0.999, size=(4, 6))
    batch = barrier.derivatives(s)
    for idx in np.ndindex(s.shape):
        single = barrier.derivatives(float(s[idx]))
        for k in range(3):
            assert float(single[k]) == pytest.approx(float(batch[k][idx]), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("barrier", FAMILIES, ids=IDS)
def test_first_derivative_matches_finite_differences(barrier: Barrier) -> None:
    _, d1, _ = barrier.derivatives(S)
    fd = _fd(barrier.value, S)
    np.testing.assert_allclose(d1, fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("barrier", FAMILIES, ids=IDS)
def test_second_derivative_matches_finite_differences(barrier: Barrier) -> None:
    # φ'' of a banded map grows like √σ from the band edge, so a difference quotient that
    # straddles the edge is off by ~√H; those few points are left out.
    s = S
    if isinstance(barrier, js.Banded):
        s = S[np.abs(np.abs(S) - (1.0 - float(barrier.width))) > 1e-4]
    _, _, d2 = barrier.derivatives(s)
    fd = _fd(lambda x: barrier.derivatives(x)[1], s)
    np.testing.assert_allclose(d2, fd, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("barrier", FAMILIES, ids=IDS)
def test_metric_term_grows_at_the_limits(barrier: Barrier) -> None:
    # Every family makes φ'² (the added metric term) blow up at |s| -> 1.
    for sign in (-1.0, 1.0):
        d1 = barrier.derivatives(sign * (1.0 - np.array([1e-3, 1e-6, 1e-9])))[1]
        assert np.all(np.diff(np.abs(d1)) > 0.0)
        assert abs(d1[-1]) > 1e3


@pytest.mark.parametrize("barrier", FAMILIES, ids=IDS)
def test_proper_flag_matches_growth_at_the_limits(barrier: Barrier) -> None:
    # Proper maps diverge like -log(1 - |s|): each three decades closer to the limit add the same
    # amount to |φ|. A bounded map (arcsin) adds less and less: the increments shrink like √ε.
    for sign in (-1.0, 1.0):
        vals = np.abs(barrier.value(sign * (1.0 - np.array([1e-6, 1e-9, 1e-12]))))
        first, second = vals[1] - vals[0], vals[2] - vals[1]
        ratio = second / first
        if barrier.proper:
            assert ratio == pytest.approx(1.0, abs=1e-3)
            assert second > 0.1
        else:
            assert ratio < 0.1
            assert np.all(vals <= np.pi / 2 + 1e-12)


def test_arcsin_is_bounded_by_half_pi_and_not_proper() -> None:
    b = js.Arcsin()
    assert b.proper is False
    s = 1.0 - np.logspace(-15, -1, 50)
    assert np.all(np.abs(b.value(s)) < np.pi / 2)
    assert np.all(np.abs(b.value(-s)) < np.pi / 2)
    assert b.value(1.0 - 1e-15) == pytest.approx(np.pi / 2, abs=1e-7)


@pytest.mark.parametrize("barrier", [js.Atanh(), js.Log()], ids=["Atanh", "Log"])
def test_unbanded_proper_maps_are_large_near_the_limit(barrier: Barrier) -> None:
    assert barrier.proper
    assert abs(float(barrier.value(1.0 - 1e-12))) > 10.0
    assert abs(float(barrier.value(-1.0 + 1e-12))) > 10.0


@pytest.mark.parametrize("barrier", [js.Atanh(), js.Log(), js.Arcsin()], ids=["Atanh", "Log", "Arcsin"])
def test_closed_forms(barrier: Barrier) -> None:
    s = np.linspace(-0.95, 0.95, 39)
    expected = {"Atanh": np.arctanh(s), "Log": -np.log(1.0 - s * s), "Arcsin": np.arcsin(s)}[type(barrier).__name__]
    np.testing.assert_allclose(barrier.value(s), expected, rtol=1e-14, atol=1e-15)


@pytest.mark.parametrize("barrier", BANDED, ids=[repr(b) for b in BANDED])
def test_banded_is_exactly_zero_outside_the_band(barrier: js.Banded) -> None:
    width = float(barrier.width)
    s = np.linspace(-(1.0 - width), 1.0 - width, 1001)
    for arr in barrier.derivatives(s):
        assert np.all(arr == 0.0)
    assert not np.any(barrier.active(s))
    inside = np.array([1.0 - 0.5 * width, -(1.0 - 0.5 * width)])
    assert np.all(barrier.active(inside))
    assert np.all(barrier.derivatives(inside)[0] > 0.0)


@pytest.mark.parametrize("barrier", BANDED, ids=[repr(b) for b in BANDED])
def test_banded_is_c2_at_the_band_edge(barrier: js.Banded) -> None:
    width = float(barrier.width)
    edge = 1.0 - width
    for sign in (-1.0, 1.0):
        # Inside the band the three go to zero as the edge is approached, with the leading
        # terms of the profile: P ≈ 0.8 σ^{5/2}, P' ≈ 2 σ^{3/2}, P'' ≈ 3 σ^{1/2}.
        sigma = np.array([1e-4, 1e-6, 1e-8, 1e-10])
        f, d1, d2 = barrier.derivatives(sign * (edge + sigma * width))
        np.testing.assert_allclose(f, width * 0.8 * sigma**2.5, rtol=1e-3, atol=1e-20)
        np.testing.assert_allclose(d1, sign * 2.0 * sigma**1.5, rtol=1e-3)
        np.testing.assert_allclose(d2, 3.0 * np.sqrt(sigma) / width, rtol=1e-3)
        assert abs(d2[-1]) < 1e-4 / width
        # Just outside (when there is an outside): exactly zero.
        outside = edge - sigma * width
        for arr in barrier.derivatives(sign * outside[outside >= 0.0]):
            assert np.all(arr == 0.0)


def test_banded_per_joint_widths_broadcast() -> None:
    widths = np.array([0.1, 0.3, 0.6])
    b = js.Banded(widths)
    s = np.array([0.85, 0.85, 0.85])
    f, d1, d2 = b.derivatives(s)
    for i, w in enumerate(widths):
        fi, d1i, d2i = js.Banded(float(w)).derivatives(s[i])
        assert (f[i], d1[i], d2[i]) == (fi, d1i, d2i)
    assert f[0] == 0.0 and f[1] > 0.0 and f[2] > 0.0


def test_banded_is_even_with_odd_slope() -> None:
    b = js.Banded(0.3)
    s = np.linspace(0.0, 0.999, 101)
    fp, d1p, d2p = b.derivatives(s)
    fm, d1m, d2m = b.derivatives(-s)
    np.testing.assert_array_equal(fp, fm)
    np.testing.assert_array_equal(d1p, -d1m)
    np.testing.assert_array_equal(d2p, d2m)


@pytest.mark.parametrize("width", [0.0, -0.1, 1.5, np.nan, np.inf])
def test_banded_rejects_bad_widths(width: float) -> None:
    with pytest.raises(js.ConfigurationError, match="band width"):
        js.Banded(width)


# ---------------------------------------------------------------------- the band profile
SIGMA = np.linspace(0.01, 0.97, 97)


def test_band_profile_derivatives_match_finite_differences() -> None:
    p, p1, p2 = js.band_profile(SIGMA)
    np.testing.assert_allclose(p1, _fd(lambda x: js.band_profile(x)[0], SIGMA), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(p2, _fd(lambda x: js.band_profile(x)[1], SIGMA), rtol=1e-5, atol=1e-7)


def test_band_profile_value_is_the_integral_of_its_slope() -> None:
    p = js.band_profile(SIGMA)[0]
    expected = [quad(lambda x: float(js.band_profile(x)[1]), 0.0, s, epsabs=1e-13, epsrel=1e-12)[0] for s in SIGMA]
    np.testing.assert_allclose(p, expected, rtol=1e-9, atol=1e-11)


def test_band_profile_closed_form_slope() -> None:
    x = SIGMA
    expected = x**1.5 * np.sqrt(4.0 - 3.0 * x) / ((1.0 - x) * np.sqrt(1.0 + 2.0 * x + 3.0 * x * x))
    np.testing.assert_allclose(js.band_profile(x)[1], expected, rtol=1e-13)


def test_band_profile_is_zero_at_and_before_the_edge() -> None:
    for arr in js.band_profile(np.array([-1.0, -0.3, 0.0])):
        assert np.all(arr == 0.0)


def test_band_profile_log_tail() -> None:
    # P ~ -log(1 - σ)/√6 + const: the difference between two points near 1 is the log ratio / √6.
    eps = np.array([1e-6, 1e-9])
    p = js.band_profile(1.0 - eps)[0]
    assert p[1] - p[0] == pytest.approx(np.log(1e3) / np.sqrt(6.0), rel=1e-4)


def test_band_envelope_relation_to_the_profile() -> None:
    p1 = js.band_profile(SIGMA)[1]
    np.testing.assert_allclose(js.band_envelope(SIGMA), 1.0 / (1.0 + p1 * p1), rtol=1e-12)


def test_band_envelope_shape() -> None:
    assert float(js.band_envelope(0.0)) == 1.0
    assert float(js.band_envelope(1.0)) == 0.0
    assert float(js.band_envelope(-0.5)) == 1.0 and float(js.band_envelope(2.0)) == 0.0
    x = np.linspace(0.0, 1.0, 100001)
    slope = np.gradient(js.band_envelope(x), x)
    assert np.max(np.abs(slope)) == pytest.approx(16.0 / 9.0, rel=1e-6)
    assert x[np.argmax(np.abs(slope))] == pytest.approx(2.0 / 3.0, abs=1e-4)
    assert np.all(np.diff(js.band_envelope(x)) <= 0.0)
