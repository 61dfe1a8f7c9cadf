"""Velocity limits, faults in the loop and chatter of the default shield, per arm.

Run ``python -m jointshield.bench.faults velocity|faults|chatter [--robots panda ur5 …]``;
``chatter --figure PATH`` also draws the per-step torque change of every arm.

* ``velocity``: peak ``|v|/v_max`` while the nominal asks for more speed than allowed: a joint PD
  from the lower limits to 0.3 rad past the upper limits (``kp`` 2000 N·m/rad), and bang-bang.
* ``faults``: the smallest margin to a limit [rad] (negative: violated) of a joint PD pushing
  0.3 rad past the upper limits, with one fault at a time: plant inertias scaled, Gaussian noise
  on q or v, whole control periods of delay (with the shield told of it, ``latency``, and not),
  a 250 Hz loop.
* ``chatter``: a joint PD (gains scaled by each joint's inertia, :func:`stiff_pd`) holding every
  joint 0.3 rad past its upper limit; after the approach transient (``--settle`` s) the largest
  per-step change of the shield's torque as a share of the effort limit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..controllers import BangBang, Controller, JointPD
from ..errors import ConfigurationError
from ..robot import Robot
from ..shield import Shield
from ..simulation import simulate
from ..trajectory import Trajectory
from .soak import scaled_plant

__all__ = ["DEFAULT_ROBOTS", "FaultRun", "chatter", "fault_run", "main", "stiff_pd", "velocity_tolerance"]

DEFAULT_ROBOTS = ("panda", "ur3", "ur5", "ur10", "xarm7", "z1", "so101", "kinova", "baxter", "talos_arm")
FAULTS = ("none", "mass", "q_noise", "v_noise", "delay", "dt")


def _past_upper(robot: Robot, overshoot: float = 0.3) -> np.ndarray:
    return robot.past_limit_target(overshoot)


def _speed_ratio(robot: Robot, traj: Trajectory) -> float:
    lim = robot.limited & (robot.velocity_limit > 0)
    return float(np.max(np.abs(traj.v[:, lim]) / robot.velocity_limit[lim]))


def velocity_tolerance(robot: Robot, *, duration: float = 1.5, kp: float = 2000.0) -> dict[str, float]:
    """Peak ``|v|/v_max`` over the limited joints and the minimum margin [rad] per scenario:
    ``"pd"`` (from near the lower limits to past the upper limits) and ``"bangbang"`` (+ and −).
    """
    shield = Shield(robot)
    lim = robot.limited
    q0 = robot.neutral()
    q0[robot.q_index[lim]] = robot.lower[lim] + 0.1 * (robot.upper[lim] - robot.lower[lim])
    out: dict[str, float] = {}
    runs: dict[str, Controller] = {
        "pd": JointPD(robot, _past_upper(robot), kp=kp, kd=2.0 * np.sqrt(kp)),
        "bangbang+": BangBang(robot, 1.0),
        "bangbang-": BangBang(robot, -1.0),
    }
    for name, nominal in runs.items():
        traj = simulate(robot, shield.wrap(nominal), q0 if name == "pd" else robot.neutral(), duration=duration)
        out[f"{name} speed"] = _speed_ratio(robot, traj)
        out[f"{name} margin"] = float(traj.min_margin[lim].min())
    return out


@dataclass(frozen=True)
class FaultRun:
    """One faulted run: the fault, its level, the minimum margin [rad] and peak ``|v|/v_max``."""

    robot: str
    fault: str
    level: float
    min_margin: float
    peak_speed_ratio: float
    worst_joint: str


def fault_run(
    robot: Robot, fault: str, level: float, *, duration: float = 2.0, seed: int = 0, **shield_options: object
) -> FaultRun:
    """Run a joint PD pushing 0.3 rad past every upper limit (``kp`` 200) with one fault.

    Parameters
    ----------
    fault:
        ``"none"``, ``"mass"`` (plant masses and inertias × ``level``), ``"q_noise"`` /
        ``"v_noise"`` (standard deviation ``level`` [rad], [rad/s]), ``"delay"`` (``level``
        control periods) or ``"dt"`` (control period ``level`` [s] for the shield and the loop).
    shield_options:
        Passed to :class:`~jointshield.Shield` (``latency=`` to tell it of the delay,
        ``inertia_error=`` of the inertia error).
    """
    if fault not in FAULTS:
        raise ConfigurationError(f"fault must be one of {', '.join(FAULTS)}; got {fault!r}")
    dt = level if fault == "dt" else 1e-3
    shield = Shield(robot, control_dt=dt, **shield_options)  # type: ignore[arg-type]
    nominal = JointPD(robot, _past_upper(robot), kp=200.0, kd=20.0)
    kwargs: dict[str, object] = {}
    if fault == "mass":
        kwargs["plant"] = scaled_plant(robot, level)
    elif fault == "q_noise":
        kwargs["q_noise"] = level
    elif fault == "v_noise":
        kwargs["v_noise"] = level
    elif fault == "delay":
        kwargs["delay"] = int(level)
    traj = simulate(robot, shield.wrap(nominal), robot.neutral(), duration=duration, control_dt=dt, seed=seed,
                    **kwargs)  # type: ignore[arg-type]  # fmt: skip
    m = traj.min_margin
    lim = np.flatnonzero(robot.limited)
    worst = int(lim[np.argmin(m[lim])])
    return FaultRun(robot.name, fault, level, float(m[worst]), _speed_ratio(robot, traj), robot.dof_names[worst])


def stiff_pd(robot: Robot, shield: Shield, hz: float = 5.0) -> JointPD:
    """A joint PD to 0.3 rad past every upper limit whose gains scale with each joint's inertia:
    ``kp = ω² M_ii,max``, ``kd = 2 ω M_ii,max`` (critically damped at ``hz``), so it is stable on
    the 1 kHz zero-order-hold loop on every joint (a fixed ``kd`` of 20 N·m·s/rad on a wrist of
    0.01 kg·m² is unstable at 1 kHz by itself, and its oscillation is not the shield's chatter).
    """
    m = np.where(shield.parameters.inertia_max > 0.0, shield.parameters.inertia_max, 1.0)
    w = 2.0 * np.pi * hz
    return JointPD(robot, _past_upper(robot), kp=w * w * m, kd=2.0 * w * m)


def chatter(
    robot: Robot, *, duration: float = 2.0, settle: float = 1.0
) -> tuple[float, str, float, str, np.ndarray, np.ndarray]:
    """Per-step torque change of a PD pushing every joint 0.3 rad past its upper limit
    (:func:`stiff_pd`).

    Returns
    -------
    tuple
        After ``settle`` [s]: the largest ``|Δτ|/effort`` on a joint held at its limit (depth into
        its band ≥ 0.9) and that joint; the largest over all joints and that joint; the times
        ``(N,)`` and the per-step largest change over the held joints ``(N,)``.
    """
    shield = Shield(robot)
    traj = simulate(robot, shield.wrap(stiff_pd(robot, shield)), robot.neutral(), duration=duration)
    tau = traj.tau[:-1]
    d = np.abs(np.diff(tau, axis=0)) / robot.effort_limit
    t = traj.t[1:-1]
    held = np.zeros_like(d, dtype=bool)
    lim = np.flatnonzero(robot.limited)
    for k in range(d.shape[0]):
        held[k, lim] = shield.depth(traj.q[k + 1]) >= 0.9
    late = t >= settle
    d_held = np.where(held, d, 0.0)
    j_held = int(np.argmax(d_held[late].max(axis=0)))
    j_all = int(np.argmax(d[late].max(axis=0)))
    return (
        float(d_held[late].max()),
        robot.dof_names[j_held],
        float(d[late].max()),
        robot.dof_names[j_all],
        t,
        d_held.max(axis=1),
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Run one of the measurements and print a Markdown table; returns the exit status."""
    from ..cli import faults_parser

    args = faults_parser().parse_args(None if argv is None else list(argv))
    robots = [Robot.load(n) for n in args.robots]
    if args.what == "velocity":
        print("| robot | PD peak abs(v)/vmax | PD min margin [rad] | bang-bang + | margin | bang-bang − | margin |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for r in robots:
            o = velocity_tolerance(r)
            print(f"| {r.name} | {o['pd speed']:.3f} | {o['pd margin']:.4f} | {o['bangbang+ speed']:.3f} | "
                  f"{o['bangbang+ margin']:.4f} | {o['bangbang- speed']:.3f} | {o['bangbang- margin']:.4f} |")  # fmt: skip
    elif args.what == "faults":
        levels: dict[str, list[float]] = {
            "none": [0.0],
            "mass": [0.8, 1.2],
            "q_noise": [1e-4, 3e-4, 1e-3, 3e-3],
            "v_noise": [1e-3, 1e-2, 3e-2, 1e-1],
            "delay": [1, 2, 3],
            "delay, latency told": [1, 2, 3],
            "mass, inertia_error 0.2 told": [0.8, 1.2],
            "dt": [2e-3, 4e-3],
        }
        if args.wide:
            levels = {"q_noise": [1e-2, 3e-2], "v_noise": [0.3, 1.0], "mass": [0.9, 0.95, 1.05, 1.1]}
        print("| robot | fault | level | min margin [rad] | peak abs(v)/vmax | worst joint |")
        print("|---|---|---:|---:|---:|---|")
        for r in robots:
            for fault, lv in levels.items():
                for level in lv:
                    if fault.startswith("delay,"):
                        f = fault_run(r, "delay", level, latency=int(level))
                    elif fault.startswith("mass,"):
                        f = fault_run(r, "mass", level, inertia_error=0.2)
                    else:
                        f = fault_run(r, fault, level)
                    print(f"| {r.name} | {fault} | {level:g} | {f.min_margin:.2e} | {f.peak_speed_ratio:.3f} | "
                          f"{f.worst_joint} |", flush=True)  # fmt: skip
    else:
        print(f"| robot | max abs(Δτ)/effort per step on a joint held at its limit, after {args.settle:g} s | joint "
              "| max over all joints | joint |")  # fmt: skip
        print("|---|---:|---|---:|---|")
        curves = {}
        for r in robots:
            peak, joint, peak_all, joint_all, t, d = chatter(r, duration=args.duration, settle=args.settle)
            curves[r.name] = (t, d)
            print(f"| {r.name} | {peak:.4f} | {joint} | {peak_all:.4f} | {joint_all} |", flush=True)
        if args.figure:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(9, 4.5))
            for name, (t, d) in curves.items():
                ax.semilogy(t, np.maximum(d, 1e-6), lw=0.8, label=name)
            ax.axhline(0.05, color="k", ls="--", lw=1, label="5 % per step")
            ax.axvline(args.settle, color="grey", ls=":", lw=1)
            ax.set_xlabel("t [s]")
            ax.set_ylabel("max |Δτ|/effort per 1 ms step, joints at their limit")
            ax.set_title("Shield torque change, PD pushing every joint 0.3 rad past its upper limit")
            ax.legend(fontsize=7, ncol=2)
            fig.tight_layout()
            fig.savefig(args.figure, dpi=110)
            print(f"wrote {args.figure}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
