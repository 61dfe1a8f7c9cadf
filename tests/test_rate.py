"""Rate-limited actuators: the torque interface model, the rate-limited brake and the shield's
hard rate guarantee, against independent computations.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jointshield as js
from jointshield.inertia import scale_inertias
from jointshield.shield.braking import braking_speed_bound, governed_speed_bound, stopping_distance
from jointshield.shield.lookahead import Lookahead, LookaheadRows

PANDA_RATE = 1000.0


@cache
def robot(name: str) -> js.Robot:
    return js.Robot.load(name)


def gravity(r: js.Robot, q: np.ndarray) -> np.ndarray:
    return np.array(pin.computeGeneralizedGravity(r.model, r.model.createData(), q))


def simulated_brake(v: float, a: float, A: float, J: float, h: float = 2e-6) -> float:
    """The farthest the brake takes the joint, by integrating ``a(t) = max(a − J t, −A)``."""
    x = best = t = 0.0
    while True:
        acc = max(a - J * t, -A)
        v += acc * h
        x += v * h
        t += h
        best = max(best, x)
        if v < 0.0 and acc <= 0.0:
            return best


# ---------------------------------------------------------------------------------------------- the brake
def test_stopping_distance_against_the_integrated_brake() -> None:
    rng = np.random.default_rng(0)
    for _ in range(40):
        A, J = rng.uniform(5.0, 100.0), rng.uniform(50.0, 2000.0)
        v, a = rng.uniform(-1.0, 3.0), rng.uniform(-2.0 * A, 2.0 * A)
        s = float(stopping_distance(np.array(v), np.array(a), A, J)[0])
        assert s == pytest.approx(simulated_brake(v, a, A, J), rel=2e-3, abs=1e-5)


def test_stopping_distance_gradient_against_finite_differences() -> None:
    rng = np.random.default_rng(1)
    A, J = rng.uniform(5.0, 100.0, 200), rng.uniform(50.0, 2000.0, 200)
    v, a = rng.uniform(-1.0, 3.0, 200), rng.uniform(-2.0, 2.0, 200) * A
    _, ds_v, ds_a = stopping_distance(v, a, A, J)
    e = 1e-6
    fd_v = (stopping_distance(v + e, a, A, J)[0] - stopping_distance(v - e, a, A, J)[0]) / (2 * e)
    fd_a = (stopping_distance(v, a + e, A, J)[0] - stopping_distance(v, a - e, A, J)[0]) / (2 * e)
    np.testing.assert_allclose(ds_v, fd_v, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(ds_a, fd_a, rtol=1e-5, atol=1e-9)


def test_an_unlimited_rate_brakes_in_the_classic_distance() -> None:
    v, A = np.array([0.5, 2.0, 3.0]), np.array([10.0, 30.0, 80.0])
    s = stopping_distance(v, np.zeros(3), A, np.full(3, 1e12))[0]
    np.testing.assert_allclose(s, v * v / (2 * A), rtol=1e-6)


def test_the_soak_start_speed_is_the_largest_the_brake_stops_in_the_distance() -> None:
    """Each entry of :func:`~jointshield.bench.soak.stoppable_speed` brakes (integrated) within
    its distance, and a hair more speed does not; at most ``vmax``; zero at no distance."""
    from jointshield.bench.soak import stoppable_speed

    rng = np.random.default_rng(3)
    A, J = rng.uniform(5.0, 100.0, 12), rng.uniform(50.0, 2000.0, 12)
    d, vmax = rng.uniform(0.0, 0.2, 12), rng.uniform(0.5, 3.0, 12)
    d[:3] = [0.0, -0.1, 10.0]  # no distance, a negative one, one any speed up to vmax stops in
    v = stoppable_speed(d, A, J, vmax)
    assert v.shape == (12,) and v[0] == v[1] == 0.0 and v[2] == vmax[2]
    for k in range(3, 12):
        assert 0.0 <= v[k] <= vmax[k]
        assert simulated_brake(v[k], 0.0, A[k], J[k], h=1e-5) <= d[k] + 1e-4
        if v[k] < vmax[k]:
            assert simulated_brake(v[k] * 1.01, 0.0, A[k], J[k], h=1e-5) > d[k]
        scalar = stoppable_speed(d[k], A[k], J[k], vmax[k])
        assert scalar == v[k]  # each entry bisects on its own, as a scalar call does


def test_braking_speed_bound_is_exact_where_the_brake_is_linear() -> None:
    # a' ≤ -A (already braking at A): S = v'²/(2A) exactly; the bound's row then is the tangent
    A, J, dt, d = np.array([20.0]), np.array([500.0]), 1e-3, np.array([0.1])
    vn, an = np.array([1.0]), np.array([-25.0])
    hi = braking_speed_bound(vn, an, d, A, J, dt)
    slope = vn / A + dt
    np.testing.assert_allclose(hi, vn + (d - vn * vn / (2 * A) - vn * dt) / slope, rtol=1e-12)


def test_governed_speed_bound_leaves_room_to_ramp_the_acceleration_down() -> None:
    v, vmax, J, dt = np.array([0.0, 1.0, 2.4]), np.array([2.5, 2.5, 2.5]), np.array([300.0, 1e3, 5e4]), 1e-3
    hi = governed_speed_bound(v, vmax, J, dt)
    a = (hi - v) / dt
    np.testing.assert_allclose(hi + a * a / (2 * J), vmax, rtol=1e-10)
    assert governed_speed_bound(np.array([3.0]), np.array([2.5]), np.array([1e3]), dt)[0] == np.inf


# ---------------------------------------------------------------------------------------------- the interface
def test_the_low_pass_filter_follows_its_step_response() -> None:
    r = robot("planar3")
    act = js.Actuator(cutoff=100.0)
    gamma = 1e-3 / (1e-3 + 1.0 / (2 * np.pi * 100.0))
    state = act.start(r, r.neutral(), 1e-3, initial=np.zeros(r.nv))
    out = [state(np.ones(r.nv), r.neutral())[0] for _ in range(20)]
    np.testing.assert_allclose(out, 1.0 - (1.0 - gamma) ** np.arange(1, 21), rtol=1e-12)


def test_the_rate_limiter_clamps_and_counts() -> None:
    r = robot("planar3")
    state = js.Actuator(torque_rate=100.0).start(r, r.neutral(), 1e-3, initial=np.zeros(r.nv))
    np.testing.assert_allclose(state(np.array([1.0, -0.05, 0.0]), r.neutral()), [0.1, -0.05, 0.0])
    assert state.excess_steps == 1 and state.worst_excess == pytest.approx(0.9)
    free = js.Actuator(torque_rate=100.0, limit_rate=False).start(r, r.neutral(), 1e-3, initial=np.zeros(r.nv))
    np.testing.assert_allclose(free(np.array([1.0, 0.0, 0.0]), r.neutral()), [1.0, 0.0, 0.0])
    assert free.excess_steps == 1


def test_an_interface_that_adds_gravity_holds_the_arm_at_zero_command() -> None:
    r = robot("panda")
    q0 = r.neutral()
    run = js.simulate(r, lambda t, q, v: np.zeros(r.nv), q0, duration=0.2, actuator=js.Actuator(adds_gravity=True))
    assert np.max(np.abs(run.q[-1] - q0)) < 1e-9
    np.testing.assert_allclose(run.tau_applied[0], gravity(r, q0), rtol=1e-12)
    fall = js.simulate(r, lambda t, q, v: np.zeros(r.nv), q0, duration=0.2)
    assert np.max(np.abs(fall.q[-1] - q0)) > 1e-2  # a full-torque interface lets it fall


def test_franka_defaults() -> None:
    f = js.Actuator.franka()
    assert (f.torque_rate, f.limit_rate, f.cutoff, f.adds_gravity) == (js.FRANKA_TORQUE_RATE, False, 100.0, True)
    assert js.FRANKA_TORQUE_RATE == 1000.0
    assert robot("panda").torque_rate.tolist() == [1000.0] * 7
    assert np.all(np.isinf(robot("ur5").torque_rate))


# ---------------------------------------------------------------------------------------------- the shield
def test_a_rate_limited_shield_must_be_told_the_applied_torque() -> None:
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE)
    with pytest.raises(js.InvalidInputError, match="no torque history"):
        shield.torque(r.neutral(), np.zeros(r.nv), np.zeros(r.nv))
    tau = shield.torque(r.neutral(), np.zeros(r.nv), np.zeros(r.nv), applied=np.zeros(r.nv))
    np.testing.assert_array_equal(shield.last_torque, tau)
    shield.reset()
    assert shield.last_torque is None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_returned_torque_is_within_the_rate_of_the_last(data: st.DataObject) -> None:
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE)
    seed = data.draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    lim = r.limited
    last = rng.uniform(-1.0, 1.0, r.nv) * r.effort_limit
    shield.reset(applied=last)
    for _ in range(15):
        q = r.random_configuration(rng)
        where = rng.uniform(-0.05, 0.2, lim.sum()) * (r.upper - r.lower)[lim]
        up = rng.random(lim.sum()) < 0.5
        q[r.q_index[lim]] = np.where(up, r.upper[lim] - where, r.lower[lim] + where)  # near, on, past limits
        v = rng.normal(0.0, 1.0, r.nv) * r.velocity_limit * rng.choice([0.3, 1.0, 3.0])
        nominal = rng.normal(0.0, 1.0, r.nv) * r.effort_limit * rng.choice([0.1, 1.0, 1e6])
        tau = shield.torque(q, v, nominal)
        assert np.all(np.isfinite(tau))
        assert np.all(np.abs(tau - last) <= PANDA_RATE * 1e-3 * (1 + 1e-12))
        assert np.all(np.abs(tau) <= r.effort_limit * (1 + 1e-12))
        last = tau


def test_transparent_wherever_the_nominal_respects_the_rate() -> None:
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE)
    rng = np.random.default_rng(5)
    mid = 0.5 * (r.upper + r.lower)
    for _ in range(30):
        q = mid + rng.uniform(-0.05, 0.05, r.nv)
        v = rng.uniform(-0.1, 0.1, r.nv)
        g = gravity(r, q)
        applied = g + rng.uniform(-0.05, 0.05, r.nv)
        nominal = applied + rng.uniform(-0.9, 0.9, r.nv) * 0.05  # well within the rate of the applied torque
        np.testing.assert_array_equal(shield.torque(q, v, nominal, applied=applied), nominal)
    # the same state with a nominal that jumps faster than the rate: the shield moves at the rate
    out = shield.torque(q, v, applied + 2.0, applied=applied)
    assert np.all(np.abs(out - applied) <= 1.0 + 1e-12)
    assert np.any(np.abs(out - applied) > 0.99)


def test_the_robot_gravity_mode_is_the_included_mode_without_g() -> None:
    r = robot("panda")
    included = js.Shield(r, torque_rate=PANDA_RATE)
    robot_mode = js.Shield(r, torque_rate=PANDA_RATE, gravity="robot")
    rng = np.random.default_rng(6)
    for k in range(30):
        q = r.random_configuration(rng)
        i = np.flatnonzero(r.limited)[k % 7]
        q[r.q_index[i]] = r.upper[i] - 0.02
        v = rng.normal(size=r.nv)
        g = gravity(r, q)
        u_nom = rng.normal(size=r.nv) * 10.0
        u_last = rng.normal(size=r.nv) * 5.0
        u = robot_mode.torque(q, v, u_nom, applied=u_last)
        tau = included.torque(q, v, u_nom + g, applied=u_last + g)
        np.testing.assert_allclose(u + g, tau, rtol=0, atol=1e-9 * 87.0)
    with pytest.raises(js.ConfigurationError, match="gravity must be"):
        js.Shield(r, gravity="plant")


def test_a_shield_told_the_filter_decides_the_torque_that_comes_out_of_it() -> None:
    """Behind libfranka's low-pass filter (``Actuator(cutoff=100)``, run here as the independent
    model of the interface), the shield told the filter (``filter_cutoff``) sends the command
    whose filtered torque is the one it decided: the interface's output equals the shield's
    history every period, its change stays within the rate, and away from the limits the
    nominal command goes out unchanged.
    """
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE, filter_cutoff=100.0)
    rng = np.random.default_rng(8)
    q = r.neutral()
    held = gravity(r, q)
    interface = js.Actuator(cutoff=100.0).start(r, q, 1e-3, initial=held)
    shield.reset(applied=held)
    moved = unchanged = 0
    for k in range(200):
        if k < 100:  # near and past the limits, with nominal torques that jump
            q = r.random_configuration(rng)
            lim = np.flatnonzero(r.limited)
            q[r.q_index[lim]] = np.where(rng.random(lim.size) < 0.5, r.upper[lim], r.lower[lim]) - 0.01
            nominal = rng.normal(0.0, 1.0, r.nv) * r.effort_limit
        else:  # mid-range and slow, the arm held against gravity, the nominal a small step away
            q = 0.5 * (r.upper + r.lower) + rng.uniform(-0.05, 0.05, r.nv)
            applied = gravity(r, q) + rng.uniform(-0.05, 0.05, r.nv)
            shield.reset(applied=applied)
            interface.last = applied.copy()
            nominal = applied + rng.uniform(-0.5, 0.5, r.nv)
        v = rng.uniform(-0.2, 0.2, r.nv) * r.velocity_limit * (1.0 if k < 100 else 0.1)
        before = shield.last_torque
        command = shield.torque(q, v, nominal)
        out = interface(command, q)
        np.testing.assert_allclose(out, shield.last_torque, rtol=0, atol=1e-9 * 87.0)
        assert np.all(np.abs(out - before) <= PANDA_RATE * 1e-3 * (1 + 1e-9))
        if k >= 100:
            unchanged += int(np.array_equal(command, nominal))
        moved += int(not np.allclose(command, out))
    assert interface.excess_steps == 0
    assert unchanged == 100 and moved > 50
    with pytest.raises(js.ConfigurationError, match="torque_rate"):
        js.Shield(r, filter_cutoff=100.0)
    for bad in (0.0, -100.0, np.inf, np.nan, "100"):
        with pytest.raises(js.ConfigurationError, match="filter_cutoff"):
            js.Shield(r, torque_rate=PANDA_RATE, filter_cutoff=bad)


def test_the_prediction_adds_gravity_where_the_robot_does() -> None:
    """With ``gravity="robot"`` the torques sent exclude g(q): :meth:`Shield.predict` adds it, as
    the robot does, and agrees with the prediction of a shield whose torques include it,
    computed here by Pinocchio's ABA period by period.
    """
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE, gravity="robot", latency=2)
    rng = np.random.default_rng(9)
    data = r.model.createData()
    for _ in range(10):
        q0, v0 = r.random_configuration(rng), rng.normal(size=r.nv)
        sent = rng.normal(size=(2, r.nv)) * 5.0
        q, v = q0.copy(), v0.copy()
        for u in sent:
            a = pin.aba(r.model, data, q, v, u + gravity(r, q))
            q, v = pin.integrate(r.model, q, (v + 0.5e-3 * a) * 1e-3), v + 1e-3 * a
        qp, vp = shield.predict(q0, v0, sent)
        np.testing.assert_allclose(qp, q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vp, v, rtol=0, atol=1e-9)


def test_with_a_latency_the_first_command_goes_through_the_told_filter_each_period_it_is_in_flight() -> None:
    """The shielded controller's first command is taken to be in flight for ``latency`` more
    periods; behind a told filter the shield's history is then the filter's output after that
    command as many times over, as the independent interface model gives it.
    """
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE, filter_cutoff=100.0, latency=2)
    q = r.neutral()
    held = gravity(r, q)
    wrapped = shield.wrap(lambda t, q, v: held + 5.0)
    wrapped.reset(applied=held)
    command = wrapped(0.0, q, np.zeros(r.nv))
    interface = js.Actuator(cutoff=100.0).start(r, q, 1e-3, initial=held)
    for _ in range(1 + shield.latency):
        out = interface(command, q)
    np.testing.assert_allclose(shield.last_torque, out, rtol=0, atol=1e-12)


def test_the_torque_rate_is_validated() -> None:
    r = robot("panda")
    for bad in (0.0, -1.0, [1.0, 2.0], np.nan):
        with pytest.raises(js.ConfigurationError, match="torque_rate"):
            js.Shield(r, torque_rate=bad)
    with pytest.raises(js.ConfigurationError, match="torque_rate"):
        js.Robot.from_example("ur5", torque_rate=-5.0)


def test_without_a_rate_nothing_changes() -> None:
    r = robot("panda")
    plain, told = js.Shield(r), js.Shield(r, torque_rate=np.inf)
    rng = np.random.default_rng(7)
    assert plain.torque_rate is None
    for _ in range(10):
        q = r.random_configuration(rng)
        v = rng.normal(size=r.nv)
        tau = rng.normal(size=r.nv) * r.effort_limit
        a = plain.torque(q, v, tau)
        b = told.torque(q, v, tau, applied=np.zeros(r.nv))
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9 * 87.0)


# ---------------------------------------------------------------------------------------------- closed loop
def run_behind_the_clamp(
    r: js.Robot, rate: np.ndarray | float, controller: js.Controller, q0: np.ndarray, v0: np.ndarray, **kw: object
) -> js.Trajectory:
    init = gravity(r, q0)
    return js.simulate(
        r, controller, q0, v0, duration=1.5, actuator=js.Actuator(torque_rate=rate), actuator_initial=init, **kw
    )


def velocity_start(r: js.Robot) -> tuple[np.ndarray, np.ndarray]:
    """Every limited joint at its velocity limit toward its nearest limit, 10 % of its range away."""
    lim = r.limited
    q0, v0 = r.neutral(), np.zeros(r.nv)
    up = np.arange(lim.sum()) % 2 == 1
    span = (r.upper - r.lower)[lim]
    q0[r.q_index[lim]] = np.where(up, r.upper[lim] - 0.1 * span, r.lower[lim] + 0.1 * span)
    v0[lim] = np.where(up, 1.0, -1.0) * r.velocity_limit[lim]
    return q0, v0


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "scenario"),
    [(n, s) for n in ("panda", "ur5", "ur10", "kinova") for s in ("pd_upper", "pd_lower", "bang", "velocity")],
)
def test_the_limits_hold_behind_a_rate_clamp_where_the_unshielded_arm_crosses(name: str, scenario: str) -> None:
    r = robot(name)
    rate = r.torque_rate if np.isfinite(r.torque_rate).all() else 5.0 * r.effort_limit
    q0, v0 = r.neutral(), np.zeros(r.nv)
    if scenario == "pd_upper":
        nominal: js.Controller = js.JointPD(r, r.past_limit_target(0.3, "upper"), kp=400.0, kd=40.0)
    elif scenario == "pd_lower":
        nominal = js.JointPD(r, r.past_limit_target(0.3, "lower"), kp=100.0, kd=20.0)
    elif scenario == "bang":
        nominal = js.BangBang(r, 1)
    else:
        nominal = js.GravityCompensation(r)
        q0, v0 = velocity_start(r)
    shielded = js.Shield(r, torque_rate=rate).wrap(nominal)
    shielded.reset(applied=gravity(r, q0))
    run = run_behind_the_clamp(r, rate, shielded, q0, v0)
    lim = r.limited
    assert run.meta["rate_excess_steps"] == 0
    assert float(run.margin[:, lim].min()) >= 0.0, f"{name}/{scenario} crossed a limit"
    assert float(np.max(np.abs(run.v[:, lim]) / r.velocity_limit[lim])) <= 1.05
    if scenario != "velocity":
        bare = run_behind_the_clamp(r, rate, nominal, q0, v0, stop_on_violation=True)
        assert bare.violated, f"{name}/{scenario}: unshielded behind the clamp never crossed"


@pytest.mark.bench
def test_the_rate_bench_runs_its_scenarios_and_prints_its_table(capsys: pytest.CaptureFixture[str]) -> None:
    from jointshield.bench import rate, scenarios

    r = robot("panda")
    assert sorted(rate.rate_scenarios(r)) == sorted(
        ["pd100+", "pd100-", "pd400+", "pd400-", "bang+", "bang-", "vmax", "sine", "mass0.8", "mass1.2", "delay1"]
    )
    np.testing.assert_array_equal(scenarios.torque_rate_for(r), r.torque_rate)
    np.testing.assert_array_equal(scenarios.torque_rate_for(robot("ur5")), 5.0 * robot("ur5").effort_limit)
    held = rate.run_scenario(r, "bang+", duration=1.0)
    bare = rate.run_scenario(r, "bang+", duration=1.0, shielded=False)
    assert held.depth == 0.0 and held.excess_steps == 0
    assert bare.depth > 0.0
    assert rate.main(["--robots", "planar3", "--duration", "0.2"]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith("| planar3")]
    assert len(rows) == 11


def test_a_torque_applied_beyond_the_effort_limit_moves_back_at_the_rate() -> None:
    r = robot("panda")
    shield = js.Shield(r, torque_rate=PANDA_RATE)
    q, v = r.neutral(), np.zeros(r.nv)
    applied = np.array(r.effort_limit) + 10.0  # 10 N·m beyond every effort limit
    out = shield.torque(q, v, np.zeros(r.nv), applied=applied)
    np.testing.assert_allclose(out, applied - 1.0, rtol=0, atol=1e-12)


# ---------------------------------------------------------------------------------------------- model error
@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_robust_rows_hold_on_every_plant_within_the_inertia_error(name: str) -> None:
    """A model torque inside the rows :meth:`Envelope.robust` gives keeps the next-step speeds
    of real plants with every inertia scaled by ``h ∈ [1 − e, 1 + e]`` (Pinocchio's ABA on the
    scaled model) inside the original rows; on the boundary, the extreme plant meets them.
    """
    r = robot(name)
    assert not np.any(r.model.armature), "the scaled plants are exact only without rotor inertia"
    e, dt = 0.2, 1e-3
    shield = js.Shield(r, torque_rate=5.0 * r.effort_limit, inertia_error=e)
    env, data = shield.envelope, r.model.createData()
    plants = {h: scale_inertias(r.model, h) for h in (1.0 - e, 0.9, 1.0, 1.1, 1.0 + e)}
    rng = np.random.default_rng(3)
    dof = np.arange(r.nv)
    checked = 0
    for _ in range(40):
        q = r.random_configuration(rng)
        v = rng.uniform(-1.0, 1.0, r.nv) * r.speed_limit(2.0)
        tau = rng.uniform(-1.0, 1.0, r.nv) * r.effort_limit
        a_free = np.array(pin.aba(r.model, data, q, v, np.zeros(r.nv)))
        vn = v + np.array(pin.aba(r.model, data, q, v, tau)) * dt
        # rows around the model's next speeds, some met with room, some already past
        hi = vn + rng.uniform(-0.01, 0.1, r.nv)
        lo = vn - rng.uniform(-0.01, 0.1, r.nv)
        lo_r, hi_r = env.robust(dof, v, a_free, lo, hi)
        inside = (vn >= lo_r) & (vn <= hi_r)
        for h, model in plants.items():
            vp = v + np.array(pin.aba(model, model.createData(), q, v, tau)) * dt
            assert np.all(vp[inside] <= hi[inside] + 1e-9) and np.all(vp[inside] >= lo[inside] - 1e-9), h
        checked += int(inside.sum())
        # tight: a model speed on a robust upper bound puts the extreme plant on the original one
        vf = v + a_free * dt
        extreme = np.where(hi >= vf, 1.0 - e, 1.0 + e)
        np.testing.assert_allclose(vf + (hi_r - vf) / extreme, hi, rtol=0, atol=1e-12)
    assert checked > 50


@pytest.mark.parametrize("name", ["panda", "xarm7"])
def test_the_braking_rows_count_on_a_share_of_each_joints_own_jerk_here(name: str) -> None:
    """:meth:`Envelope.configuration_jerk` against Pinocchio's ABA: a joint's torque ramped
    alone at its rate for a short time changes its own acceleration at
    :math:`R_i (M^{-1})_{ii}`; the rows count on ``CONFIGURATION_JERK_SHARE`` of that on the
    heaviest plant, and never on less than the jerk every configuration allows.
    """
    from jointshield.shield.parameters import CONFIGURATION_JERK_SHARE

    r = robot(name)
    e, rate = 0.2, 5.0 * r.effort_limit
    shield = js.Shield(r, torque_rate=rate, inertia_error=e)
    env, data = shield.envelope, r.model.createData()
    lim = np.flatnonzero(r.limited)
    rng = np.random.default_rng(5)
    for _ in range(10):
        q = r.random_configuration(rng)
        v = rng.uniform(-1.0, 1.0, r.nv) * r.speed_limit(1.0)
        tau = rng.uniform(-0.5, 0.5, r.nv) * r.effort_limit
        minv = np.array(pin.computeMinverse(r.model, data, q))
        jerk = env.configuration_jerk(np.triu(minv) + np.triu(minv, 1).T)
        a0 = np.array(pin.aba(r.model, data, q, v, tau))
        h = 1e-4
        own = np.empty(lim.size)
        for k, i in enumerate(lim):
            ramped = tau.copy()
            ramped[i] += rate[i] * h
            own[k] = (np.array(pin.aba(r.model, data, q, v, ramped))[i] - a0[i]) / h
        np.testing.assert_allclose(
            jerk, np.maximum(CONFIGURATION_JERK_SHARE * own / (1.0 + e), shield.parameters.braking_jerk[lim]), rtol=1e-7
        )
        assert np.all(jerk >= shield.parameters.braking_jerk[lim])
        assert np.any(jerk > 1.5 * shield.parameters.braking_jerk[lim])


def test_each_joint_first_does_what_it_can_for_its_own_rows() -> None:
    """:func:`own_first` against a direct computation by Pinocchio's ABA: a joint is fixed at a
    bound of the box exactly when its position row, or its velocity row with the joint past its
    velocity limit, stays unmet with only its own torque moved to that bound (the velocity rows
    of joints below their limit never fix one; a row whose bounds cross, unmet both ways, fixes
    the joint at the bound that brakes it), and only those rows lose weight; the filter then
    keeps the fixed torques.
    """
    from jointshield.shield.envelope import Rows
    from jointshield.shield.filter import filter_torque, own_first
    from jointshield.shield.parameters import UNREACHABLE_SHARE

    r = robot("panda")
    data = r.model.createData()
    rng = np.random.default_rng(5)
    dt = 1e-3
    fixed_seen = free_seen = overspeed_fixed = crossed_fixed = 0
    for _ in range(40):
        q = r.random_configuration(rng)
        v = rng.uniform(-1.0, 1.0, r.nv) * r.velocity_limit
        tau = rng.uniform(-0.5, 0.5, r.nv) * r.effort_limit
        lower, upper = tau - 0.3, tau + 0.3
        a = np.array(pin.aba(r.model, data, q, v, tau))
        vn = v + a * dt
        dof = np.arange(r.nv)
        want = rng.uniform(-0.03, 0.03, r.nv)
        positions = int(rng.integers(2, r.nv))  # the rest are velocity rows
        limit = r.velocity_limit * rng.uniform(0.5, 1.5, r.nv)  # some joints past it, some below
        lo, hi = vn + want - 0.001, vn + want
        # some velocity rows whose bounds cross (a governor forbidding the decay it asks for)
        cross = (dof >= positions) & (rng.random(r.nv) < 0.5)
        lo, hi = np.where(cross, vn + 0.02, lo), np.where(cross, vn - 0.02, hi)
        limit = np.where(cross, 0.5 * np.abs(vn), limit)  # such a joint is past its limit
        rows = Rows(dof, lo, hi, np.full(r.nv, 1e6), limit, positions)
        minv = np.linalg.inv(pin.crba(r.model, data, q))
        first = own_first(rows, vn, minv, tau, lower, upper, dt)
        for i in dof:
            reach = {}
            for side, bound in (("lower", lower[i]), ("upper", upper[i])):
                moved = tau.copy()
                moved[i] = bound
                reach[side] = v[i] + float(pin.aba(r.model, data, q, v, moved)[i]) * dt
            down, up = rows.hi[i] < reach["lower"] - 1e-12, rows.lo[i] > reach["upper"] + 1e-12
            if i >= positions and abs(vn[i]) <= limit[i]:
                down = up = False
            if down and up:  # bounds that cross: the joint brakes toward zero speed
                down, up = vn[i] >= 0.0, vn[i] < 0.0
                crossed_fixed += 1
            assert first.fixed[i] == (down or up)
            if down or up:
                assert first.tau[i] == (lower[i] if down else upper[i])
                assert first.rows.weight[i] == rows.weight[i] * UNREACHABLE_SHARE
                fixed_seen += 1
                overspeed_fixed += int(i >= positions)
            else:
                assert first.tau[i] == tau[i] and first.rows.weight[i] == rows.weight[i]
                free_seen += 1
        out = filter_torque(v, tau, a, rows, minv, np.array(r.effort_limit), lower, upper, dt, own=True)
        np.testing.assert_array_equal(out.tau[first.fixed], first.tau[first.fixed])
        assert np.all(out.tau >= lower - 1e-9) and np.all(out.tau <= upper + 1e-9)
    assert fixed_seen > 10 and free_seen > 10 and overspeed_fixed > 3 and crossed_fixed > 3


def test_a_recovering_joint_pushes_until_its_acceleration_back_is_what_it_can_take_back() -> None:
    """:func:`own_first` with a :class:`Recovery`: a recovering joint whose row its torque cannot
    meet this step is fixed, within the box, at the torque whose acceleration back (the other
    torques as applied now, by Pinocchio's ABA) is ``GATHER_HEADROOM`` times its gather rate once
    it moves back; still moving out, the larger acceleration whose torque, ramped down at
    ``JERK_SHARE`` of its rate-limited jerk (its own response to a unit torque, by ABA), leaves it
    at its velocity limit back. Rows of joints that are not recovering still go to the bound of
    the box.
    """
    from jointshield.shield.envelope import Rows
    from jointshield.shield.filter import Recovery, own_first
    from jointshield.shield.parameters import GATHER_HEADROOM, JERK_SHARE

    r = robot("panda")
    data = r.model.createData()
    rng = np.random.default_rng(11)
    dt = 1e-3
    capped = {True: 0, False: 0}
    edge = 0
    for _ in range(60):
        q = r.random_configuration(rng)
        v = rng.uniform(-0.5, 0.5, r.nv) * r.velocity_limit
        held = rng.uniform(-0.5, 0.5, r.nv) * r.effort_limit
        tau = held + rng.uniform(-1.0, 1.0, r.nv)
        lower, upper = held - 5.0, held + 5.0  # a wide box, so the cap lands inside it
        rate = rng.uniform(20.0, 200.0, r.nv)
        a = np.array(pin.aba(r.model, data, q, v, tau))
        a_held = np.array(pin.aba(r.model, data, q, v, held))
        vn = v + a * dt
        dof = np.arange(r.nv)
        up = rng.random(r.nv) < 0.5  # the side each row pushes to, 5 rad/s out of reach
        lo, hi = np.where(up, vn + 5.0, -np.inf), np.where(up, np.inf, vn - 5.0)
        recovering = rng.random(r.nv) < 0.5
        rows = Rows(dof, lo, hi, np.full(r.nv, 1e6), r.velocity_limit, r.nv, recovering)
        gather = rng.uniform(2.0, 20.0, r.nv)
        minv = np.linalg.inv(pin.crba(r.model, data, q))
        recovery = Recovery(gather, held, a_held, v, r.velocity_limit, rate)
        first = own_first(rows, vn, minv, tau, lower, upper, dt, recovery)
        assert first.fixed.all()
        for i in dof:
            if not recovering[i]:
                assert first.tau[i] == (upper[i] if up[i] else lower[i])
                edge += 1
                continue
            if lower[i] < first.tau[i] < upper[i]:
                moved = held.copy()
                moved[i] = first.tau[i]
                a_i = float(pin.aba(r.model, data, q, v, moved)[i])
                back, speed_back = (a_i, v[i]) if up[i] else (-a_i, -v[i])
                want = GATHER_HEADROOM * gather[i]
                if speed_back <= 0.0:  # still moving out
                    moved[i] += 1.0
                    unit = float(pin.aba(r.model, data, q, v, moved)[i]) - a_i  # (M⁻¹)ᵢᵢ
                    jerk = JERK_SHARE * rate[i] * unit
                    want = max(want, float(np.sqrt(2.0 * jerk * (r.velocity_limit[i] - speed_back))))
                assert back == pytest.approx(want, abs=1e-6)
                capped[speed_back > 0.0] += 1
    assert capped[True] > 20 and capped[False] > 20 and edge > 20


def integrated_ramp(
    v: np.ndarray, a1: np.ndarray, a2: np.ndarray, dt: float, horizon: float, points: int = 200_001
) -> tuple[np.ndarray, np.ndarray]:
    """Displacement and speed at ``horizon`` for an acceleration ``a1`` over the first ``dt`` and
    then linear in time to ``a2``, by the trapezoidal rule on a grid of ``points``.
    """
    t = np.linspace(0.0, horizon, points)
    w = np.clip((t - dt) / (horizon - dt), 0.0, 1.0)[:, None]
    acc = a1 + w * (a2 - a1)
    h = t[1] - t[0]
    speed = v + np.concatenate([np.zeros((1, v.size)), np.cumsum(0.5 * h * (acc[1:] + acc[:-1]), axis=0)])
    x = np.sum(0.5 * h * (speed[1:] + speed[:-1]), axis=0)
    return x, speed[-1]


def test_the_lookahead_ramp_against_a_fine_integration() -> None:
    """:func:`ramp_weights`: the displacement and speed at the horizon under the period's
    acceleration and then the ramp, against a fine trapezoidal integration of that profile.
    """
    from jointshield.shield.lookahead import ramp_weights

    rng = np.random.default_rng(21)
    for dt in (1e-3, 4e-3):
        horizon = float(rng.uniform(0.05, 0.5))
        v, a1, a2 = rng.uniform(-2.0, 2.0, 5), rng.uniform(-50.0, 50.0, 5), rng.uniform(-50.0, 50.0, 5)
        c1, c2, e1, e2 = ramp_weights(dt, horizon)
        x, speed = integrated_ramp(v, a1, a2, dt, horizon)
        np.testing.assert_allclose(v * horizon + c1 * a1 + c2 * a2, x, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(v + e1 * a1 + e2 * a2, speed, rtol=1e-8, atol=1e-10)


def lookahead_at(
    name: str, rng: np.random.Generator, inertia_error: float
) -> tuple[js.Robot, Lookahead, tuple[np.ndarray, np.ndarray], np.ndarray, np.ndarray, np.ndarray]:
    """A lookahead of a rate-limited shield at a random state near the limits: the robot, the
    :class:`Lookahead`, ``(q, v)``, the candidate torque and its acceleration, and :math:`M^{-1}`.
    """
    r = robot(name)
    data = r.model.createData()
    shield = js.Shield(r, torque_rate=PANDA_RATE, inertia_error=inertia_error)
    lim = np.flatnonzero(r.limited)
    q = r.random_configuration(rng)
    side = rng.random(lim.size) < 0.5
    q[lim] = np.where(side, r.upper[lim], r.lower[lim]) + np.where(side, -1.0, 1.0) * rng.uniform(0.02, 0.3, lim.size)
    v = rng.uniform(-1.0, 1.0, r.nv) * r.velocity_limit
    tau = rng.uniform(-0.5, 0.5, r.nv) * r.effort_limit
    a0 = np.array(pin.aba(r.model, data, q, v, tau))
    free = np.array(pin.aba(r.model, data, q, v, np.zeros(r.nv))) if inertia_error else None
    minv = np.linalg.inv(pin.crba(r.model, data, q))
    p = shield.parameters
    center = 0.5 * (p.held_lower[lim] + p.held_upper[lim])
    la = Lookahead(
        lim,
        np.where(q[lim] > center, 1.0, -1.0),
        0.5 * (p.held_upper[lim] - p.held_lower[lim]) - np.abs(q[lim] - center),
        p.brake_acceleration[lim],
        np.full(lim.size, 300.0),
        rng.random(lim.size) < 0.8,
        p.reference_speed[lim],
        free,
        inertia_error,
        np.full(r.nv, PANDA_RATE),
        -np.array(r.effort_limit),
        np.array(r.effort_limit),
        0.174,
        np.ones(lim.size),
    )
    return r, la, (q, v), tau, a0, minv


def with_distance(la: Lookahead, distance: np.ndarray, trust: np.ndarray | None = None) -> Lookahead:
    """``la`` with the distances to the held limits ``distance`` (and the ``trust``)."""
    return Lookahead(
        la.limited, la.sign, distance, la.deceleration, la.jerk, la.active, la.unit, la.free,
        la.inertia_error, la.rate, la.lower, la.upper, la.horizon, la.trust if trust is None else trust,
    )  # fmt: skip


def predicted_stop(
    la: Lookahead,
    v: np.ndarray,
    a0: np.ndarray,
    minv: np.ndarray,
    scale: np.ndarray,
    dt: float,
    z1: np.ndarray,
    z2: np.ndarray,
    row: int,
    rows: LookaheadRows,
) -> float:
    """The quantity a lookahead row bounds, for the torque changes ``z1`` (this period, on
    every DoF) and ``z2`` (the ramp's end) per effort limit, by the fine integration: the
    displacement toward the limit plus the rate-limited brake's stopping distance.
    """
    i, h = int(rows.dof[row]), float(rows.plant[row])
    af = np.zeros(v.size) if la.free is None else la.free
    a1 = af + (a0 + minv @ (scale * z1) - af) / h
    a2 = af + (a0 + minv @ (scale * z2) - af) / h
    x, speed = integrated_ramp(v[[i]], a1[[i]], a2[[i]], dt, la.horizon, 20_001)
    k = int(np.flatnonzero(la.limited == i)[0])
    sg = la.sign[k]
    s = stopping_distance(np.array(sg * speed[0]), np.array(sg * a2[i]), la.deceleration[k], la.jerk[k])[0]
    return float(sg * x[0] + s)


@pytest.mark.parametrize(("inertia_error", "trusted"), [(0.0, False), (0.2, False), (0.2, True)])
def test_the_lookahead_rows_are_the_predicted_stop_linearised(inertia_error: float, trusted: bool) -> None:
    """Each row of :func:`lookahead_rows` at random states near panda's limits: its bound is the
    distance left to the held limit less the displacement at the horizon and the rate-limited
    brake's stopping distance from there, at the candidate, and its coefficients are their
    gradient in both torques, both against the fine integration of the ramp with Pinocchio's
    :math:`M^{-1}` and finite differences; on both plants within the inertia error. With a
    ``trust`` below 1, the ramp's end alone counts for that share of its gradient, and both
    torques moved together (the torque held over the horizon) for all of it.
    """
    from jointshield.shield.lookahead import lookahead_rows

    rng = np.random.default_rng(23)
    dt, checked, e = 1e-3, 0, 1e-4
    for _ in range(12):
        r, la, (q, v), tau, a0, minv = lookahead_at("panda", rng, inertia_error)
        trust = np.ones(la.limited.size)
        if trusted:
            trust = rng.uniform(0.1, 1.0, la.limited.size)
            la = with_distance(la, la.distance, trust)
        scale = np.array(r.effort_limit)
        free = np.flatnonzero(rng.random(r.nv) < 0.7)
        rows = lookahead_rows(la, v, a0, minv, free, scale, dt)
        if rows is None:
            continue
        zero = np.zeros(r.nv)
        for k in range(rows.bound.size):
            room = la.distance[la.limited == rows.dof[k]][0]
            at = predicted_stop(la, v, a0, minv, scale, dt, zero, zero, k, rows)
            assert rows.bound[k] == pytest.approx(room - at, rel=1e-6, abs=1e-7)
            for j in range(r.nv):
                dz = zero.copy()
                dz[j] = e
                up = predicted_stop(la, v, a0, minv, scale, dt, zero, dz, k, rows)
                down = predicted_stop(la, v, a0, minv, scale, dt, zero, -dz, k, rows)
                share = trust[la.limited == rows.dof[k]][0]
                assert rows.A[k, free.size + j] == pytest.approx(share * (up - down) / (2 * e), rel=1e-3, abs=1e-5)
                if j in free:  # this period's torque moves the ramp's start and, held, its end
                    up = predicted_stop(la, v, a0, minv, scale, dt, dz, dz, k, rows)
                    down = predicted_stop(la, v, a0, minv, scale, dt, -dz, -dz, k, rows)
                    both = rows.A[k, int(np.flatnonzero(free == j)[0])] + rows.A[k, free.size + j]
                    assert both == pytest.approx((up - down) / (2 * e), rel=1e-3, abs=1e-5)
            checked += 1
    assert checked > 20


@pytest.mark.parametrize("inertia_error", [0.0, 0.2])
def test_the_lookahead_reach_is_where_a_solution_takes_a_joint_past_the_watch(inertia_error: float) -> None:
    """:func:`lookahead_reach` at random torque changes for this period and the ramp's end:
    a DoF is reached exactly where, on some plant within the inertia error, the fine
    integration of the ramp plus the rate-limited brake's stop passes ``BRAKING_WATCH`` of the
    distance left; a DoF in ``watched`` gets rows wherever it is, with the same bound, marked
    ``near`` where the candidate itself takes it past the watch.
    """
    from jointshield.shield.lookahead import lookahead_reach, lookahead_rows
    from jointshield.shield.parameters import BRAKING_WATCH

    rng = np.random.default_rng(31)
    dt, seen, seen_near = 1e-3, {True: 0, False: 0}, {True: 0, False: 0}
    for _ in range(20):
        r, la, (q, v), tau, a0, minv = lookahead_at("panda", rng, inertia_error)
        scale = np.array(r.effort_limit)
        every = np.arange(r.nv)
        rows = lookahead_rows(la, v, a0, minv, every, scale, dt, watched=np.ones(r.nv, dtype=bool))
        assert rows is not None
        for k in range(rows.bound.size):  # every active DoF, each plant, room or not
            room = la.distance[la.limited == rows.dof[k]][0]
            zero = np.zeros(r.nv)
            stop = predicted_stop(la, v, a0, minv, scale, dt, zero, zero, k, rows)
            assert rows.bound[k] == pytest.approx(room - stop, rel=1e-6, abs=1e-7)
            assert rows.near[k] == (stop > BRAKING_WATCH * room)  # the rows the candidate calls for
            seen_near[bool(rows.near[k])] += 1
        plants = sorted(set(rows.plant.tolist()))
        assert rows.bound.size == len(plants) * int(la.active.sum())
        z1, z2 = rng.uniform(-0.05, 0.05, r.nv), rng.uniform(-0.5, 0.5, r.nv)
        reach = lookahead_reach(la, v, a0 + minv @ (scale * z1), a0 + minv @ (scale * z2), dt)
        for i in la.limited:
            k = np.flatnonzero(rows.dof == i)
            if not k.size:  # recovering: no rows, never reached
                assert not reach[i]
                continue
            room = la.distance[la.limited == i][0]
            stops = [predicted_stop(la, v, a0, minv, scale, dt, z1, z2, int(kk), rows) for kk in k]
            assert reach[i] == (max(stops) > BRAKING_WATCH * room)
            seen[bool(reach[i])] += 1
    assert seen[True] > 10 and seen[False] > 10
    assert seen_near[True] > 10 and seen_near[False] > 10


def test_slack_lookahead_rows_leave_the_filter_as_it_was() -> None:
    """Where the filter's torque without the lookahead keeps every lookahead row with room to
    spare, with the ramp held at the candidate, the filter finds the same torque with the
    lookahead: the ramp's end settles on the candidate and this period's torque meets the same
    next-step rows.
    """
    from jointshield.shield.envelope import Rows
    from jointshield.shield.filter import filter_torque
    from jointshield.shield.lookahead import lookahead_rows

    rng = np.random.default_rng(29)
    dt, compared = 1e-3, 0
    for _ in range(40):
        r, la, (q, v), tau, a0, minv = lookahead_at("panda", rng, 0.0)
        scale = np.array(r.effort_limit)
        dof = np.arange(r.nv)
        reach = lookahead_rows(with_distance(la, np.full(la.limited.size, 1e-9)), v, a0, minv, dof, scale, dt)
        if reach is None:  # no joint moves toward its limit
            continue
        room = np.full(la.limited.size, 1e3)  # 1.5 × the candidate's stop where a joint moves toward
        for k, i in enumerate(reach.dof):
            room[la.limited == i] = 1.5 * (1e-9 - reach.bound[k])
        far = with_distance(la, room)
        lower, upper = tau - 0.01, tau + 0.01
        vn = v + a0 * dt
        rows = Rows(dof, vn - 3e-5, vn - 1e-5, np.full(r.nv, 1e6), np.array(r.velocity_limit), 0)
        extra = lookahead_rows(far, v, a0, minv, dof, scale, dt)
        assert extra is not None
        plain = filter_torque(v, tau, a0, rows, minv, scale, lower, upper, dt)
        z = (plain.tau - tau) / scale
        if not np.all(extra.A[:, : r.nv] @ z < extra.bound):  # a lookahead row would bind
            continue
        ahead = filter_torque(v, tau, a0, rows, minv, scale, lower, upper, dt, lookahead=far)
        np.testing.assert_allclose(ahead.tau, plain.tau, atol=1e-7 * scale.max())
        assert np.abs(plain.tau - tau).max() > 0.001  # the next-step rows moved the torque
        compared += 1
    assert compared > 20


def soft_cost(x: np.ndarray, A: np.ndarray, weight: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The filter's cost of the torque change ``x`` per effort limit: its squared norm plus each
    row's weighted squared violation of ``[lo, hi]``, or, for a row whose bounds cross, its squared
    distance from their midpoint.
    """
    y = A @ x
    crossed = lo > hi
    miss = np.where(crossed, y - 0.5 * (lo + hi), np.maximum(lo - y, 0.0) + np.maximum(y - hi, 0.0))
    return float(x @ x + weight @ (miss * miss))


def test_a_row_whose_bounds_cross_is_held_at_their_midpoint_without_the_lookahead() -> None:
    """A row whose bounds cross (a governor forbidding the deceleration its decay asks for) has no
    slack that meets it: the filter holds it at the midpoint of its bounds and solves that problem
    with DAQP, without the lookahead, whose rows bind here. Its torque is the minimiser of the soft
    cost (each row's squared violations, a crossed row's distance from that midpoint) within the
    box: no costlier than SciPy's L-BFGS-B on that cost, and as near its point as the cost's
    strong convexity allows; and so is the bounded least squares the filter falls back on (at
    SciPy's default tolerance it stopped 1 % above the minimum on one of these). Keeping the
    lookahead there crossed xarm7 soak seed 100213 by 1.28 rad (docs/hardening.md section 8).
    """
    from scipy.optimize import minimize

    from jointshield.shield.envelope import Rows
    from jointshield.shield.filter import filter_torque, soft_rows_least_squares

    rng = np.random.default_rng(41)
    dt = 1e-3
    for _ in range(20):
        r, la, (q, v), tau, a0, minv = lookahead_at("panda", rng, 0.0)
        scale = np.array(r.effort_limit)
        lower, upper = tau - 0.5, tau + 0.5
        vn = v + a0 * dt
        unit = np.array(r.velocity_limit)
        lo, hi = vn + rng.uniform(-0.02, 0.0, r.nv), vn + rng.uniform(0.0, 0.02, r.nv)
        cross = rng.random(r.nv) < 0.4
        cross[int(rng.integers(r.nv))] = True
        step = rng.uniform(0.005, 0.03, r.nv)
        lo, hi = np.where(cross, vn + step, lo), np.where(cross, vn - step + rng.uniform(-0.01, 0.01, r.nv), hi)
        weight = 10.0 ** rng.uniform(3.0, 6.0, r.nv)
        rows = Rows(np.arange(r.nv), lo, hi, weight, unit, 0)
        near = with_distance(la, np.full(la.limited.size, 1e-3))  # every lookahead row binds
        ahead = filter_torque(v, tau, a0, rows, minv, scale, lower, upper, dt, lookahead=near)
        alone = filter_torque(v, tau, a0, rows, minv, scale, lower, upper, dt)
        assert ahead.solver == alone.solver == "daqp"
        np.testing.assert_array_equal(ahead.tau, alone.tau)
        A = (dt / unit)[:, None] * minv * scale
        bounds = (lo - vn) / unit, (hi - vn) / unit
        box = (lower - tau) / scale, (upper - tau) / scale
        ref = minimize(
            soft_cost,
            np.zeros(r.nv),
            args=(A, weight, *bounds),
            method="L-BFGS-B",
            bounds=list(zip(*box, strict=True)),
            options={"ftol": 1e-15, "gtol": 1e-12, "maxiter": 20000},
        ).x
        least = soft_cost(ref, A, weight, *bounds)
        mid = 0.5 * (lo + hi)
        pinned = (np.where(cross, mid, lo) - vn) / unit, (np.where(cross, mid, hi) - vn) / unit
        bvls = soft_rows_least_squares(
            A, weight, np.concatenate([box[0], pinned[0]]), np.concatenate([box[1], pinned[1]])
        )
        assert np.all(np.abs(ahead.tau - tau) <= 0.5 + 1e-9)
        for x in ((ahead.tau - tau) / scale, bvls):
            cost = soft_cost(x, A, weight, *bounds)
            assert cost <= least * (1.0 + 1e-7) + 1e-12
            # the cost is strongly convex (Hessian ≥ 2 I): the minimiser is within this of ``ref``
            assert np.sum((x - ref) ** 2) <= max(least - cost, 0.0) + 1e-9


@pytest.mark.parametrize(("cutoff", "dt"), [(100.0, 1e-3), (100.0, 4e-3), (30.0, 1e-3), (None, 1e-3)])
def test_the_filter_lag_is_its_step_response_delay_rounded_up(cutoff: float | None, dt: float) -> None:
    """:meth:`Actuator.lag` against the mean delay of the filter's step response, summed."""
    r = robot("planar3")
    state = js.Actuator(cutoff=cutoff).start(r, r.neutral(), dt, initial=np.zeros(r.nv))
    delay = 0.0
    for _ in range(5000):
        delay += 1.0 - float(state(np.ones(r.nv), r.neutral())[0])
    assert js.Actuator(cutoff=cutoff).lag(dt) == int(np.ceil(delay - 1e-6))


def scenario_run(name: str, scenario: str, cutoff: float | None = None, **shield: object) -> tuple[float, float]:
    """The deepest crossing [rad] and peak ``|v|/v_max`` of a rate-bench scenario, the shield
    told exactly ``shield`` (no inertia error and no latency unless given).
    """
    from jointshield.bench import rate

    options = {"inertia_error": 0.0, "latency": 0, **shield}
    run = rate.run_scenario(robot(name), scenario, cutoff=cutoff, **options)
    return run.depth, run.peak_speed


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["mass0.8", "mass1.2"])
def test_a_told_inertia_error_holds_xarm7_where_the_untold_shield_fails(scenario: str) -> None:
    """On plants 20 % lighter and heavier than the model, the shield told the error holds every
    limit where the untold one crosses or overshoots, within 1.05 × v_max (the heavier plant
    reached 1.09 × before the lookahead counted a planned torque change for what it does in the
    heaviest configuration).
    """
    untold, untold_speed = scenario_run("xarm7", scenario)
    told, speed = scenario_run("xarm7", scenario, inertia_error=0.2)
    assert untold > 0.0 or untold_speed > 1.05, "the shield not told of the error did as well: the test shows nothing"
    assert told == 0.0 and speed <= 1.05


@pytest.mark.slow
def test_told_the_filter_panda_keeps_its_speeds() -> None:
    """Behind libfranka's 100 Hz filter and one period of delay, the shield told only the delay
    overshoots the velocity limit by more than 5 %; told the filter's lag as latency it keeps
    1.05 ×; told the filter itself, it does better than that.
    """
    lag = js.Actuator(cutoff=100.0).lag(1e-3)
    _, delay_only = scenario_run("panda", "delay1", cutoff=100.0, latency=1, filter_cutoff=None)
    _, told_lag = scenario_run("panda", "delay1", cutoff=100.0, latency=1 + lag, filter_cutoff=None)
    depth, told = scenario_run("panda", "delay1", cutoff=100.0, latency=1)
    assert delay_only > 1.05 and told_lag <= 1.05
    assert depth == 0.0 and told < told_lag


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "seed"),
    [
        ("ur5", 51),
        ("xarm7", 46),
        ("panda", 63),
        ("panda", 71),
        ("panda", 107300),
        ("panda", 109597),
        ("ur5", 102631),
        ("ur5", 103377),
        ("panda", 106280),
        ("xarm7", 102771),
        ("xarm7", 100091),
        ("xarm7", 101184),
        ("xarm7", 102621),
        ("xarm7", 103467),
        ("panda", 104227),
        ("panda", 109440),
        ("panda", 106143),
        ("xarm7", 107431),
        ("xarm7", 103096),
        ("xarm7", 103392),
        ("xarm7", 104133),
        ("xarm7", 109747),
        ("xarm7", 100213),
        ("xarm7", 100565),
    ],
)
def test_soak_rollouts_that_once_crossed_behind_the_clamp_hold(name: str, seed: int) -> None:
    """Rate-limited soak rollouts that crossed before the rows were robust to the inertia error,
    each joint did what it could for its own rows first, the shield was told the filter's lag,
    (panda at 250 Hz, seeds 107300 and 109597) the braking rows counted on the jerk of the
    configuration rather than of the heaviest one, (ur5, seeds 102631 and 103377) a joint past
    its velocity limit braked with its own torque first, (panda at 250 Hz behind the filter,
    106280, and xarm7, 102771) a velocity row whose bounds cross braked its joint and the
    shield was told the filter, (xarm7, 100091) a recovering joint's push was capped, (xarm7
    101184, 102621 and 103467, panda 104227 and 109440) the cap let a joint still moving out
    push as far as it can take back, (panda 106143, xarm7 107431) the filter looked a
    reversal time ahead, and (xarm7 103096, 103392, 104133 and 109747) the lookahead counted a
    planned torque change for what it does in the heaviest configuration and gave rows to the
    joints the filter's solution takes toward their limits; xarm7 100213 and 100565 crossed
    where the filter kept the lookahead in a problem with a row whose bounds cross.
    """
    from jointshield.bench import soak

    result = soak.run_rollout(name, seed, rate_limited=1.0)
    assert result.rollout.rate_limited
    assert result.violation_depth == 0.0 and result.finite and result.rate_excess_steps == 0


#: Rollouts of the rate-limited soak (seeds 100000–109999, ``--rate-limited 1``) that cross on
#: this version (docs/hardening.md section 8).
STILL_CROSSING = [("xarm7", 104995)]


@pytest.mark.slow
@pytest.mark.parametrize(("name", "seed"), STILL_CROSSING)
def test_the_soak_rollouts_documented_to_cross_still_cross_within_the_rate(name: str, seed: int) -> None:
    """The rate-limited soak's crossings on this version, replayed: each stays finite and within
    the rate, and still crosses; one that holds after a change fails here, to be moved to the
    rollouts that hold (and out of the docs' list).
    """
    from jointshield.bench import soak

    result = soak.run_rollout(name, seed, rate_limited=1.0)
    assert result.finite and result.rate_excess_steps == 0 and result.torque_step_ratio <= 1.0 + 1e-9
    assert result.violation_depth > 0.0, f"{name} {seed} holds now: move it to the rollouts that hold"
