"""Rate-limited actuators: the shield behind a torque-rate clamp, per arm and scenario.

Run ``python -m jointshield.bench.rate [--robots panda ur5 …] [--cutoff 100]``. Each arm runs at
1 kHz behind :class:`~jointshield.Actuator` clamping every joint's torque change at its rate
(:func:`~jointshield.bench.scenarios.torque_rate_for`: the profile's, e.g. panda's 1000 N·m/s,
else 5 × effort per second), the shield told that rate
and the torque applied at the start (the arm held against gravity), in these scenarios:

* ``pd100+``, ``pd100-``, ``pd400+``, ``pd400-``: a joint PD (``kp`` 100 or 400 N·m/rad) to
  0.3 rad past every upper (+) or lower (−) limit;
* ``bang+``, ``bang-``: full-effort bang-bang;
* ``vmax``: every joint at its velocity limit toward its nearest limit from 10 % of its range;
* ``sine``: a PD tracking a sinusoid of 55 % of each range about its middle (grazing the
  limits);
* ``mass0.8``, ``mass1.2``: the first PD on a plant with every inertia scaled, the shield told
  ``inertia_error=0.2``;
* ``delay1``: the first lower PD with one control period of delay, the shield told
  ``latency=1``.

Behind the low-pass filter (``--cutoff``) the shield is told the filter too
(``filter_cutoff``): it decides the torque that comes out of the filter and sends the command
that gives it.

For each: the deepest crossing of a URDF limit [rad], the peak ``|v|/v_max``, and the periods
whose command changed faster than the rate.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from ..actuator import Actuator
from ..controllers import BangBang, Controller, GravityCompensation, JointPD
from ..inertia import scale_inertias
from ..robot import Robot
from ..shield import Shield
from ..simulation import simulate
from .scenarios import torque_rate_for
from .soak import INERTIA_ERROR

__all__ = ["DEFAULT_ROBOTS", "RateRun", "main", "rate_scenarios", "run_scenario"]

DEFAULT_ROBOTS = ("panda", "ur5", "ur10", "xarm7", "kinova")


@dataclass(frozen=True)
class RateRun:
    """One scenario behind the clamp."""

    robot: str
    scenario: str
    depth: float
    peak_speed: float
    excess_steps: int


@dataclass(frozen=True)
class _Scenario:
    nominal: Controller | Callable[[float, np.ndarray, np.ndarray], np.ndarray]
    q0: np.ndarray
    v0: np.ndarray
    plant: Robot | None = None
    delay: int = 0
    inertia_error: float = 0.0


def _sine(robot: Robot) -> Callable[[float, np.ndarray, np.ndarray], np.ndarray]:
    lim = robot.limited
    span = robot.upper[lim] - robot.lower[lim]
    mid = robot.neutral()
    center = 0.5 * (robot.upper[lim] + robot.lower[lim])
    pd = JointPD(robot, mid, kp=300.0, kd=35.0)
    phase = np.arange(lim.sum())

    def nominal(t: float, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        target = mid.copy()
        target[robot.q_index[lim]] = center + 0.55 * span * np.sin(np.pi * t + phase)
        pd.q_target = target
        return pd(t, q, v)

    return nominal


def rate_scenarios(robot: Robot) -> dict[str, _Scenario]:
    """The scenarios of the module docstring."""
    mid, rest = robot.neutral(), np.zeros(robot.nv)
    out: dict[str, _Scenario] = {}
    for kp in (100.0, 400.0):
        for side, sign in (("upper", "+"), ("lower", "-")):
            out[f"pd{kp:.0f}{sign}"] = _Scenario(
                JointPD(robot, robot.past_limit_target(0.3, side), kp, 2 * kp**0.5), mid, rest
            )
    out["bang+"], out["bang-"] = _Scenario(BangBang(robot, 1), mid, rest), _Scenario(BangBang(robot, -1), mid, rest)
    lim = robot.limited
    up = np.arange(lim.sum()) % 2 == 1
    span = (robot.upper - robot.lower)[lim]
    q0, v0 = mid.copy(), rest.copy()
    q0[robot.q_index[lim]] = np.where(up, robot.upper[lim] - 0.1 * span, robot.lower[lim] + 0.1 * span)
    v0[lim] = np.where(up, 1.0, -1.0) * robot.speed_limit(1.0)[lim]
    out["vmax"] = _Scenario(GravityCompensation(robot), q0, v0)
    out["sine"] = _Scenario(_sine(robot), mid, rest)
    for s in (0.8, 1.2):
        plant = Robot(scale_inertias(robot.model, s), name=f"{robot.name}×{s:g}")
        pd = JointPD(robot, robot.past_limit_target(0.3), 100.0, 20.0)
        out[f"mass{s:g}"] = _Scenario(pd, mid, rest, plant, inertia_error=INERTIA_ERROR)
    out["delay1"] = _Scenario(JointPD(robot, robot.past_limit_target(0.3, "lower"), 100.0, 20.0), mid, rest, None, 1)
    return out


def run_scenario(
    robot: Robot,
    name: str,
    *,
    cutoff: float | None = None,
    duration: float = 2.0,
    shielded: bool = True,
    **shield_options: Any,
) -> RateRun:
    """Run one scenario of :func:`rate_scenarios` behind the rate clamp (and ``cutoff`` [Hz]).
    ``shield_options`` override the shield's options (by default the scenario's
    ``inertia_error``, its delay as ``latency`` and the filter as ``filter_cutoff``).
    """
    sc = rate_scenarios(robot)[name]
    rate = torque_rate_for(robot)
    held = np.array(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), sc.q0))
    controller = sc.nominal
    actuator = Actuator(torque_rate=rate, cutoff=cutoff)
    if shielded:
        options = {"latency": sc.delay, "filter_cutoff": cutoff, "inertia_error": sc.inertia_error, **shield_options}
        wrapped = Shield(robot, torque_rate=rate, **options).wrap(sc.nominal)
        wrapped.reset(applied=held)
        controller = wrapped
    traj = simulate(
        robot,
        controller,
        sc.q0,
        sc.v0,
        duration=duration,
        plant=sc.plant,
        delay=sc.delay,
        actuator=actuator,
        actuator_initial=held,
        stop_on_violation=not shielded,
    )
    lim = robot.limited
    return RateRun(
        robot.name,
        name,
        max(0.0, -float(traj.margin[:, lim].min())),
        float(np.max(np.abs(traj.v[:, lim]) / robot.speed_limit()[lim])),
        int(traj.meta["rate_excess_steps"]),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table of the module docstring."""
    from ..cli import rate_parser

    args = rate_parser().parse_args(argv)
    print("| robot | rate [N·m/s] | scenario | deepest crossing [rad] | peak v/v_max | steps over the rate |")
    print("|---|---|---|---:|---:|---:|")
    for name in args.robots:
        robot = Robot.load(name)
        rate = torque_rate_for(robot)
        label = f"{rate[0]:g}" if np.all(rate == rate[0]) else "5 × effort"
        for scenario in rate_scenarios(robot):
            r = run_scenario(robot, scenario, cutoff=args.cutoff, duration=args.duration)
            print(
                f"| {name} | {label} | {scenario} | {r.depth:.4f} | {r.peak_speed:.3f} | {r.excess_steps} |", flush=True
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
