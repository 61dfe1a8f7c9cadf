"""The limits hold on the 1 kHz zero-order-hold loop with plant clipping, where the same
scenario unshielded crosses them."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

import jointshield as js

Scenario = Callable[[js.Robot], list[tuple[str, js.controllers.Controller, np.ndarray, np.ndarray, float]]]


def _pd_past(robot: js.Robot, side: int) -> js.JointPD:
    qt = robot.neutral()
    lim = robot.limited
    qt[robot.q_index[lim]] = (robot.upper if side > 0 else robot.lower)[lim] + side * 0.3
    return js.JointPD(robot, qt, kp=100.0, kd=20.0)


def pd_past_limits(robot: js.Robot):
    q0 = robot.neutral()
    return [
        (f"pd_{name}", _pd_past(robot, side), q0, np.zeros(robot.nv), 2.0)
        for name, side in (("upper", 1), ("lower", -1))
    ]


def velocity_limit_start(robot: js.Robot):
    """Each limited joint at its velocity limit toward its nearest limit, 10 % of its range away."""
    runs = []
    for j in np.flatnonzero(robot.limited):
        q0 = robot.neutral()
        v0 = np.zeros(robot.nv)
        rng = robot.upper[j] - robot.lower[j]
        q0[robot.q_index[j]] = robot.lower[j] + 0.1 * rng
        v0[j] = -robot.velocity_limit[j]
        runs.append((f"vlim_{robot.dof_names[j]}", js.GravityCompensation(robot), q0, v0, 1.0))
    return runs


def bang_bang(robot: js.Robot):
    q0 = robot.neutral()
    return [(f"bangbang_{s:+d}", js.BangBang(robot, s), q0, np.zeros(robot.nv), 2.0) for s in (1, -1)]


def zero_torque(robot: js.Robot):
    """The arm falls under gravity from configurations 10 % of each range from the limits."""
    runs = []
    lim = robot.limited
    for name, frac in (("near_lower", 0.1), ("near_upper", 0.9)):
        q0 = robot.neutral()
        q0[robot.q_index[lim]] = robot.lower[lim] + frac * (robot.upper[lim] - robot.lower[lim])
        runs.append((f"zero_{name}", js.ZeroTorque(robot), q0, np.zeros(robot.nv), 2.0))
    return runs


ALL = [pd_past_limits, velocity_limit_start, bang_bang, zero_torque]
CASES = {name: ALL for name in ("planar3", "panda", "ur5", "ur10", "xarm7", "ur3", "so101", "baxter", "z1", "kinova")}

#: The arms the fast tier runs every scenario on; the others are marked slow.
FAST = ("planar3", "panda")
PARAMS = [
    pytest.param(robot, scenario, id=f"{robot}-{scenario.__name__}", marks=() if robot in FAST else pytest.mark.slow)
    for robot, scenarios in CASES.items()
    for scenario in scenarios
]


@pytest.fixture(scope="module")
def robots() -> dict[str, tuple[js.Robot, js.Shield]]:
    out = {}
    for name in CASES:
        robot = js.Robot.load(name)
        out[name] = (robot, js.Shield(robot, control_dt=1e-3))
    return out


@pytest.mark.parametrize(("name", "scenario"), PARAMS)
def test_limits_hold_where_unshielded_violates(robots, name: str, scenario: Scenario) -> None:
    robot, shield = robots[name]
    lim = robot.limited
    unshielded_violations = 0
    for label, controller, q0, v0, duration in scenario(robot):
        safe = js.simulate(robot, shield.wrap(controller), q0, v0, duration=duration, control_dt=1e-3)
        assert np.all(safe.margin[:, lim] > 0.0), f"{name}/{label}: min margin {safe.min_margin[lim].min():.3g} rad"
        assert np.all(np.isfinite(safe.tau[:-1]))
        assert np.all(np.abs(safe.tau[:-1]) <= robot.effort_limit * (1 + 1e-12)), f"{name}/{label}: torque over effort"
        bare = js.simulate(robot, controller, q0, v0, duration=duration, control_dt=1e-3, stop_on_violation=True)
        unshielded_violations += bool(bare.violated)
    # the same scenarios without the shield cross a limit, so this test can fail
    assert unshielded_violations >= 1, f"{name}/{scenario.__name__}: unshielded run never violated"
