"""The shield against independent computations: the dense path, the paper's Theorem, the metric."""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest

import jointshield as js

ROBOTS = ["panda", "ur5", "planar3"]


@cache
def robot(name: str) -> js.Robot:
    return js.Robot.load(name)


def _sym(M: np.ndarray) -> np.ndarray:
    return np.triu(M) + np.triu(M, 1).T


def mass_matrix(r: js.Robot, q: np.ndarray) -> np.ndarray:
    data = r.model.createData()
    return _sym(np.array(pin.crba(r.model, data, q)))


def coriolis_fd(r: js.Robot, q: np.ndarray, v: np.ndarray, h: float = 1e-6) -> np.ndarray:
    r"""The Coriolis and centrifugal torque :math:`C(q, \dot q)\dot q` from the Christoffel symbols
    of the first kind of :math:`M(q)`, with :math:`\partial_l M` by central differences of CRBA:
    :math:`(C\dot q)_l = (\dot M \dot q)_l - \tfrac12 \dot q^\top \partial_l M \dot q`."""
    assert r.nq == r.nv
    dM = []
    for i in range(r.nv):
        e = np.zeros(r.nv)
        e[i] = h
        dM.append((mass_matrix(r, q + e) - mass_matrix(r, q - e)) / (2.0 * h))
    Mdot = sum(dM[i] * v[i] for i in range(r.nv))
    return Mdot @ v - 0.5 * np.array([v @ dM[i] @ v for i in range(r.nv)])


def gravity_fd(r: js.Robot, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """∂V/∂q by central differences of the potential energy [N·m]."""
    data = r.model.createData()
    out = np.zeros(r.nv)
    for i in range(r.nv):
        e = np.zeros(r.nv)
        e[i] = h
        out[i] = (
            pin.computePotentialEnergy(r.model, data, q + e) - pin.computePotentialEnergy(r.model, data, q - e)
        ) / (2.0 * h)
    return out


def shielded_range(r: js.Robot, shield: js.Shield) -> tuple[np.ndarray, np.ndarray]:
    """The limits the shield holds: the URDF limits moved inward by the shield's margin."""
    margin = shield.parameters.margin
    return r.lower + margin, r.upper - margin


def near_limit_state(
    r: js.Robot, shield: js.Shield, rng: np.random.Generator, share: float = 0.5
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A state with about ``share`` of the limited joints inside their bands (σ > 0), velocities
    below the velocity limits and a nominal torque within the effort limits."""
    q = r.random_configuration(rng)
    band = shield.parameters.band
    lower, upper = shielded_range(r, shield)
    lim = np.flatnonzero(r.limited)
    picked = lim[rng.random(lim.size) < share]
    if picked.size == 0:
        picked = lim[:1]
    for i in picked:
        depth = rng.uniform(0.05, 0.9) * band[i]
        q[r.q_index[i]] = upper[i] - depth if rng.random() < 0.5 else lower[i] + depth
    vmax = np.where(np.isfinite(r.velocity_limit) & (r.velocity_limit > 0), r.velocity_limit, 1.0)
    v = rng.uniform(-0.5, 0.5, r.nv) * vmax
    tau = rng.uniform(-0.8, 0.8, r.nv) * r.effort_limit
    assert np.any(shield.depth(q) > 0.0)
    return q, v, tau


def _close(a: np.ndarray, b: np.ndarray, rel: float) -> None:
    scale = max(1.0, float(np.max(np.abs(b))))
    np.testing.assert_allclose(a, b, rtol=rel, atol=rel * scale)


# ---------------------------------------------------------------------- fast path vs dense path
OPTIONS = [{}, {"clip": False, "govern_velocity": False}, {"clip": False}, {"govern_velocity": False}]
OPTION_IDS = ["default", "bare", "no-clip", "no-governor"]


def _states(name: str, options: dict[str, bool], over_budget: bool, count: int = 20):
    """States in the bands, split by whether the unclipped shield torque exceeds an effort limit
    (which engages the effort budget when ``clip`` is on)."""
    r = robot(name)
    shield = js.Shield(r, **options)
    unclipped = js.Shield(r, **{**options, "clip": False})
    rng = np.random.default_rng(sum(map(ord, name)))
    found = 0
    for _ in range(40 * count):
        q, v, tau = near_limit_state(r, shield, rng)
        exceeds = bool(np.any(np.abs(unclipped.torque_dense(q, v, tau)) > r.effort_limit))
        if exceeds == over_budget:
            found += 1
            yield shield, q, v, tau
            if found == count:
                return
    assert found > 0


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("options", OPTIONS, ids=OPTION_IDS)
def test_fast_path_matches_dense_path(name: str, options: dict[str, bool]) -> None:
    for shield, q, v, tau in _states(name, options, over_budget=False):
        _close(shield.torque(q, v, tau), shield.torque_dense(q, v, tau), 1e-9)
        _close(shield.acceleration(q, v, tau), shield.acceleration_dense(q, v, tau), 1e-9)


@pytest.mark.parametrize("name", ["panda", "ur5"])
@pytest.mark.parametrize("options", [{}, {"govern_velocity": False}], ids=["default", "no-governor"])
def test_fast_path_matches_dense_path_when_the_effort_budget_acts(name: str, options: dict[str, bool]) -> None:
    for shield, q, v, tau in _states(name, options, over_budget=True):
        _close(shield.torque(q, v, tau), shield.torque_dense(q, v, tau), 1e-9)
        _close(shield.acceleration(q, v, tau), shield.acceleration_dense(q, v, tau), 1e-9)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("barrier", [js.Atanh(), js.Log(), js.Arcsin()], ids=["Atanh", "Log", "Arcsin"])
def test_fast_path_matches_dense_path_for_unbanded_barriers(name: str, barrier: js.Barrier) -> None:
    r = robot(name)
    shield = js.Shield(r, barrier=barrier, clip=False, govern_velocity=False)
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, v, tau = near_limit_state(r, shield, rng)
        _close(shield.torque(q, v, tau), shield.torque_dense(q, v, tau), 1e-9)
        _close(shield.acceleration(q, v, tau), shield.acceleration_dense(q, v, tau), 1e-9)


# ---------------------------------------------------------------------- transparency
@pytest.mark.parametrize("name", ROBOTS)
def test_transparent_away_from_the_limits(name: str) -> None:
    # Outside every band and with the next control step's speed inside the velocity limits (checked
    # here with an independent forward-dynamics call), the shield returns the nominal torque.
    r = robot(name)
    shield = js.Shield(r)
    band = shield.parameters.band
    lower, upper = shielded_range(r, shield)
    rng = np.random.default_rng(11)
    lim = np.flatnonzero(r.limited)
    data = r.model.createData()
    vmax = np.where(np.isfinite(r.velocity_limit) & (r.velocity_limit > 0), r.velocity_limit, 1.0)
    checked = 0
    for _ in range(200):
        q = r.random_configuration(rng)
        for i in lim:
            q[r.q_index[i]] = rng.uniform(lower[i] + 1.01 * band[i], upper[i] - 1.01 * band[i])
        assert not shield.in_band(q).any()
        v = rng.uniform(-0.05, 0.05, r.nv) * vmax
        tau = rng.uniform(-0.3, 0.3, r.nv) * r.effort_limit
        f, f1, f2 = shield.barrier_terms(q)
        assert np.all(f == 0.0) and np.all(f1 == 0.0) and np.all(f2 == 0.0)
        a = np.array(pin.aba(r.model, data, q, v, tau))
        if np.any(np.abs(v + a * shield.control_dt) > 0.5 * vmax):
            continue
        checked += 1
        np.testing.assert_allclose(shield.torque(q, v, tau), tau, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(shield.torque_dense(q, v, tau), tau, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(shield.acceleration(q, v, tau), a, rtol=1e-9, atol=1e-9)
    assert checked >= 20


def test_unbanded_barrier_is_not_transparent() -> None:
    r = robot("planar3")
    shield = js.Shield(r, barrier=js.Atanh(), clip=False, govern_velocity=False)
    q = r.neutral() + 0.1
    v = np.full(r.nv, 0.2)
    tau = np.zeros(r.nv)
    assert np.max(np.abs(shield.torque(q, v, tau) - tau)) > 1e-3


# ---------------------------------------------------------------------- the paper's Theorem (teore)
def theorem_torque(r: js.Robot, q: np.ndarray, v: np.ndarray, df: np.ndarray, hess: np.ndarray) -> np.ndarray:
    r"""Theorem (teore) for one proper map f with coordinate control fields :math:`Y_b = \partial_b`.

    In acceleration form the system is :math:`\ddot q + \Gamma(\dot q, \dot q) + M^{-1}\partial V = u^a Y_a`,
    so :math:`\mathcal C_{ab} = g(Y_a, Y_b) = M_{ab}` and the torque is :math:`\tau = M u`. All terms
    are evaluated here from CRBA, finite differences of CRBA (Christoffel symbols) and finite
    differences of the potential energy.
    """
    M = mass_matrix(r, q)
    Minv = np.linalg.inv(M)
    dV = gravity_fd(r, q)
    gamma_vv = Minv @ coriolis_fd(r, q, v)  # Γ^i_jk q̇^j q̇^k
    f_up = Minv @ df  # f^j
    grad2 = df @ f_up  # |grad f|²
    f_jk_vv = v @ hess @ v - df @ gamma_vv  # f_jk q̇^j q̇^k (covariant Hessian)
    scalar = (f_up @ dV - f_jk_vv) / (1.0 + grad2)
    C = M  # C_ab = <Y_a, Y_b>_M with Y_b = e_b
    Y = np.eye(r.nv)
    u = np.linalg.solve(C, scalar * (Y.T @ df))  # u^a = C^{ab} (...) <df, Y_b>
    return M @ (Y @ u)


def multi_map_torque(
    r: js.Robot, q: np.ndarray, v: np.ndarray, tau_nom: np.ndarray, J: np.ndarray, jdotv: np.ndarray
) -> np.ndarray:
    r"""The complete system for several maps, solved in closed form without the shield's code:
    :math:`w = (I + J M^{-1} J^\top)^{-1} (\dot J\dot q + J M^{-1}(\tau_{nom} - h))`,
    :math:`\tau = \tau_{nom} - J^\top w`."""
    M = mass_matrix(r, q)
    h = gravity_fd(r, q) + coriolis_fd(r, q, v)
    Minv = np.linalg.inv(M)
    w = np.linalg.solve(np.eye(J.shape[0]) + J @ Minv @ J.T, jdotv + J @ Minv @ (tau_nom - h))
    return tau_nom - J.T @ w


def one_joint_in_band(r: js.Robot, shield: js.Shield, joint: int, depth: float, rng: np.random.Generator) -> np.ndarray:
    q = r.neutral()
    band = shield.parameters.band
    lower, upper = shielded_range(r, shield)
    for i in np.flatnonzero(r.limited):
        q[r.q_index[i]] = rng.uniform(lower[i] + 1.5 * band[i], upper[i] - 1.5 * band[i])
    q[r.q_index[joint]] = upper[joint] - (1.0 - depth) * band[joint]
    return q


@pytest.mark.parametrize("name", ["planar3", "ur5", "panda"])
def test_single_map_torque_is_the_theorem_control(name: str) -> None:
    r = robot(name)
    shield = js.Shield(r, govern_velocity=False, damping=0.0, clip=False)
    rng = np.random.default_rng(5)
    for joint in np.flatnonzero(r.limited)[:3]:
        for depth in (0.2, 0.6, 0.95):
            q = one_joint_in_band(r, shield, joint, depth, rng)
            v = rng.uniform(-0.5, 0.5, r.nv)
            _, f1, f2 = shield.barrier_terms(q)
            assert np.count_nonzero(f1) == 1 and f1[joint] != 0.0
            expected = theorem_torque(r, q, v, f1, np.diag(f2))
            got = shield.torque(q, v, np.zeros(r.nv))
            assert np.max(np.abs(expected)) > 1e-3  # the barrier acts
            _close(got, expected, 1e-6)


def test_single_map_with_nominal_torque_plays_the_role_of_a_potential() -> None:
    # A nominal torque is an external force: the Theorem holds with ∂V/∂q replaced by g − τ_nom.
    r = robot("planar3")
    shield = js.Shield(r, govern_velocity=False, damping=0.0, clip=False)
    rng = np.random.default_rng(6)
    q = one_joint_in_band(r, shield, 1, 0.7, rng)
    v = rng.uniform(-1.0, 1.0, r.nv)
    tau_nom = rng.uniform(-5.0, 5.0, r.nv)
    _, f1, f2 = shield.barrier_terms(q)
    J = f1[None, :]
    expected = multi_map_torque(r, q, v, tau_nom, J, np.array([v @ np.diag(f2) @ v]))
    _close(shield.torque(q, v, tau_nom), expected, 1e-6)


@pytest.mark.parametrize("name", ["planar3", "ur5"])
@pytest.mark.parametrize("barrier", [None, js.Atanh(), js.Log()], ids=["Banded", "Atanh", "Log"])
def test_several_maps_match_the_complete_system(name: str, barrier: js.Barrier | None) -> None:
    r = robot(name)
    shield = js.Shield(r, barrier=barrier, govern_velocity=False, damping=0.0, clip=False)
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v, tau = near_limit_state(r, shield, rng, share=0.8)
        _, f1, f2 = shield.barrier_terms(q)
        J = np.diag(f1)
        expected = multi_map_torque(r, q, v, tau, J, f2 * v * v)
        _close(shield.torque(q, v, tau), expected, 1e-6)


def test_barrier_terms_are_consistent_derivatives() -> None:
    r = robot("panda")
    for barrier in (None, js.Atanh()):
        shield = js.Shield(r, barrier=barrier)
        rng = np.random.default_rng(8)
        q, _, _ = near_limit_state(r, shield, rng, share=1.0)
        h = 1e-7
        f, f1, f2 = shield.barrier_terms(q)
        for i in np.flatnonzero(r.limited):
            e = np.zeros(r.nq)
            e[r.q_index[i]] = h
            fp, f1p, _ = shield.barrier_terms(q + e)
            fm, f1m, _ = shield.barrier_terms(q - e)
            assert f1[i] == pytest.approx((fp[i] - fm[i]) / (2 * h), rel=1e-5, abs=1e-6)
            assert f2[i] == pytest.approx((f1p[i] - f1m[i]) / (2 * h), rel=1e-5, abs=1e-5)


def test_default_barrier_slope_follows_the_band_profile() -> None:
    # f'² = κ² M_ii,max P'(σ)² with σ the depth into the band.
    r = robot("ur5")
    gain = 1.7
    shield = js.Shield(r, gain=gain)
    rng = np.random.default_rng(9)
    q, _, _ = near_limit_state(r, shield, rng, share=1.0)
    sigma = shield.depth(q)
    _, p1, _ = js.band_profile(sigma)
    _, f1, _ = shield.barrier_terms(q)
    lim = np.flatnonzero(r.limited)
    np.testing.assert_allclose(f1[lim] ** 2, gain**2 * shield.parameters.inertia_max[lim] * p1**2, rtol=1e-12)


# ---------------------------------------------------------------------- metric and energy
@pytest.mark.parametrize("name", ROBOTS)
def test_metric_is_mass_matrix_plus_barrier_term(name: str) -> None:
    r = robot(name)
    shield = js.Shield(r)
    rng = np.random.default_rng(10)
    q, _, _ = near_limit_state(r, shield, rng)
    _, f1, _ = shield.barrier_terms(q)
    expected = mass_matrix(r, q) + np.diag(f1 * f1)
    np.testing.assert_allclose(shield.metric(q), expected, rtol=1e-12, atol=1e-12)
    assert np.any(f1 != 0.0)


@pytest.mark.parametrize("name", ROBOTS)
def test_energy_is_kinetic_in_complete_metric_plus_potential(name: str) -> None:
    r = robot(name)
    shield = js.Shield(r)
    rng = np.random.default_rng(12)
    q, v, _ = near_limit_state(r, shield, rng)
    _, f1, _ = shield.barrier_terms(q)
    data = r.model.createData()
    potential = pin.computePotentialEnergy(r.model, data, q)
    kinetic = 0.5 * v @ mass_matrix(r, q) @ v + 0.5 * np.sum((f1 * v) ** 2)
    assert shield.energy(q, v) == pytest.approx(kinetic + potential, rel=1e-12, abs=1e-12)


def test_energy_is_conserved_by_the_unforced_complete_system() -> None:
    # With τ_nom = g (gravity cancelled would break conservation); use τ_nom = 0: the closed loop is
    # the complete system with potential V, whose energy is constant.
    r = robot("planar3")
    shield = js.Shield(r, govern_velocity=False, damping=0.0, clip=False)
    q0 = r.neutral()
    q0[0] = shielded_range(r, shield)[1][0] - 0.5 * shield.parameters.band[0]
    v0 = np.array([1.0, -0.5, 0.8])
    zero = np.zeros(r.nv)
    res = js.simulate_continuous(r, lambda t, q, v: shield.acceleration(q, v, zero), q0, v0, duration=0.5, samples=51)
    energies = np.array([shield.energy(q, v) for q, v in zip(res.q, res.v, strict=True)])
    assert not res.crossed
    assert np.ptp(energies) < 1e-6 * max(1.0, abs(energies[0]))
    assert np.ptp(res.q[:, 0]) > 1e-3  # it moved


# ---------------------------------------------------------------------- inputs and robustness
@pytest.mark.parametrize("name", ROBOTS)
def test_inputs_are_not_mutated(name: str) -> None:
    r = robot(name)
    shield = js.Shield(r)
    armature = np.array(r.model.armature)
    rng = np.random.default_rng(13)
    q, v, tau = near_limit_state(r, shield, rng)
    copies = (q.copy(), v.copy(), tau.copy())
    for call in (shield.torque, shield.acceleration, shield.torque_dense, shield.acceleration_dense):
        call(q, v, tau)
    shield.metric(q)
    shield.energy(q, v)
    for a, b in zip((q, v, tau), copies, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(np.array(r.model.armature), armature)
    np.testing.assert_array_equal(np.array(shield.dynamics.model.armature), armature)


@pytest.mark.parametrize("name", ROBOTS)
def test_never_nan_and_within_effort(name: str) -> None:
    r = robot(name)
    shield = js.Shield(r)
    rng = np.random.default_rng(14)
    lim = np.flatnonzero(r.limited)
    vmax = np.where(np.isfinite(r.velocity_limit) & (r.velocity_limit > 0), r.velocity_limit, 1.0)
    for _ in range(100):
        q = r.random_configuration(rng)
        for i in lim:
            span = r.upper[i] - r.lower[i]
            q[r.q_index[i]] = rng.uniform(r.lower[i] - 0.2 * span, r.upper[i] + 0.2 * span)
        v = rng.uniform(-2.0, 2.0, r.nv) * vmax
        tau = rng.uniform(-2.0, 2.0, r.nv) * r.effort_limit
        out = shield.torque(q, v, tau)
        assert out.shape == (r.nv,)
        assert np.all(np.isfinite(out))
        assert np.all(np.abs(out) <= r.effort_limit * (1.0 + 1e-12))
        assert np.all(np.isfinite(shield.acceleration(q, v, tau)))


def test_outside_recover_pushes_back_inside() -> None:
    r = robot("planar3")
    shield = js.Shield(r)
    q = r.neutral()
    q[0] = r.upper[0] + 0.05
    tau = shield.torque(q, np.zeros(r.nv), np.zeros(r.nv))
    data = r.model.createData()
    a = pin.aba(r.model, data, q, np.zeros(r.nv), tau)
    assert a[0] < 0.0


def test_outside_raise() -> None:
    r = robot("planar3")
    shield = js.Shield(r, outside="raise")
    q = r.neutral()
    q[1] = r.lower[1] - 0.01
    with pytest.raises(js.OutsideLimitsError, match=r.dof_names[1]) as info:
        shield.torque(q, np.zeros(r.nv), np.zeros(r.nv))
    assert info.value.joints == [r.dof_names[1]]
    with pytest.raises(js.OutsideLimitsError):
        shield.acceleration(q, np.zeros(r.nv), np.zeros(r.nv))
    # Inside the limits it does not raise.
    shield.torque(r.neutral(), np.zeros(r.nv), np.zeros(r.nv))


def test_wrap_returns_shield_torque_and_records_nominal() -> None:
    r = robot("planar3")
    shield = js.Shield(r)
    pd = js.JointPD(r, r.upper + 0.3)
    wrapped = shield.wrap(pd)
    rng = np.random.default_rng(15)
    q, v, _ = near_limit_state(r, shield, rng)
    out = wrapped(0.0, q, v)
    np.testing.assert_array_equal(wrapped.last_nominal, pd(0.0, q, v))
    np.testing.assert_array_equal(out, shield.torque(q, v, pd(0.0, q, v)))


def test_predict_matches_the_simulated_plant() -> None:
    # The model's prediction under two held torques against the simulator's RK4 plant.
    r = robot("panda")
    shield = js.Shield(r, latency=2)
    rng = np.random.default_rng(3)
    q0 = r.random_configuration(rng, margin=0.3)
    v0 = rng.uniform(-0.5, 0.5, r.nv)
    sent = rng.uniform(-0.5, 0.5, (2, r.nv)) * r.effort_limit
    q_in, v_in, sent_in = q0.copy(), v0.copy(), sent.copy()
    qp, vp = shield.predict(q0, v0, sent)
    steps = iter(sent)
    traj = js.simulate(r, lambda t, q, v: next(steps), q0, v0, duration=2e-3, control_dt=1e-3, integrator="rk4")
    dv = np.abs(traj.v[-1] - v0).max()
    assert dv > 0.3  # the torques matter
    assert np.abs(vp - traj.v[-1]).max() < 0.01 * dv
    err = np.abs(pin.difference(r.model, traj.q[-1], qp)).max()
    assert err < 1e-6
    swapped = shield.predict(q0, v0, sent[::-1])[0]
    assert np.abs(pin.difference(r.model, traj.q[-1], swapped)).max() > 10 * err  # the order matters
    np.testing.assert_array_equal(shield.predict(q0, v0, np.zeros((0, r.nv)))[1], v0)
    for a, b in ((q0, q_in), (v0, v_in), (sent, sent_in)):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(js.InvalidInputError, match="sent has non-finite entries"):
        shield.predict(q0, v0, np.full((1, r.nv), np.nan))
    with pytest.raises(js.InvalidInputError, match=r"sent must have shape \(k, 7\); got \(3,\)"):
        shield.predict(q0, v0, np.zeros(3))


@pytest.mark.parametrize("latency", [-1, 1.5, True, "2"])
def test_latency_must_be_a_whole_number(latency: object) -> None:
    with pytest.raises(js.ConfigurationError, match="latency must be a whole number of control periods >= 0"):
        js.Shield(robot("panda"), latency=latency)  # type: ignore[arg-type]


def test_latency_stays_transparent_away_from_the_limits() -> None:
    r = robot("panda")
    shield = js.Shield(r, latency=1)
    traj = js.simulate(r, shield.wrap(js.GravityCompensation(r)), r.neutral(), duration=0.2, delay=1)
    assert not shield.in_band(traj.q[-1]).any()
    np.testing.assert_array_equal(traj.tau, traj.tau_nominal)


def test_telling_the_shield_its_latency_holds_where_a_late_torque_crosses(push_past_limits) -> None:
    # A PD pushing past every limit with two periods of delay: xarm7 crosses by 0.15 rad untold.
    r = robot("xarm7")
    untold = push_past_limits(r, delay=2, duration=1.0)
    told = push_past_limits(r, delay=2, duration=1.0, latency=2)
    assert untold.min_margin < 0.0, untold
    assert told.min_margin > 0.0, told


def test_reset_forgets_the_torques_sent() -> None:
    r = robot("panda")
    shield = js.Shield(r, latency=1)
    wrapped = shield.wrap(js.BangBang(r, 1.0))
    q0 = r.neutral()
    q0[r.q_index[r.limited]] = r.upper[r.limited] - 0.02  # every joint in its band
    first = js.simulate(r, wrapped, q0, duration=0.05, delay=1)
    stale = js.simulate(r, wrapped, q0, duration=0.05, delay=1)
    wrapped.reset()
    again = js.simulate(r, wrapped, q0, duration=0.05, delay=1)
    np.testing.assert_array_equal(again.tau, first.tau)
    assert not np.array_equal(stale.tau[0], first.tau[0])


def test_parameters_are_consistent() -> None:
    r = robot("panda")
    shield = js.Shield(r)
    p = shield.parameters
    lim = r.limited
    for arr in (p.inertia_max, p.gravity_max, p.brake_acceleration, p.braking_distance, p.band, p.damping):
        assert arr.shape == (r.nv,)
        assert np.all(np.isfinite(arr))
    assert np.all(p.band[lim] > 0.0) and np.all(p.band[lim] <= 0.45 * (r.upper - r.lower)[lim] + 1e-12)
    np.testing.assert_allclose(
        p.braking_distance[lim], r.velocity_limit[lim] ** 2 / (2.0 * p.brake_acceleration[lim]), rtol=1e-12
    )
    # The sampled inertia bound is at least the inertia at the neutral configuration.
    M0 = mass_matrix(r, r.neutral())
    assert np.all(p.inertia_max[lim] >= np.diag(M0)[lim] - 1e-12)


PAST_THE_LIMITS = [
    ("planar3", "pd", 200.0),
    ("planar3", "bangbang", 0.0),
    ("ur5", "pd", 200.0),
    ("ur5", "bangbang", 0.0),
    ("panda", "pd", 50.0),
    ("panda", "pd", 200.0),
    ("panda", "bangbang", 0.0),
]


@pytest.mark.parametrize(("name", "controller", "kp"), PAST_THE_LIMITS)
def test_shield_holds_the_limits_against_a_controller_pushing_past_them(name: str, controller: str, kp: float) -> None:
    r = robot(name)
    shield = js.Shield(r)
    if controller == "pd":
        target = r.neutral()
        target[r.q_index[r.limited]] = r.upper[r.limited] + 0.3
        nominal: js.Controller = js.JointPD(r, target, kp=kp, kd=2.0 * np.sqrt(kp))
    else:
        nominal = js.BangBang(r, 1.0)
    bare = js.simulate(r, nominal, r.neutral(), duration=2.0, stop_on_violation=True)
    assert bare.violated
    traj = js.simulate(r, shield.wrap(nominal), r.neutral(), duration=2.0)
    lim = r.limited
    assert np.all(traj.min_margin[lim] > 0.0), dict(zip(r.dof_names, traj.min_margin.round(5).tolist(), strict=True))


def test_filter_fallback_solves_the_same_problem_as_daqp() -> None:
    # The bounded least squares used when DAQP stops short has the QP's minimiser.
    import daqp

    from jointshield.shield.filter import soft_rows_least_squares

    rng = np.random.default_rng(21)
    for _ in range(30):
        n, r = int(rng.integers(2, 8)), int(rng.integers(1, 10))
        A = rng.normal(0.0, 2.0, (r, n))
        w = 10.0 ** rng.uniform(1.0, 6.0, r)
        box = rng.uniform(0.2, 2.0, n)
        lo_x, hi_x = -box, box * rng.uniform(0.5, 1.5, n)
        centre = rng.normal(0.0, 3.0, r)
        lo_r, hi_r = centre - rng.uniform(0.0, 1.0, r), centre + rng.uniform(0.0, 1.0, r)
        lo_r[rng.random(r) < 0.3] = -np.inf
        H = np.diag(np.concatenate([np.ones(n), w]))
        Afull = np.hstack([A, -np.eye(r)])
        bu, bl = np.concatenate([hi_x, hi_r]), np.concatenate([lo_x, lo_r])
        x, _, flag, _ = daqp.solve(H, np.zeros(n + r), Afull, bu, bl, np.zeros(n + r, dtype=np.int32))
        assert flag == 1
        np.testing.assert_allclose(soft_rows_least_squares(A, w, bl, bu), x[:n], atol=1e-6)


def test_filter_fallback_accepts_pinned_variables_and_rows() -> None:
    # A DoF without effort (its torque change fixed at zero) and a row whose bounds coincide.
    from jointshield.shield.filter import soft_rows_least_squares

    A = np.array([[1.0, 0.5], [0.2, 1.0]])
    bl = np.array([0.0, -1.0, 0.3, -np.inf])
    bu = np.array([0.0, 1.0, 0.3, np.inf])
    x = soft_rows_least_squares(A, np.array([1e6, 1e6]), bl, bu)
    assert np.all(np.isfinite(x)) and abs(x[0]) < 1e-9
    assert A[0] @ x == pytest.approx(0.3, abs=1e-4)  # the pinned row holds where the box allows it
