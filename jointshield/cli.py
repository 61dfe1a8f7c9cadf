"""The ``jointshield`` command: ``demo``, ``simulate``, ``info``, ``view`` and ``bench``.

Every subcommand returns an exit status; errors raised as
:class:`~jointshield.errors.JointShieldError` print ``error: <message>`` to stderr and give 2.

This module builds every argument parser of the package, one function per command line:
:func:`main_parser` (``jointshield``), :func:`view_parser` (``jointshield view``),
:func:`bench_parser` (``jointshield bench``, ``python -m jointshield.bench``) and the parsers of
``python -m jointshield.bench.soak``, ``.recovery``, ``.faults``, ``.report`` and ``.step_cost``. The tools
import it in their ``main``; it imports them only inside the functions that need them.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from .errors import ConfigurationError, JointShieldError

if TYPE_CHECKING:  # pragma: no cover
    import numpy as np

    from .controllers import Controller
    from .robot import Robot
    from .shield import Shield
    from .trajectory import Trajectory

__all__ = [
    "bench_parser",
    "comparison_table",
    "faults_parser",
    "holdable_parser",
    "main",
    "main_parser",
    "rate_parser",
    "recovery_parser",
    "report_parser",
    "run_tool",
    "soak_parser",
    "step_cost_parser",
    "tsid_env_parser",
    "view_parser",
]

CONTROLLERS = ("pd", "gravity", "zero", "bangbang")
TARGETS = ("upper", "lower", "mid")
#: How far past each limit the demo's PD target lies [rad].
DEMO_OVERSHOOT = 0.3


def _target(robot: Robot, where: str, overshoot: float = DEMO_OVERSHOOT) -> np.ndarray:
    """Return a PD target ``(nq,)``.

    Every limited DoF is ``overshoot`` [rad] past its upper or lower limit, or at the middle of
    its range.
    """
    if where in ("upper", "lower"):
        return robot.past_limit_target(overshoot, where)
    if where != "mid":
        raise ConfigurationError(f"target must be one of {', '.join(TARGETS)}; got {where!r}")
    return robot.neutral()


def _controller(robot: Robot, kind: str, target: str, kp: float, kd: float) -> Controller:
    from .controllers import BangBang, GravityCompensation, JointPD, ZeroTorque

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
    return "-" if not math.isfinite(float(x)) else format(x, spec)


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
@contextmanager
def _step(what: str) -> Iterator[None]:
    """Say on stderr what the block does before it runs and how long it took after."""
    print(f"{what} ...", end="", file=sys.stderr, flush=True)
    start = time.perf_counter()
    yield
    print(f" {time.perf_counter() - start:.1f} s", file=sys.stderr, flush=True)


def _cmd_demo(args: argparse.Namespace) -> int:
    from . import viz
    from .controllers import JointPD
    from .robot import Robot
    from .shield import Shield
    from .simulation import simulate

    robot = Robot.load(args.robot)
    out = Path(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    nominal = JointPD(robot, _target(robot, "upper"), kp=args.kp, kd=args.kd)
    shield = Shield(robot, control_dt=args.control_dt)
    q0 = robot.neutral()
    runs: dict[str, Trajectory] = {}
    for label, controller in (("shielded", shield.wrap(nominal)), ("unshielded", nominal)):
        with _step(f"simulating the {label} run ({args.duration:g} s)"):
            runs[label] = simulate(
                robot, controller, q0, duration=args.duration, control_dt=args.control_dt, label=label
            )
    shielded, unshielded = runs["shielded"], runs["unshielded"]
    paths = [shielded.save(out / "shielded.npz"), unshielded.save(out / "unshielded.npz")]
    print(
        f"{robot.name}: joint PD commanding every limited joint {DEMO_OVERSHOOT} rad past its upper limit, "
        f"{args.duration:g} s at {1.0 / args.control_dt:g} Hz"
    )
    print(comparison_table(robot, shielded, unshielded))
    print(f"shielded: {'VIOLATED' if shielded.violated else 'limits held'}; "
          f"unshielded: {'VIOLATED' if unshielded.violated else 'limits held'}")  # fmt: skip
    if not args.no_html:
        with _step("writing demo.html"):
            viz.export_html(robot, runs, out / "demo.html", shield=shield)
        paths.append(out / "demo.html")
    if not args.no_plot:
        with _step("drawing demo.png"):
            viz.plot(runs, robot, out / "demo.png", shield=shield)
        paths.append(out / "demo.png")
    for p in paths:
        print(f"wrote {p}")
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .robot import Robot
    from .shield import Shield
    from .simulation import simulate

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
    from .robot import Robot
    from .shield import Shield, compiled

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
        print(f"shield step: {_step_line(shield)}")
    else:
        print(f"shield step: {compiled.status()}")
    return 0


def _step_line(shield: Shield) -> str:
    """Which step the shield takes, and why where it is the Python one."""
    from .shield import Shield, compiled

    if shield.step == "compiled":
        return compiled.status()
    reason = compiled.unavailable_reason()
    if reason is None:  # built, but this shield is outside what it covers
        try:
            Shield(shield.robot, control_dt=shield.control_dt, step="compiled")
        except JointShieldError as exc:
            reason = str(exc)
    return f"python ({reason})"


def _rest(args: Sequence[str]) -> list[str]:
    """The arguments handed on to a sub-tool, without argparse's ``--`` separator."""
    rest = list(args)
    return rest[1:] if rest[:1] == ["--"] else rest


def _forward(tool: Callable[..., int], args: argparse.Namespace, **kwargs: str) -> int:
    """Hand the remaining arguments to a sub-tool's ``main``.

    The exit of the sub-tool's parser (``--help``, a usage error) gives the exit status.
    """
    try:
        return int(tool(_rest(args.args), **kwargs))
    except SystemExit as exc:
        return int(exc.code or 0)


def _cmd_view(args: argparse.Namespace) -> int:
    try:  # --help and usage errors before the viewer (Pinocchio, meshcat) is imported
        view_parser().parse_args(_rest(args.args))
    except SystemExit as exc:
        return int(exc.code or 0)
    from .viz.view import view_main

    return _forward(view_main, args)


def _cmd_bench(args: argparse.Namespace) -> int:
    from .bench.runner import main as bench_main

    return _forward(bench_main, args, prog="jointshield bench")


# ---------------------------------------------------------------------- parsers
def main_parser() -> argparse.ArgumentParser:
    """Return the parser of ``jointshield``; ``view`` and ``bench`` hand their arguments on."""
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

    view = sub.add_parser("view", help="view saved trajectories: HTML animation, figure or live meshcat viewer")
    view.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the viewer")
    view.set_defaults(func=_cmd_view)

    bench = sub.add_parser("bench", help="the URDF benchmark suite (see docs/benchmark.md)")
    bench.add_argument("args", nargs=argparse.REMAINDER, help="arguments for the benchmark runner")
    bench.set_defaults(func=_cmd_bench)
    return parser


def view_parser() -> argparse.ArgumentParser:
    """Return the parser of ``jointshield view`` (:func:`jointshield.viz.view_main`)."""
    p = argparse.ArgumentParser(
        prog="jointshield view",
        description="Export trajectories (.npz) to a self-contained HTML animation and/or a figure.",
    )
    p.add_argument("runs", nargs="+", help="trajectory files written by Trajectory.save (.npz)")
    p.add_argument(
        "--robot", help="robot name, profile or URDF (default: the URDF the runs recorded, else meta['robot'])"
    )
    p.add_argument(
        "--package-dirs",
        nargs="+",
        metavar="DIR",
        help="directories that package:// mesh URIs resolve against (the ones holding each package)",
    )
    p.add_argument("--html", help="write the HTML animation here")
    p.add_argument("--plot", help="write the figure here (.png, .svg or .pdf)")
    p.add_argument("--live", action="store_true", help="replay the runs in a live meshcat viewer")
    p.add_argument("--zmq-url", help="live: the ZeroMQ URL of a running meshcat-server (default: start one)")
    p.add_argument("--speed", type=float, default=1.0, help="live: playback speed, a multiple of real time (default 1)")
    p.add_argument("--open", action="store_true", help="live: open the viewer in the web browser")
    p.add_argument("--no-wait", action="store_true", help="live: return after playing instead of serving until Ctrl-C")
    p.add_argument("--fps", type=float, default=30.0, help="animation frames per second (default 30)")
    p.add_argument(
        "--no-shield", action="store_true", help="draw no bands and no energy (neither a recorded nor a default shield)"
    )
    return p


def bench_parser(prog: str | None = None) -> argparse.ArgumentParser:
    """Return the parser of the benchmark (:func:`jointshield.bench.runner.main`).

    ``prog`` names the command (default ``python -m jointshield.bench``; ``jointshield bench``).
    """
    from .bench.plants import DEFAULT_PLANT, PLANTS
    from .bench.runner import TASK_TIMEOUT, VIABILITY
    from .bench.scenarios import SCENARIOS

    parser = argparse.ArgumentParser(
        prog=prog or "python -m jointshield.bench",
        description="Joint-limit benchmark of jointshield against baselines.",
    )
    parser.add_argument("--quick", action="store_true", help="three robots, 1 kHz, short rollouts (under a minute)")
    parser.add_argument("--robots", nargs="+", help="example names, profiles or URDF paths (default: all)")
    parser.add_argument("--scenarios", nargs="+", help=f"scenarios (default all): {', '.join([*SCENARIOS, VIABILITY])}")
    parser.add_argument("--rates", nargs="+", type=float, help="control rates [Hz] (default 1000 250; quick 1000)")
    parser.add_argument("--out", type=Path, default=Path("bench-results"), help="output directory")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument(
        "--task-timeout",
        type=float,
        default=TASK_TIMEOUT,
        metavar="SECONDS",
        help=f"wall-clock budget of one robot × scenario × rate task [s] (default {TASK_TIMEOUT:g}; inf: none); "
        "methods still running past it are recorded with status 'timeout'",
    )
    parser.add_argument(
        "--plant",
        choices=PLANTS,
        default=DEFAULT_PLANT,
        help="physics engine of the rollouts (default pinocchio; mujoco: the same model in MuJoCo)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    _scheduler_option(parser)
    return parser


def _scheduler_option(parser: argparse.ArgumentParser) -> None:
    """``--scheduler``: run on Dask distributed (:mod:`jointshield.bench.cluster`)."""
    parser.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on Dask distributed: a scheduler address (tcp://host:8786) or 'local' for a local cluster "
        "of --jobs worker processes (default: this machine's process pool, no Dask)",
    )


def _summary(module: ModuleType) -> str:
    """The first line of a module's docstring."""
    return (module.__doc__ or "").splitlines()[0]


def soak_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.soak`` (:func:`jointshield.bench.soak.main`)."""
    from .bench import soak

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.soak", description=_summary(soak))
    parser.add_argument("--robots", nargs="+", default=["panda", "ur5", "ur10", "xarm7"], help="example robot names")
    parser.add_argument("--rollouts", type=int, default=1000, help="rollouts per robot")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="rollout i of a robot uses seed SEED + i")
    parser.add_argument("--faults", choices=soak.FAULT_PROFILES, default="envelope", help="fault profile (see above)")
    parser.add_argument(
        "--shield",
        choices=soak.SHIELD_KINDS,
        default="told",
        help="told: latency, inertia_error and margin; default: Shield(robot)",
    )
    parser.add_argument(
        "--rate-limited",
        type=float,
        default=0.0,
        metavar="P",
        help="share of the rollouts that draw the rate-limited actuator (default 0: none); replay with the same P",
    )
    parser.add_argument("--replay", type=int, default=None, help="run only the rollout of this seed and describe it")
    parser.add_argument(
        "--list", action="store_true", help="print every violating or non-finite rollout, and every start excursion"
    )
    _scheduler_option(parser)
    return parser


def holdable_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.holdable`` (:func:`jointshield.bench.holdable.main`)."""
    from .bench import holdable, soak

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.holdable", description=_summary(holdable))
    parser.add_argument("--robot", required=True, help="example robot name")
    parser.add_argument("--seed", type=int, required=True, help="the soak rollout's seed")
    parser.add_argument("--faults", choices=soak.FAULT_PROFILES, default="envelope", help="the soak's fault profile")
    parser.add_argument("--shield", choices=soak.SHIELD_KINDS, default="told", help="the soak's shield")
    parser.add_argument(
        "--rate-limited", type=float, default=1.0, metavar="P", help="the soak's share of rate-limited actuators"
    )
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    return parser


def report_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.report`` (:func:`jointshield.bench.report.main`)."""
    parser = argparse.ArgumentParser(
        prog="python -m jointshield.bench.report", description="Print the headline table of a benchmark run."
    )
    parser.add_argument("results", type=Path, help="the run's results.csv")
    return parser


def recovery_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.recovery`` (:func:`jointshield.bench.recovery.main`)."""
    from .bench import recovery

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.recovery", description=_summary(recovery))
    parser.add_argument("--robots", nargs="+", default=list(recovery.DEFAULT_ROBOTS), help="example robot names")
    parser.add_argument("--past", type=float, default=0.05, help="distance beyond the limit [rad]")
    parser.add_argument("--share", type=float, default=0.0, help="share of the range added to --past")
    parser.add_argument("--sides", nargs="+", default=["upper", "lower"], choices=["upper", "lower"])
    parser.add_argument("--duration", type=float, default=1.5, help="length of each run [s]")
    parser.add_argument("--control-dt", type=float, default=1e-3, help="control period [s]")
    parser.add_argument("--json", action="store_true", help="print one JSON object per run instead of the table")
    return parser


def faults_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.faults`` (:func:`jointshield.bench.faults.main`)."""
    from .bench import faults

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.faults", description=_summary(faults))
    parser.add_argument("what", choices=["velocity", "faults", "chatter"])
    parser.add_argument("--robots", nargs="+", default=list(faults.DEFAULT_ROBOTS), help="example robot names")
    parser.add_argument("--settle", type=float, default=1.0, help="chatter: approach transient to skip [s]")
    parser.add_argument("--duration", type=float, default=2.0, help="chatter: length of each run [s]")
    parser.add_argument("--wide", action="store_true", help="faults: larger noise and finer inertia levels")
    parser.add_argument("--figure", default=None, help="chatter: write a figure of Δτ/effort over time here")
    return parser


def rate_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.rate`` (:func:`jointshield.bench.rate.main`)."""
    from .bench import rate

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.rate", description=_summary(rate))
    parser.add_argument("--robots", nargs="+", default=list(rate.DEFAULT_ROBOTS), help="example robot names")
    parser.add_argument(
        "--cutoff", type=float, default=None, help="the interface's low-pass filter [Hz] (default none)"
    )
    parser.add_argument("--duration", type=float, default=2.0, help="length of each run [s]")
    return parser


def step_cost_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.step_cost`` (:func:`jointshield.bench.step_cost.main`)."""
    from .bench import step_cost

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.step_cost", description=_summary(step_cost))
    parser.add_argument("--robots", nargs="+", default=list(step_cost.DEFAULT_ROBOTS), help="robot names")
    parser.add_argument("--repeat", type=int, default=7, help="timeit rounds (best kept)")
    parser.add_argument("--number", type=int, default=None, help="calls per round (default automatic)")
    parser.add_argument(
        "--step",
        choices=("both", "compiled", "python"),
        default="both",
        help="the shield's step to time (both: the compiled one where it is built, and the Python one)",
    )
    parser.add_argument("--json", action="store_true", help="print JSON records instead of a table")
    return parser


def tsid_env_parser() -> argparse.ArgumentParser:
    """Return the parser of ``python -m jointshield.bench.tsid_env`` (:func:`jointshield.bench.tsid_env.main`)."""
    from .bench import tsid_env

    parser = argparse.ArgumentParser(prog="python -m jointshield.bench.tsid_env", description=_summary(tsid_env))
    parser.add_argument(
        "path",
        nargs="?",
        type=Path,
        help=f"its directory (default ${tsid_env.ENV_VARIABLE}, else ~/.cache/jointshield)",
    )
    parser.add_argument("--force", action="store_true", help="recreate it even if it works")
    parser.add_argument("--jobs", type=int, default=None, help="compile jobs of the libtsid build (default: the CPUs)")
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
    parser = main_parser()
    args_list = sys.argv[1:] if argv is None else list(argv)
    if args_list and args_list[0] in ("view", "bench"):
        # these hand every remaining argument, options and --help included, to their own parser
        args_list = [args_list[0], "--", *args_list[1:]]
    try:
        args = parser.parse_args(args_list)
    except SystemExit as exc:
        return int(exc.code or 0)
    return run_tool(lambda: int(args.func(args)))


def run_tool(tool: Callable[[], int], prog: str = "") -> int:
    """Run a command's body and turn its failures into one line on stderr and an exit status.

    A :class:`~jointshield.errors.JointShieldError` or an ``OSError`` (a file that cannot be
    read or written) prints ``[prog: ]error: <message>`` and gives 2; Ctrl-C gives 130. Every
    ``python -m jointshield...`` tool runs its ``main`` through it.
    """
    head = f"{prog}: " if prog else ""
    try:
        return int(tool())
    except (JointShieldError, OSError) as exc:
        print(f"{head}error: {exc}".replace("\n", " "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{head}interrupted", file=sys.stderr)
        return 130
