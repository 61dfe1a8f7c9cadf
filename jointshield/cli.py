"""The ``jointshield`` command: ``demo``, ``simulate``, ``info``, ``view`` and ``bench``.

Every subcommand returns an exit status; errors raised as
:class:`~jointshield.errors.JointShieldError` print ``error: <message>`` to stderr and give 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .controllers import BangBang, Controller, GravityCompensation, JointPD, ZeroTorque
from .errors import ConfigurationError, JointShieldError
from .robot import Robot
from .shield import Shield
from .simulation import simulate
from .trajectory import Trajectory

__all__ = ["main"]

CONTROLLERS = ("pd", "gravity", "zero", "bangbang")
TARGETS = ("upper", "lower", "mid")
#: How far past each limit the demo's PD target lies [rad].
DEMO_OVERSHOOT = 0.3


def _target(robot: Robot, where: str, overshoot: float = DEMO_OVERSHOOT) -> np.ndarray:
    """Return a PD target ``(nq,)``.

    Every limited DoF is ``overshoot`` [rad] past its upper or lower limit, or at the middle of
    its range.
    """
    q = robot.neutral()
    lim = robot.limited
    idx = robot.q_index[lim]
    if where == "upper":
        q[idx] = robot.upper[lim] + overshoot
    elif where == "lower":
        q[idx] = robot.lower[lim] - overshoot
    elif where != "mid":
        raise ConfigurationError(f"target must be one of {', '.join(TARGETS)}; got {where!r}")
    return q


def _controller(robot: Robot, kind: str, target: str, kp: float, kd: float) -> Controller:
    if kind == "pd":
        return JointPD(robot, _target(robot, target), kp=kp, kd=kd)
    if kind == "gravity":
        return GravityCompensation(robot)
    if kind == "zero":
        return ZeroTorque(robot)
    if kind == "bangbang":
        return BangBang(robot, -1.0 if target == "lower" else 1.0)
    raise ConfigurationError(f"controller must be one of {', '.join(CONTROLLERS)}; got {kind!r}")


def _fmt(x: float, spec: str = ".4f") -> str:
    return "-" if not np.isfinite(x) else format(x, spec)


def _table(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Format rows as a GitHub-flavoured Markdown table."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    line = "| " + " | ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)) + " |"
    rule = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in rows]
    return "\n".join([line, rule, *body])


def comparison_table(robot: Robot, shielded: Trajectory, unshielded: Trajectory) -> str:
    """Per-joint minimum margin [rad] and peak ``|τ|/effort`` of two runs, as a Markdown table."""
    ms, mu = shielded.min_margin, unshielded.min_margin
    es, eu = shielded.peak_effort_ratio(robot.effort_limit), unshielded.peak_effort_ratio(robot.effort_limit)
    rows = [
        [name, _fmt(ms[i]), _fmt(es[i], ".3f"), _fmt(mu[i]), _fmt(eu[i], ".3f")]
        for i, name in enumerate(robot.dof_names)
    ]
    headers = ["joint", "shielded min margin [rad]", "shielded peak |τ|/effort", "unshielded min margin [rad]",
               "unshielded peak |τ_cmd|/effort"]  # fmt: skip
    return _table(headers, rows)


def _run_table(robot: Robot, traj: Trajectory) -> str:
    m = traj.min_margin
    e = traj.peak_effort_ratio(robot.effort_limit)
    rows = [[name, _fmt(m[i]), _fmt(e[i], ".3f")] for i, name in enumerate(robot.dof_names)]
    return _table(["joint", "min margin [rad]", "peak |τ|/effort"], rows)


# ---------------------------------------------------------------------- subcommands
def _cmd_demo(args: argparse.Namespace) -> int:
    robot = Robot.load(args.robot)
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = JointPD(robot, _target(robot, "upper"), kp=args.kp, kd=args.kd)
    shield = Shield(robot, control_dt=args.control_dt)
    q0 = robot.neutral()
    shielded = simulate(robot, shield.wrap(nominal), q0, duration=args.duration, control_dt=args.control_dt,
                        label="shielded")  # fmt: skip
    unshielded = simulate(robot, nominal, q0, duration=args.duration, control_dt=args.control_dt, label="unshielded")
    paths = [shielded.save(out / "shielded.npz"), unshielded.save(out / "unshielded.npz")]
    print(
        f"{robot.name}: joint PD commanding every limited joint {DEMO_OVERSHOOT} rad past its upper limit, "
        f"{args.duration:g} s at {1.0 / args.control_dt:g} Hz"
    )
    print(comparison_table(robot, shielded, unshielded))
    print(f"shielded: {'VIOLATED' if shielded.violated else 'limits held'}; "
          f"unshielded: {'VIOLATED' if unshielded.violated else 'limits held'}")  # fmt: skip
    if not (args.no_html and args.no_plot):
        try:
            viz = importlib.import_module("jointshield.viz")
        except ImportError:
            print("note: jointshield.viz is not available; skipping demo.html and demo.png")
        else:
            runs = {"shielded": shielded, "unshielded": unshielded}
            if not args.no_html:
                viz.export_html(robot, runs, out / "demo.html", shield=shield)
                paths.append(out / "demo.html")
            if not args.no_plot:
                viz.plot(runs, robot, out / "demo.png", shield=shield)
                paths.append(out / "demo.png")
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    robot = Robot.load(args.robot)
    nominal = _controller(robot, args.controller, args.target, args.kp, args.kd)
    controller = nominal if args.no_shield else Shield(robot, control_dt=args.control_dt).wrap(nominal)
    label = f"{args.controller}{'' if args.no_shield else ' shielded'}"
    traj = simulate(robot, controller, robot.neutral(), duration=args.duration, control_dt=args.control_dt, label=label)
    path = traj.save(args.output)
    print(f"{robot.name}: {label}, {args.duration:g} s")
    print(_run_table(robot, traj))
    print(f"limits {'VIOLATED' if traj.violated else 'held'}")
    print(f"wrote {path}")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    robot = Robot.load(args.robot)
    print(f"{robot.name}: nq={robot.nq}, nv={robot.nv}, limited DoFs={int(robot.limited.sum())}")
    if robot.urdf_path is not None:
        print(f"URDF: {robot.urdf_path}")
    if robot.locked_joints:
        print("locked: " + ", ".join(f"{k}={v:g}" for k, v in robot.locked_joints.items()))
    shield: Shield | None = None
    if robot.limited.any():
        try:
            shield = Shield(robot, control_dt=args.control_dt)
        except JointShieldError as exc:
            print(f"no shield: {exc}")
    else:
        print("no shield: the robot has no limited joint")
    p = shield.parameters if shield is not None else None
    rows = []
    for i, name in enumerate(robot.dof_names):
        row = [
            name,
            _fmt(robot.lower[i]),
            _fmt(robot.upper[i]),
            _fmt(robot.effort_limit[i], ".4g"),
            _fmt(robot.velocity_limit[i], ".4g"),
        ]
        if p is not None and robot.limited[i]:
            row += [
                _fmt(p.band[i]),
                _fmt(p.brake_acceleration[i], ".4g"),
                _fmt(p.braking_distance[i]),
                _fmt(p.inertia_max[i], ".4g"),
                _fmt(p.damping[i], ".4g"),
            ]
        else:
            row += ["-"] * 5
        rows.append(row)
    headers = ["joint", "lower [rad]", "upper [rad]", "effort [N·m]", "velocity [rad/s]", "band [rad]",
               "brake accel. [rad/s²]", "braking dist. [rad]", "max M_ii [kg·m²]", "damping [N·m·s/rad]"]  # fmt: skip
    print(_table(headers, rows))
    if shield is not None:
        print(f"control_dt={shield.control_dt:g} s, barrier={shield.barrier!r}")
    return 0


def _rest(args: Sequence[str]) -> list[str]:
    """The arguments handed on to a sub-tool, without argparse's ``--`` separator."""
    rest = list(args)
    return rest[1:] if rest[:1] == ["--"] else rest


def _cmd_view(args: argparse.Namespace) -> int:
    try:
        viz = importlib.import_module("jointshield.viz")
    except ImportError as exc:
        raise ConfigurationError(
            f"'jointshield view' needs jointshield.viz, which could not be imported: {exc}"
        ) from exc
    return int(viz.view_main(_rest(args.args)))


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench.runner import main as bench_main

    return int(bench_main(_rest(args.args)))


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jointshield", description="Joint limits that hold under torque control.")
    sub = parser.add_subparsers(dest="command", required=True)

    def common(p: argparse.ArgumentParser, duration: float) -> None:
        p.add_argument("--duration", type=float, default=duration, help="length of the run [s]")
        p.add_argument("--control-dt", type=float, default=1e-3, help="control period [s]")
        p.add_argument("--kp", type=float, default=200.0, help="PD stiffness [N·m/rad]")
        p.add_argument("--kd", type=float, default=20.0, help="PD damping [N·m·s/rad]")

    demo = sub.add_parser("demo", help="a PD pushing past the limits, with and without the shield")
    demo.add_argument("--robot", default="panda", help="example robot name, URDF or profile (default panda)")
    common(demo, 3.0)
    demo.add_argument("--output-dir", default=".", help="where to write shielded.npz and unshielded.npz")
    demo.add_argument("--no-html", action="store_true", help="do not write demo.html")
    demo.add_argument("--no-plot", action="store_true", help="do not write demo.png")
    demo.set_defaults(func=_cmd_demo)

    simp = sub.add_parser("simulate", help="simulate one controller and save the trajectory")
    simp.add_argument("--robot", required=True, help="example robot name, URDF path or profile")
    simp.add_argument("--controller", choices=CONTROLLERS, default="pd")
    simp.add_argument("--target", choices=TARGETS, default="upper", help="where the PD target lies")
    common(simp, 3.0)
    simp.add_argument("--no-shield", action="store_true", help="run the nominal controller alone")
    simp.add_argument("--output", required=True, help="the .npz file to write")
    simp.set_defaults(func=_cmd_simulate)

    info = sub.add_parser("info", help="joints, limits and the shield's derived figures")
    info.add_argument("robot", help="example robot name, URDF path or profile")
    info.add_argument("--control-dt", type=float, default=1e-3, help="control period [s]")
    info.set_defaults(func=_cmd_info)

    view = sub.add_parser("view", help="view saved trajectories (needs jointshield.viz)")
    view.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the viewer")
    view.set_defaults(func=_cmd_view)

    bench = sub.add_parser("bench", help="the URDF benchmark suite (see docs/benchmark.md)")
    bench.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the benchmark runner")
    bench.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line.

    Parameters
    ----------
    argv:
        Arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status: 0 on success, 2 on a jointshield error or a usage error.
    """
    parser = _parser()
    args_list = sys.argv[1:] if argv is None else list(argv)
    if args_list and args_list[0] in ("view", "bench") and len(args_list) > 1 and args_list[1] not in ("-h", "--help"):
        # these hand every remaining argument, options included, to their own parser
        args_list = [args_list[0], "--", *args_list[1:]]
    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        return int(args.func(args))
    except JointShieldError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
