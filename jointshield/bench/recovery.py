"""Recovery from beyond a limit: time to return, peak torque and peak speed per arm and joint.

Run ``python -m jointshield.bench.recovery [--robots panda ur5 …] [--past 0.05] [--share 0]``.
For every limited joint of every arm, the arm starts at the middle of its limits with that one
joint ``past`` [rad] (plus ``share`` of its range) beyond its upper limit, at rest, under a
nominal joint PD that holds the start state (so the nominal pushes to stay outside). The
default shield (``outside="recover"``) must bring the joint back inside with the torque within
the effort limits, then keep it inside. The table reports the time to return [s] (first
control period with the joint inside), whether it stayed inside afterwards, the peak
``|τ|/effort`` and the peak ``|v|/v_max`` over all joints.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ..controllers import JointPD
from ..errors import ConfigurationError
from ..robot import Robot
from ..shield import Shield
from ..simulation import simulate

__all__ = ["DEFAULT_ROBOTS", "RecoveryResult", "main", "measure_recovery"]

#: The example-robot-data arms with limited joints that load and can be shielded.
DEFAULT_ROBOTS = ("panda", "ur3", "ur5", "ur10", "xarm7", "z1", "so101", "kinova", "baxter", "talos_arm")


@dataclass(frozen=True)
class RecoveryResult:
    """One recovery run.

    Attributes
    ----------
    robot, joint:
        Robot and the joint started beyond its limit.
    side:
        ``"upper"`` or ``"lower"``.
    past:
        How far beyond the limit the joint started [rad].
    time_to_return:
        First time [s] the joint was inside its limits (``inf`` if it never returned).
    stayed_inside:
        The joint did not leave its limits again after returning, and no other joint left its limits.
    peak_effort_ratio:
        Largest ``|τ|/effort`` of the shield's torque over all joints and the run.
    peak_speed_ratio:
        Largest ``|v|/v_max`` over all limited joints and the run.
    peak_speed_joint:
        The joint where that peak speed occurred.
    finite:
        Every torque was finite.
    """

    robot: str
    joint: str
    side: str
    past: float
    time_to_return: float
    stayed_inside: bool
    peak_effort_ratio: float
    peak_speed_ratio: float
    peak_speed_joint: str
    finite: bool


def measure_recovery(
    robot: Robot,
    joint: str,
    *,
    side: str = "upper",
    past: float = 0.05,
    share: float = 0.0,
    duration: float = 1.5,
    control_dt: float = 1e-3,
    kp: float = 100.0,
    kd: float = 20.0,
    shield: Shield | None = None,
) -> RecoveryResult:
    """Start ``joint`` beyond its ``side`` limit and measure the shield's recovery.

    Parameters
    ----------
    robot:
        The arm.
    joint:
        A limited joint of ``robot``.
    side:
        ``"upper"`` or ``"lower"``.
    past:
        Distance beyond the limit [rad], added to ``share`` of the joint's range.
    share:
        Share of the joint's range added to ``past``.
    duration, control_dt:
        Length of the run and control period [s].
    kp, kd:
        Gains of the nominal PD that holds the start state [N·m/rad], [N·m·s/rad].
    shield:
        The shield (default ``Shield(robot, control_dt=control_dt)``).
    """
    if side not in ("upper", "lower"):
        raise ConfigurationError(f"side must be 'upper' or 'lower'; got {side!r}")
    i = robot.dof_index(joint)
    if not robot.limited[i]:
        limited = [n for n, lim in zip(robot.dof_names, robot.limited, strict=True) if lim]
        raise ConfigurationError(f"joint {joint!r} is not limited; limited joints are: {', '.join(limited)}")
    sh = shield if shield is not None else Shield(robot, control_dt=control_dt)
    lo, up = float(robot.lower[i]), float(robot.upper[i])
    d = past + share * (up - lo)
    q0 = robot.neutral()
    q0[robot.q_index[i]] = up + d if side == "upper" else lo - d
    nominal = JointPD(robot, q0, kp=kp, kd=kd)
    traj = simulate(robot, sh.wrap(nominal), q0, duration=duration, control_dt=control_dt)
    inside = traj.margin[:, i] > 0.0
    k = int(np.argmax(inside)) if inside.any() else -1
    t_ret = float(traj.t[k]) if k >= 0 else float("inf")
    others = np.delete(traj.margin, i, axis=1)
    stayed = k >= 0 and bool(inside[k:].all()) and bool((others[np.isfinite(others)] >= 0.0).all())
    tau = traj.tau[:-1]
    lim = robot.limited
    vmax = robot.speed_limit()
    speed = np.where(lim, np.abs(traj.v) / vmax, 0.0)
    j_peak = int(np.argmax(speed.max(axis=0)))
    return RecoveryResult(
        robot=robot.name,
        joint=joint,
        side=side,
        past=d,
        time_to_return=t_ret,
        stayed_inside=stayed,
        peak_effort_ratio=float(np.max(np.abs(tau) / robot.effort_limit)),
        peak_speed_ratio=float(speed.max()),
        peak_speed_joint=robot.dof_names[j_peak],
        finite=bool(np.isfinite(tau).all()),
    )


def table(results: Sequence[RecoveryResult]) -> str:
    """Format results as a Markdown table."""
    head = "| robot | joint | side | past [rad] | time to return [s] | stayed inside | peak abs(τ)/effort | peak abs(v)/vmax | at joint |"
    rule = "|---|---|---|---:|---:|---|---:|---:|---|"
    rows = [
        f"| {r.robot} | {r.joint} | {r.side} | {r.past:.3f} | {r.time_to_return:.3f} | "
        f"{'yes' if r.stayed_inside else 'NO'} | {r.peak_effort_ratio:.3f} | {r.peak_speed_ratio:.3f} | {r.peak_speed_joint} |"
        for r in results
    ]
    return "\n".join([head, rule, *rows])


def main(argv: Sequence[str] | None = None) -> int:
    """Run the recovery benchmark and print the table; returns the exit status."""
    from ..cli import recovery_parser

    args = recovery_parser().parse_args(None if argv is None else list(argv))
    results = []
    for name in args.robots:
        robot = Robot.load(name)
        shield = Shield(robot, control_dt=args.control_dt)
        for i in np.flatnonzero(robot.limited):
            for side in args.sides:
                r = measure_recovery(
                    robot,
                    robot.dof_names[i],
                    side=side,
                    past=args.past,
                    share=args.share,
                    duration=args.duration,
                    control_dt=args.control_dt,
                    shield=shield,
                )
                results.append(r)
                if args.json:
                    import json

                    print(json.dumps(asdict(r)), flush=True)
    if not args.json:
        print(table(results))
    bad = [r for r in results if not (r.stayed_inside and r.finite and r.peak_effort_ratio <= 1.0 + 1e-9)]
    print(f"\n{len(results)} runs; {len(bad)} did not return and stay inside within the effort limits")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
