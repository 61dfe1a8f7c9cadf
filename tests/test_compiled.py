"""The compiled shield step against the Python step, the reference, on every arm.

Where the extension is not built these tests skip, unless ``JOINTSHIELD_REQUIRE_NATIVE=1``
(``.ci/run`` sets it), which makes its absence a failure.
"""

from __future__ import annotations

import copy
import os
from typing import Any

import numpy as np
import pinocchio as pin
import pytest
from urdfs import loadable_arms

import jointshield as js
from jointshield.inertia import inverse_mass_matrix
from jointshield.robot import example_robot_data_dir
from jointshield.shield import compiled

REQUIRED = os.environ.get("JOINTSHIELD_REQUIRE_NATIVE", "") == "1"
needs_native = pytest.mark.skipif(
    not REQUIRED and compiled.native is None, reason=f"compiled step not built: {compiled.unavailable_reason()}"
)

ARMS = loadable_arms()
#: The arm the fast tier runs on; the others are marked slow.
FAST_ARM = "panda"
#: Agreement asked of the two steps, as a share of each DoF's effort limit.
TOLERANCE = 1e-9


def _arm(name: str) -> Any:
    return pytest.param(name, marks=[] if name == FAST_ARM else [pytest.mark.slow], id=name)


def _robot(name: str) -> js.Robot:
    if name == "talos_reduced":  # 32 DoFs, every one limited
        return js.Robot.from_urdf(example_robot_data_dir() / "talos_data/robots/talos_reduced.urdf", name=name)
    return js.Robot.load(name)


def _effort(robot: js.Robot) -> np.ndarray:
    e = np.asarray(robot.effort_limit, dtype=float)
    return np.where((e > 0.0) & np.isfinite(e), e, 1.0)


def _rate(robot: js.Robot) -> np.ndarray:
    """The soak's rate: the arm's published one, else five effort limits per second."""
    published = np.asarray(robot.torque_rate, dtype=float)
    return published if np.isfinite(published).all() else np.maximum(5.0 * _effort(robot), 1.0)


#: Shield options per case: the default shield; the soak's rate-limited shield behind a 100 Hz
#: filter; the same with gravity added by the robot; outside="raise"; no governor and no clip.
CASES: dict[str, dict[str, Any]] = {
    "default": {},
    "rate": {"inertia_error": 0.2, "margin": 0.02, "filter_cutoff": 100.0},
    "rate_gravity_robot": {"inertia_error": 0.2, "filter_cutoff": 100.0, "gravity": "robot"},
    "raise": {"outside": "raise"},
    "loose": {"govern_velocity": False, "clip": False},
}


def _pair(robot: js.Robot, case: str) -> tuple[js.Shield, js.Shield]:
    opts = dict(CASES[case])
    if case.startswith("rate"):
        opts["torque_rate"] = _rate(robot)
        opts["margin"] = np.minimum(0.02, 0.04 * (robot.upper - robot.lower))
    return js.Shield(robot, step="compiled", **opts), js.Shield(robot, step="python", **opts)


def _states(robot: js.Robot, shield: js.Shield, n: int, rng: np.random.Generator):
    """``n`` random ``(q, v, tau, applied)``: every limited joint free, or each free or in its
    band, or each free, in its band or beyond its held range (into its margin and up to 0.05 rad
    past its URDF limit); speeds up to 2 %, 30 % or
    150 % of v_max and torques within 2 %, 30 % or 120 % of the effort limits of g(q), one pair per
    state; the torque applied now within 0.2 % of the effort limits of the nominal.
    """
    lim = np.flatnonzero(robot.limited)
    band = shield.parameters.band
    effort = _effort(robot)
    vmax = robot.speed_limit(1.0)
    data = robot.model.createData()
    for _ in range(n):
        q = robot.neutral()
        regions = [("free",), ("free", "band"), ("free", "band", "beyond")][rng.integers(3)]
        for i in lim:
            lo, up = robot.lower[i], robot.upper[i]
            side = rng.choice((-1.0, 1.0))
            region = rng.choice(regions)
            edge = up if side > 0 else lo
            if region == "free":
                x = 0.5 * (lo + up) + rng.uniform(-0.25, 0.25) * (up - lo)
            elif region == "band":
                x = edge - side * rng.uniform(0.0, 1.2) * band[i]
            else:
                x = edge + side * rng.uniform(-0.03, 0.05)
            q[robot.q_index[i]] = x
        speed, push = [(0.02, 0.02), (0.3, 0.3), (1.5, 1.2)][rng.integers(3)]
        v = rng.uniform(-speed, speed, robot.nv) * vmax
        tau = pin.computeGeneralizedGravity(robot.model, data, q) + rng.uniform(-push, push, robot.nv) * effort
        applied = np.clip(tau + rng.uniform(-0.002, 0.002, robot.nv) * effort, -effort, effort)
        yield q, v, tau, applied


def _compare(fast: js.Shield, ref: js.Shield, q, v, tau, applied, effort) -> float:
    """Both steps on one state: the largest difference per effort limit of their torques and
    histories; the same error where the Python step raises one. Where DAQP stopped short on one
    of the reference's problems (``step_counts["stopped_short"]``: it then solves without the
    lookahead or by bounded least squares, where eiquadprog solved), 0 if the compiled torque
    is finite and within the effort limits and the rate's reach.
    """
    short = ref.step_counts["stopped_short"]
    try:
        want = ref.torque(q, v, tau, applied=applied)
    except js.JointShieldError as exc:
        with pytest.raises(type(exc)) as got:
            fast.torque(q, v, tau, applied=applied)
        assert str(got.value) == str(exc)
        return 0.0
    out = fast.torque(q, v, tau, applied=applied)
    assert np.all(np.isfinite(out))
    if ref.step_counts["stopped_short"] > short:
        if fast.torque_rate is not None and fast.filter_cutoff is None:
            assert np.all(np.abs(out - applied) <= fast.torque_rate * fast.control_dt * (1 + 1e-12) + 1e-12)
        return 0.0
    worst = float(np.max(np.abs(out - want) / effort))
    if ref.last_torque is not None:
        worst = max(worst, float(np.max(np.abs(fast.last_torque - ref.last_torque) / effort)))
    return worst


@needs_native
def test_the_extension_is_there_where_it_is_required() -> None:
    assert compiled.available() or not REQUIRED, compiled.unavailable_reason()
    assert compiled.status().startswith("compiled")
    assert compiled.pinocchio_headers() is not None
    assert js.Shield(js.Robot.load("panda")).step == "compiled"


@needs_native
@pytest.mark.parametrize("name", [_arm(n) for n in [*ARMS, "talos_reduced"]])
def test_the_rebuilt_model_is_pinocchios(name: str) -> None:
    # Pinocchio's own ABA, M⁻¹ and g(q) on the Python model against the extension's on its copy.
    robot = _robot(name)
    model = robot.model
    data = model.createData()
    rebuilt = compiled.rebuild(model)
    assert not isinstance(rebuilt, str), rebuilt
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = pin.randomConfiguration(model, robot.neutral() - 1.0, robot.neutral() + 1.0)
        v = rng.normal(size=robot.nv)
        tau = rng.normal(size=robot.nv) * _effort(robot)
        a = np.array(pin.aba(model, data, q, v, tau))
        np.testing.assert_allclose(rebuilt.aba(q, v, tau), a, rtol=1e-10, atol=1e-10 * np.abs(a).max())
        minv = inverse_mass_matrix(model, data, q)
        np.testing.assert_allclose(rebuilt.minverse(q), minv, rtol=1e-10, atol=1e-10 * np.abs(minv).max())
        g = np.array(pin.computeGeneralizedGravity(model, data, q))
        np.testing.assert_allclose(rebuilt.gravity(q), g, rtol=1e-10, atol=1e-12 + 1e-10 * np.abs(g).max())


@needs_native
@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("name", [_arm(n) for n in ARMS])
def test_the_steps_agree_on_random_states(name: str, case: str) -> None:
    robot = _robot(name)
    fast, ref = _pair(robot, case)
    effort = _effort(robot)
    rate = case.startswith("rate")
    worst = 0.0
    data = robot.model.createData()
    for q, v, tau, applied in _states(robot, ref, 300, np.random.default_rng(7)):
        if ref.gravity == "robot":  # the robot adds g(q) to what it is sent and reports
            g = pin.computeGeneralizedGravity(robot.model, data, q)
            tau, applied = tau - g, applied - g
        worst = max(worst, _compare(fast, ref, q, v, tau, applied if rate else None, effort))
    assert worst <= TOLERANCE
    counts = fast.step_counts
    answered = ref.step_counts["python"]
    assert counts["compiled"] + counts["python"] == answered
    assert counts["python"] <= 0.02 * answered, counts  # eiquadprog stopped short
    if name in ("panda", "ur5", "xarm7"):  # the soak's arms: both ways through the compiled step
        assert 0 < counts["filtered"] < counts["compiled"], counts


@needs_native
@pytest.mark.parametrize("case", ["default", "rate"])
@pytest.mark.parametrize("name", [_arm(n) for n in ARMS])
def test_the_steps_agree_along_a_rollout(name: str, case: str) -> None:
    # From the middle of every range, an overdamped PD to the middle of every upper band: the way
    # across, the band, the braking rows and the governor, at the states the Python step makes.
    # The compiled step is asked at each state with the Python step's history.
    robot = _robot(name)
    fast, ref = _pair(robot, case)
    effort = _effort(robot)
    lim = robot.limited
    q0, target = robot.neutral(), robot.neutral()
    q0[robot.q_index[lim]] = 0.5 * (robot.lower[lim] + robot.upper[lim])
    target[robot.q_index[lim]] = robot.upper[lim] - 0.5 * ref.parameters.band[lim]
    rate = case == "rate"
    if rate:
        ref.reset(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q0))
    nominal = js.JointPD(robot, target, kp=10.0, kd=20.0)
    worst: list[float] = []

    def control(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        tau = np.asarray(nominal(t, q, v), dtype=float)
        before = ref.last_torque
        worst.append(_compare(fast, ref, q, v, tau, before, effort))
        if rate:  # the Python step's own history goes on
            ref.reset(before)
        return ref.torque(q, v, tau)

    js.simulate(robot, control, q0, duration=1.0)
    assert max(worst) <= TOLERANCE
    counts = fast.step_counts
    assert counts["compiled"] == len(worst) and counts["python"] == 0, counts
    assert ref.step_counts["stopped_short"] == 0


@needs_native
def test_input_the_python_step_converts_or_rejects_is_handed_to_it() -> None:
    robot = js.Robot.load("panda")
    fast, ref = js.Shield(robot, step="compiled"), js.Shield(robot, step="python")
    q, v = robot.neutral(), np.zeros(robot.nv)
    tau = np.arange(robot.nv, dtype=float)
    # a list and an int array are converted by the Python step
    np.testing.assert_array_equal(fast.torque(list(q), list(v), list(tau)), ref.torque(q, v, tau))
    np.testing.assert_array_equal(fast.torque(q, v, tau.astype(int)), ref.torque(q, v, tau.astype(int)))
    bad = tau.copy()
    bad[2] = np.nan
    for args in ((q, v, bad), (q, v[:3], tau), (q[::-1][::-1][:, None], v, tau)):
        with pytest.raises(js.InvalidInputError) as want:
            ref.torque(*args)
        with pytest.raises(js.InvalidInputError) as got:
            fast.torque(*args)
        assert str(got.value) == str(want.value)
    assert fast.step_counts == {"compiled": 0, "python": 2, "filtered": 0, "stopped_short": 0}
    # a rate-limited shield without a history: the Python step's error
    rated = js.Shield(robot, torque_rate=1000.0, step="compiled")
    with pytest.raises(js.InvalidInputError, match="no torque history"):
        rated.torque(q, v, tau)
    # and nothing the caller passed was changed
    np.testing.assert_array_equal(tau, np.arange(robot.nv, dtype=float))


@needs_native
def test_copies_keep_their_own_history() -> None:
    # deep and shallow copies each carry the compiled step's torque history of their own
    robot = js.Robot.load("panda")
    shield = js.Shield(robot, torque_rate=1000.0)
    q, v = robot.neutral(), np.zeros(robot.nv)
    g = np.array(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q))
    shield.reset(g)
    twin = copy.deepcopy(shield)
    assert twin.step == "compiled"
    a = shield.torque(q, v, g + 50.0)
    b = twin.torque(q, v, g + 50.0)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(a - g, 1.0)  # one period's reach: 1000 N·m/s · 1 ms
    shallow = copy.copy(shield)
    shield.torque(q, v, g + 50.0)  # only the original moves on
    np.testing.assert_allclose(shield.last_torque - g, 2.0)
    np.testing.assert_allclose(twin.last_torque - g, 1.0)
    np.testing.assert_allclose(shallow.last_torque - g, 1.0)


def test_the_step_option() -> None:
    robot = js.Robot.load("panda")
    assert js.Shield(robot, step="python").step == "python"
    python = js.Shield(robot, step="python")
    python.torque(robot.neutral(), np.zeros(robot.nv), np.zeros(robot.nv))
    assert python.step_counts == {"compiled": 0, "python": 1, "filtered": 0, "stopped_short": 0}
    with pytest.raises(js.ConfigurationError, match="step must be 'auto', 'compiled' or 'python'"):
        js.Shield(robot, step="fast")  # type: ignore[arg-type]
    with pytest.raises(js.ConfigurationError, match="Banded barrier only, not Atanh"):
        js.Shield(robot, barrier=js.Atanh(), step="compiled")
    assert js.Shield(robot, barrier=js.Atanh()).step == "python"
    shield = js.Shield(robot)
    with pytest.raises(AttributeError, match="Shield.clip is fixed at construction"):
        shield.clip = False


@needs_native
def test_the_environment_switch(monkeypatch: pytest.MonkeyPatch) -> None:
    robot = js.Robot.load("panda")
    monkeypatch.setenv("JOINTSHIELD_STEP", "python")
    assert js.Shield(robot).step == "python"
    assert compiled.status().startswith("python (JOINTSHIELD_STEP=python")
    assert js.Shield(robot, step="compiled").step == "compiled"  # asked for by name, it runs


@needs_native
@pytest.mark.parametrize("name", [_arm(n) for n in ARMS])
def test_the_compiled_plant_period_is_the_python_loop(name: str) -> None:
    # One period of ten semi-implicit Euler steps by the extension against the Python loop of
    # pin.aba and pin.integrate, on random states.
    from jointshield.simulation import Integrator

    robot = _robot(name)
    fast = Integrator(robot, 1e-4, 10, "euler")
    assert fast.native is not None
    slow = Integrator(robot, 1e-4, 10, "euler")
    slow.native = None
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = pin.randomConfiguration(robot.model, robot.neutral() - 1.0, robot.neutral() + 1.0)
        v = rng.normal(size=robot.nv)
        tau = rng.normal(size=robot.nv) * _effort(robot)
        for got, want in zip(fast.period(q, v, tau), slow.period(q, v, tau), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    # a non-finite input goes to the Python loop, which hands it on
    bad = np.full(robot.nv, np.nan)
    assert np.isnan(fast.period(robot.neutral(), bad, np.zeros(robot.nv))[1]).all()
    # a torque that blows the state up gives a non-finite state, as the Python loop does
    # (Pinocchio's debug assertions, which would abort the process, are compiled out)
    huge = np.full(robot.nv, 1e300)
    got, want = (
        fast.period(robot.neutral(), np.zeros(robot.nv), huge),
        slow.period(robot.neutral(), np.zeros(robot.nv), huge),
    )
    assert not np.all(np.isfinite(got[1])) and not np.all(np.isfinite(want[1]))


@needs_native
@pytest.mark.parametrize("gravity", ["included", "robot"])
@pytest.mark.parametrize("name", [_arm(n) for n in ARMS])
def test_the_compiled_prediction_is_the_python_one(name: str, gravity: str) -> None:
    # Shield.predict (a shield told its latency predicts the state it acts on) by the extension
    # against the Python loop of pin.aba and pin.integrate
    robot = _robot(name)
    fast = js.Shield(robot, latency=2, gravity=gravity)
    slow = js.Shield(robot, latency=2, gravity=gravity, step="python")
    rng = np.random.default_rng(8)
    for _ in range(20):
        q = pin.randomConfiguration(robot.model, robot.neutral() - 1.0, robot.neutral() + 1.0)
        v = rng.normal(size=robot.nv)
        sent = rng.normal(size=(2, robot.nv)) * _effort(robot)
        for got, want in zip(fast.predict(q, v, sent), slow.predict(q, v, sent), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
    # a list is converted, and a non-finite torque refused, by the Python step
    q = robot.neutral()
    listed = fast.predict(q.tolist(), [0.0] * robot.nv, [[0.0] * robot.nv])
    np.testing.assert_allclose(listed[0], slow.predict(q, np.zeros(robot.nv), np.zeros((1, robot.nv)))[0])
    with pytest.raises(js.InvalidInputError, match="sent has non-finite entries"):
        fast.predict(q, np.zeros(robot.nv), np.full((1, robot.nv), np.nan))
