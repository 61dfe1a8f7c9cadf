"""The compiled loop of :func:`jointshield.simulate` against its Python loop, the reference.

Both loops run the same controller, the same noise draws, delay, torque interface, clip,
external torque and plant period; every row of the trajectory must agree. Where the extension
is not built these tests skip, unless ``JOINTSHIELD_REQUIRE_NATIVE=1`` (``.ci/run`` sets it).
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np
import pytest
from urdfs import loadable_arms

import jointshield as js
from jointshield.actuator import gravity
from jointshield.bench.soak import scaled_plant
from jointshield.shield import compiled
from jointshield.simulation import LOOP_CHUNK

REQUIRED = os.environ.get("JOINTSHIELD_REQUIRE_NATIVE", "") == "1"
pytestmark = pytest.mark.skipif(
    not REQUIRED and compiled.native is None, reason=f"compiled loop not built: {compiled.unavailable_reason()}"
)

ARMS = loadable_arms()
FAST_ARM = "panda"
COLUMNS = ("t", "q", "v", "tau_nominal", "tau", "tau_applied", "margin")


def _arm(name: str) -> Any:
    return pytest.param(name, marks=[] if name == FAST_ARM else [pytest.mark.slow], id=name)


def _effort(robot: js.Robot) -> np.ndarray:
    e = np.asarray(robot.effort_limit, dtype=float)
    return np.where((e > 0.0) & np.isfinite(e), e, 1.0)


def _both(robot: js.Robot, make: Any, q0: np.ndarray, v0: np.ndarray, **options: Any) -> tuple[Any, Any]:
    """The run of a fresh ``make()`` controller in the compiled loop and in the Python loop."""
    runs = []
    for loop in ("compiled", "python"):
        runs.append(js.simulate(robot, make(), q0, v0, loop=loop, **options))
    fast, slow = runs
    assert fast.meta["loop"] == "compiled" and slow.meta["loop"] == "python"
    return fast, slow


def _agree(fast: Any, slow: Any, robot: js.Robot) -> None:
    assert len(fast.t) == len(slow.t)
    scale = _effort(robot)
    for name in COLUMNS:
        got, want = getattr(fast, name), getattr(slow, name)
        finite = np.isfinite(want)
        # NaN rows (no torque after the last state) and infinite margins (unlimited DoFs) alike
        assert np.array_equal(got[~finite], want[~finite], equal_nan=True), name
        tol = 1e-9 * (scale if name.startswith("tau") else 1.0)
        err = np.abs(np.where(finite, got, 0.0) - np.where(finite, want, 0.0))
        assert (err <= tol).all(), f"{name}: {err.max()}"
    same = {k: v for k, v in fast.meta.items() if k != "loop"}
    assert same == {k: v for k, v in slow.meta.items() if k != "loop"}


def _start(robot: js.Robot, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    # away from the limits, at speeds the shield can stop (some URDFs have placeholder limits of
    # 1000 rad/s)
    q = robot.random_configuration(rng, margin=0.2)
    return q, 0.2 * rng.uniform(-1.0, 1.0, robot.nv) * np.minimum(robot.speed_limit(1.0), 2.0)


def _toward_limits(robot: js.Robot) -> js.JointPD:
    target = robot.neutral()
    lim = robot.limited
    target[robot.q_index[lim]] = robot.upper[lim] + 0.3
    return js.JointPD(robot, target, kp=400.0, kd=40.0)


@pytest.mark.parametrize("name", [_arm(n) for n in ARMS])
def test_the_loops_agree_on_a_shielded_run(name: str) -> None:
    robot = js.Robot.load(name)
    shield = js.Shield(robot)
    q0, v0 = _start(robot, np.random.default_rng(1))
    _agree(*_both(robot, lambda: shield.wrap(_toward_limits(robot)), q0, v0, duration=0.3), robot)


#: finger_edu's URDF has placeholder effort limits (1000 N·m on links of grams): the test's
#: external push, 1 % of them, makes the 0.1 ms Euler plant diverge there, in both loops alike.
PLACEHOLDER_LIMITS = {"finger_edu"}


@pytest.mark.parametrize("name", [_arm(n) for n in ARMS if n not in PLACEHOLDER_LIMITS])
def test_the_loops_agree_under_every_fault_at_once(name: str) -> None:
    # noise on q and v, a period of delay, a heavier plant, an external torque and a rate-limited,
    # filtered interface, the shield told of them; longer than one chunk of the compiled loop
    robot = js.Robot.load(name)
    rate = 5.0 * _effort(robot)
    shield = js.Shield(robot, latency=1, inertia_error=0.2, torque_rate=rate, filter_cutoff=100.0)
    q0, v0 = _start(robot, np.random.default_rng(2))
    held = gravity(robot, q0)
    push = np.random.default_rng(3).normal(size=(2000, robot.nv)) * 0.01 * _effort(robot)

    def external(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        return push[int(round(t / 1e-3))]

    def make() -> Any:
        wrapped = shield.wrap(_toward_limits(robot))
        wrapped.reset(applied=held)
        return wrapped

    duration = 1.2 * LOOP_CHUNK * 1e-3
    fast, slow = _both(robot, make, q0, v0, duration=duration, plant=scaled_plant(robot, 1.2), q_noise=1e-3,
                       v_noise=1e-2, delay=1, seed=7, external=external,
                       actuator=js.Actuator(torque_rate=rate, cutoff=100.0), actuator_initial=held)  # fmt: skip
    _agree(fast, slow, robot)
    assert not np.array_equal(fast.q[1:, 0], fast.q[:-1, 0])  # it moved


def test_the_loops_agree_behind_the_franka_interface_and_count_the_same_excess() -> None:
    # an unshielded bang-bang behind libfranka's interface (gravity added by the robot, the
    # filter on, the rate limiter off) exceeds the rate; both loops count the same periods
    robot = js.Robot.load("panda")
    q0, v0 = _start(robot, np.random.default_rng(4))

    def make() -> Any:
        bang = js.BangBang(robot, np.ones(robot.nv))
        return lambda t, q, v: bang(t, q, v) - gravity(robot, q)

    fast, slow = _both(robot, make, q0, v0, duration=0.2, actuator=js.Actuator.franka(), clip=False)
    _agree(fast, slow, robot)
    assert fast.meta["rate_excess_steps"] > 0
    assert fast.meta["rate_excess"] == pytest.approx(slow.meta["rate_excess"], rel=1e-12)


def test_the_loops_stop_at_the_same_crossing() -> None:
    robot = js.Robot.load("panda")
    fast, slow = _both(robot, lambda: js.BangBang(robot, np.ones(robot.nv)), robot.neutral(), None, duration=2.0,
                       stop_on_violation=True)  # fmt: skip
    _agree(fast, slow, robot)
    assert len(fast.t) < 2001 and (fast.margin[-1] < 0.0).any()
    assert np.isnan(fast.tau[-1]).all()


def test_outputs_the_python_loop_converts_are_converted_alike() -> None:
    # a controller returning a list of ints, with a nominal torque that is a tuple
    robot = js.Robot.load("panda")

    class Listing:
        last_nominal: tuple[float, ...] = ()

        def __call__(self, t: float, q: np.ndarray, v: np.ndarray) -> list[int]:
            self.last_nominal = tuple(range(robot.nv))
            return [int(k % 3) for k in range(robot.nv)]

    fast, slow = _both(robot, Listing, robot.neutral(), None, duration=0.05)
    _agree(fast, slow, robot)
    assert np.array_equal(fast.tau_nominal[0], np.arange(robot.nv))


@pytest.mark.parametrize(
    ("output", "message"),
    [
        (lambda nv: np.zeros(nv + 1), "controller returned shape"),
        (lambda nv: np.full(nv, np.nan), "controller returned non-finite torque at t=0.003"),
        (lambda nv: ["a"] * nv, "controller output must be a real numeric array"),
    ],
)
def test_bad_controller_output_fails_alike(output: Any, message: str) -> None:
    robot = js.Robot.load("panda")

    def bad(t: float, q: np.ndarray, v: np.ndarray) -> Any:
        return output(robot.nv) if t > 0.0025 else np.zeros(robot.nv)

    errors = []
    for loop in ("compiled", "python"):
        with pytest.raises(js.InvalidInputError, match=message) as info:
            js.simulate(robot, bad, robot.neutral(), duration=0.01, loop=loop)
        errors.append(str(info.value))
    assert errors[0] == errors[1]


def test_bad_external_torque_and_a_raising_controller_fail_alike() -> None:
    robot = js.Robot.load("panda")
    zero = js.GravityCompensation(robot)
    for loop in ("compiled", "python"):
        with pytest.raises(js.InvalidInputError, match="external torque must be finite"):
            js.simulate(robot, zero, robot.neutral(), duration=0.01, loop=loop, external=lambda t, q, v: [1.0])

        def fails(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
            raise KeyError("from the controller")

        with pytest.raises(KeyError, match="from the controller"):
            js.simulate(robot, fails, robot.neutral(), duration=0.01, loop=loop)


def test_a_diverging_plant_fails_alike() -> None:
    robot = js.Robot.load("panda")
    huge = np.full(robot.nv, 1e300)
    errors = []
    for loop in ("compiled", "python"):
        with pytest.raises(js.InvalidInputError, match="the plant diverged at t=") as info:
            js.simulate(robot, lambda t, q, v: huge, robot.neutral(), duration=0.01, loop=loop, clip=False)
        errors.append(str(info.value))
    assert errors[0] == errors[1]


def test_the_loop_option(monkeypatch: pytest.MonkeyPatch) -> None:
    robot = js.Robot.load("panda")
    zero = js.GravityCompensation(robot)
    assert js.simulate(robot, zero, robot.neutral(), duration=0.01).meta["loop"] == "compiled"
    rk4 = js.simulate(robot, zero, robot.neutral(), duration=0.01, integrator="rk4")
    assert rk4.meta["loop"] == "python"
    with pytest.raises(js.ConfigurationError, match="RK4"):
        js.simulate(robot, zero, robot.neutral(), duration=0.01, integrator="rk4", loop="compiled")
    with pytest.raises(js.ConfigurationError, match="loop must be"):
        js.simulate(robot, zero, robot.neutral(), duration=0.01, loop="fast")  # type: ignore[arg-type]
    monkeypatch.setenv("JOINTSHIELD_STEP", "python")
    assert js.simulate(robot, zero, robot.neutral(), duration=0.01).meta["loop"] == "python"
    with pytest.raises(js.ConfigurationError, match="JOINTSHIELD_STEP=python"):
        js.simulate(robot, zero, robot.neutral(), duration=0.01, loop="compiled")


def test_the_caller_s_arrays_are_left_alone() -> None:
    robot = js.Robot.load("panda")
    q0, v0 = _start(robot, np.random.default_rng(5))
    initial = gravity(robot, q0)
    kept = q0.copy(), v0.copy(), initial.copy()
    js.simulate(robot, js.GravityCompensation(robot), q0, v0, duration=0.02, q_noise=1e-3,
                actuator=js.Actuator(torque_rate=1000.0), actuator_initial=initial)  # fmt: skip
    for got, want in zip((q0, v0, initial), kept, strict=True):
        assert np.array_equal(got, want)
