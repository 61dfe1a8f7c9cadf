"""The shield's parts against independent computations: the parameters it is sized from, the
barrier dispatch, the inertia helpers, the Robot's limit rules and the validation helpers.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js
from jointshield.inertia import inverse_mass_matrix, mass_matrix, scale_inertias, symmetric
from jointshield.shield.filter import filter_torque
from jointshield.validation import flag, vector, whole_number


@cache
def robot(name: str) -> js.Robot:
    return js.Robot.load(name)


def columns_of_m(r: js.Robot, q: np.ndarray) -> np.ndarray:
    """M(q) column by column from RNEA: M e_i = rnea(q, 0, e_i) − rnea(q, 0, 0)."""
    data = r.model.createData()
    zero = np.zeros(r.nv)
    g = np.array(pin.rnea(r.model, data, q, zero, zero))
    return np.column_stack([np.array(pin.rnea(r.model, data, q, zero, e)) - g for e in np.eye(r.nv)])


# ---------------------------------------------------------------------------------------------- parameters
def test_parameters_follow_their_formulas_on_panda() -> None:
    r = robot("panda")
    shield = js.Shield(r)
    p = shield.parameters
    lim = r.limited
    # an independent pass over the same sampled configurations (the neutral one, then seed 0)
    rng = np.random.default_rng(0)
    data = r.model.createData()
    m_max, g_max = np.zeros(r.nv), np.zeros(r.nv)
    for k in range(256):
        q = r.neutral() if k == 0 else r.random_configuration(rng)
        m_max = np.maximum(m_max, np.diag(columns_of_m(r, q)))
        g_max = np.maximum(g_max, np.abs(pin.computeGeneralizedGravity(r.model, data, q)))
    np.testing.assert_allclose(p.inertia_max[lim], m_max[lim], rtol=1e-9)
    np.testing.assert_allclose(p.gravity_max[lim], g_max[lim], rtol=1e-9)
    a_brake = (r.effort_limit - g_max) / m_max
    np.testing.assert_allclose(p.brake_acceleration[lim], a_brake[lim], rtol=1e-9)
    vmax = r.velocity_limit
    np.testing.assert_allclose(p.braking_distance[lim], (vmax**2 / (2 * a_brake))[lim], rtol=1e-9)
    margin = np.minimum(0.01, 0.02 * (r.upper - r.lower))
    np.testing.assert_allclose(p.margin[lim], margin[lim], rtol=0, atol=1e-15)
    np.testing.assert_allclose(p.held_lower[lim], (r.lower + margin)[lim], atol=1e-15)
    np.testing.assert_allclose(p.held_upper[lim], (r.upper - margin)[lim], atol=1e-15)
    held = (r.upper - r.lower - 2 * margin)[lim]
    band = np.clip(3.0 * vmax[lim] ** 2 / (2 * a_brake[lim]) + 4 * vmax[lim] * 1e-3, 0.02 * held, 0.45 * held)
    np.testing.assert_allclose(p.band[lim], band, rtol=1e-9)
    np.testing.assert_allclose(p.reference_speed[lim], vmax[lim], rtol=0)
    np.testing.assert_allclose(p.recovery_speed[lim], 0.25 * vmax[lim], rtol=1e-15)
    np.testing.assert_allclose(p.damping[lim], 3.0 * vmax[lim] / band, rtol=1e-9)
    np.testing.assert_allclose(p.recovery_ramp[lim], np.maximum(margin[lim], 4 * 0.25 * vmax[lim] * 1e-3), rtol=1e-15)
    np.testing.assert_array_equal(p.speed_limit, vmax)


def test_parameters_are_read_only_and_zero_off_the_shielded_dofs() -> None:
    r = js.Robot.from_urdf(js.Robot.load("planar3").urdf_path, locked_joints={})
    p = js.Shield(r).parameters
    for name in p.__dataclass_fields__:
        arr = getattr(p, name)
        assert arr.shape == (r.nv,)
        with pytest.raises(ValueError):
            arr[0] = 1.0


def test_a_robot_without_velocity_limits_gets_the_braking_speed_as_its_reference() -> None:
    r = js.Robot.load("panda")
    r = js.Robot.from_example("panda", velocity_limit=0.0)
    p = js.Shield(r).parameters
    lim = r.limited
    assert np.all(np.isinf(p.speed_limit))
    np.testing.assert_allclose(p.reference_speed[lim], np.sqrt(p.brake_acceleration * p.band)[lim], rtol=1e-12)
    np.testing.assert_allclose(p.recovery_speed[lim], p.reference_speed[lim], rtol=0)


# ---------------------------------------------------------------------------------------------- barrier dispatch
def test_an_explicit_banded_barrier_takes_the_default_band_path() -> None:
    r = robot("panda")
    default = js.Shield(r)
    lim = r.limited
    half = 0.5 * (default.parameters.held_upper - default.parameters.held_lower)[lim]
    own = js.Shield(r, barrier=js.Banded(default.parameters.band[lim] / half))
    assert own.terms.banded and default.terms.banded
    np.testing.assert_allclose(own.parameters.band, default.parameters.band, rtol=1e-15)
    rng = np.random.default_rng(4)
    for k in range(40):
        q = r.random_configuration(rng)
        i = np.flatnonzero(lim)[k % lim.sum()]
        # past the frozen depth on one joint: the generic path clips s at the narrowest band's
        # share, the band path σ per joint, so the two differ there
        q[r.q_index[i]] = r.upper[i] - 0.3 * default.parameters.margin[i]
        v = rng.normal(size=r.nv)
        tau = rng.normal(size=r.nv) * r.effort_limit
        np.testing.assert_allclose(own.barrier_terms(q)[1], default.barrier_terms(q)[1], rtol=1e-9, atol=0)
        np.testing.assert_allclose(own.torque(q, v, tau), default.torque(q, v, tau), rtol=0, atol=1e-9 * 87.0)


def test_a_banded_barrier_and_a_band_together_are_refused() -> None:
    with pytest.raises(js.ConfigurationError, match="give one of them"):
        js.Shield(robot("panda"), barrier=js.Banded(0.3), band=0.2)
    with pytest.raises(js.ConfigurationError, match="one value per limited joint"):
        js.Shield(robot("panda"), barrier=js.Banded([0.3, 0.2]))


def test_a_non_banded_family_is_active_everywhere() -> None:
    r = robot("panda")
    shield = js.Shield(r, barrier=js.Atanh())
    assert not shield.terms.banded
    f1 = shield.barrier_terms(r.neutral() + 0.1)[1]
    assert np.all(f1[r.limited] != 0.0)


# ---------------------------------------------------------------------------------------------- filter
def test_the_filter_says_which_solver_gave_the_torque() -> None:
    r = robot("panda")
    shield = js.Shield(r)
    q, v = r.neutral(), np.zeros(r.nv)
    v[3] = 3.0 * r.velocity_limit[3]  # far over its velocity limit: the velocity row binds
    ql = q[r.q_index[r.limited]]
    sig = shield.terms.depth(ql)
    rows = shield.envelope.rows(ql, v, sig, shield.terms.slopes(ql, sig)[0], lambda side: np.zeros(ql.size))
    tau = np.zeros(r.nv)
    a = shield.dynamics.forward(q, v, tau)
    minv = shield.dynamics.inverse_mass(q, dense=False)
    effort = np.array(r.effort_limit)
    out = filter_torque(v, tau, a, rows, minv, effort, -effort, effort, 1e-3)
    assert out.solver == "daqp"
    assert np.all(np.abs(out.tau) <= r.effort_limit * (1 + 1e-12))
    np.testing.assert_allclose(out.a, shield.dynamics.forward(q, v, out.tau), rtol=1e-9, atol=1e-9)
    assert out.tau[3] == pytest.approx(-r.effort_limit[3]) or out.a[3] < 0.0  # it brakes joint 4


# ---------------------------------------------------------------------------------------------- inertia
@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_mass_matrix_and_its_inverse_against_rnea(name: str) -> None:
    r = robot(name)
    q = r.random_configuration(np.random.default_rng(2))
    data = r.model.createData()
    M = columns_of_m(r, q)
    np.testing.assert_allclose(mass_matrix(r.model, data, q), M, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(inverse_mass_matrix(r.model, data, q) @ M, np.eye(r.nv), atol=1e-8)
    np.testing.assert_array_equal(symmetric(np.triu(M)), symmetric(M))


def test_scaled_inertias_scale_m_and_g_and_leave_the_model_alone() -> None:
    r = robot("panda")
    q = r.random_configuration(np.random.default_rng(3))
    before = [np.array(r.model.inertias[i].toDynamicParameters()) for i in range(1, r.model.njoints)]
    heavy = js.Robot(scale_inertias(r.model, 1.2))
    np.testing.assert_allclose(columns_of_m(heavy, q), 1.2 * columns_of_m(r, q), rtol=1e-10, atol=1e-12)
    g = pin.computeGeneralizedGravity(r.model, r.model.createData(), q)
    gh = pin.computeGeneralizedGravity(heavy.model, heavy.model.createData(), q)
    np.testing.assert_allclose(gh, 1.2 * g, rtol=1e-10, atol=1e-12)
    after = [np.array(r.model.inertias[i].toDynamicParameters()) for i in range(1, r.model.njoints)]
    np.testing.assert_array_equal(before, after)
    with pytest.raises(js.ConfigurationError, match="one per joint"):
        scale_inertias(r.model, [1.0, 2.0])
    with pytest.raises(js.ConfigurationError, match="positive"):
        scale_inertias(r.model, -1.0)


# ---------------------------------------------------------------------------------------------- robot rules
def test_speed_limit_fallback() -> None:
    r = js.Robot.from_example("panda", velocity_limit={"panda_joint3": 0.0})
    i = r.dof_index("panda_joint3")
    assert r.speed_limit()[i] == np.inf and r.speed_limit(1.0)[i] == 1.0
    others = np.arange(r.nv) != i
    np.testing.assert_array_equal(r.speed_limit()[others], r.velocity_limit[others])


def test_past_limit_target_and_limit_distance() -> None:
    r = robot("panda")
    for side, sign in (("upper", 1.0), ("lower", -1.0)):
        q = r.past_limit_target(0.3, side)
        d = r.limit_distance(q)
        np.testing.assert_allclose(d[r.limited], -0.3, atol=1e-12)
        for i in np.flatnonzero(r.limited):
            limit = r.upper[i] if sign > 0 else r.lower[i]
            assert q[r.q_index[i]] == pytest.approx(limit + sign * 0.3)
    qs = np.array([r.random_configuration(np.random.default_rng(k)) for k in range(5)])
    loop = np.array(
        [[min(q[r.q_index[i]] - r.lower[i], r.upper[i] - q[r.q_index[i]]) for i in range(r.nv)] for q in qs]
    )
    np.testing.assert_allclose(r.limit_distance(qs), loop, rtol=0)
    with pytest.raises(js.ConfigurationError, match="side must be"):
        r.past_limit_target(0.3, "middle")


# ---------------------------------------------------------------------------------------------- validation
def test_validation_helpers_name_the_input() -> None:
    assert vector([1, 2], 2, "v").dtype == np.float64
    with pytest.raises(js.InvalidInputError, match=r"v must have shape \(3,\)"):
        vector([1, 2], 3, "v")
    with pytest.raises(js.InvalidInputError, match=r"v has non-finite entries at indices \[1\]"):
        vector([1, np.nan], 2, "v")
    with pytest.raises(js.ConfigurationError, match="v must be a real numeric array"):
        vector(["a", "b"], 2, "v", js.ConfigurationError)
    assert whole_number(np.int64(3), "k", 0) == 3
    for bad in (True, 1.5, "3", -1):
        with pytest.raises(js.ConfigurationError, match="k must be a whole number"):
            whole_number(bad, "k", 0)
    assert flag(np.bool_(True), "f") is True
    with pytest.raises(js.ConfigurationError, match="f must be True or False"):
        flag(1, "f")
