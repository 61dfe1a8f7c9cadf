"""The ``jointshield view`` command: saved trajectories to an HTML animation and/or a figure."""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import InvalidInputError, JointShieldError
from ..robot import Robot
from ..trajectory import Trajectory
from .html import export_html
from .plot import plot

__all__ = ["view_main"]


def _load_robot(name: str) -> Robot:
    """Load a robot by name: example robots directly, everything else through :meth:`Robot.load`."""
    from ..robot import EXAMPLE_ROBOTS

    # Robot.load sends "panda" to robots/panda.toml, whose from_profile path passes ``name`` twice
    # to from_example; loading example robots directly gives the same model.
    if name in EXAMPLE_ROBOTS:
        return Robot.from_example(name)
    return Robot.load(name)


def view_main(argv: list[str] | None = None) -> int:
    """Run ``jointshield view run.npz [more.npz] --robot NAME --html out.html --plot out.png``.

    Parameters
    ----------
    argv:
        The arguments after ``view`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 2 on an error (printed to stderr).
    """
    from ..cli import view_parser
    from ..shield import Shield

    parser = view_parser()
    args = parser.parse_args(argv)
    if not args.html and not args.plot:
        parser.error("nothing to do: give --html and/or --plot")
    try:
        trajs: dict[str, Trajectory] = {}
        for f in args.runs:
            tr = Trajectory.load(f)
            label = str(tr.meta.get("label") or Path(f).stem)
            base, n = label.replace("/", "_"), 2
            while label in trajs:
                label = f"{base} ({n})"
                n += 1
            trajs[label] = tr
        name = args.robot
        if name is None:
            found = {str(tr.meta.get("robot")) for tr in trajs.values() if tr.meta.get("robot")}
            if len(found) != 1:
                raise InvalidInputError(
                    "give --robot: the trajectories name "
                    + (f"different robots ({', '.join(sorted(found))})" if found else "no robot in meta['robot']")
                )
            name = found.pop()
        robot = _load_robot(name)
        shield = None
        if not args.no_shield:
            dt = next(iter(trajs.values())).dt
            shield = Shield(robot, control_dt=dt) if dt > 0 else Shield(robot)
        if args.html:
            res = export_html(robot, trajs, args.html, fps=args.fps, shield=shield)
            print(f"wrote {res.path} ({res.size_bytes / 1e6:.1f} MB, {res.frames} frames, {res.duration:.2f} s)")
        if args.plot:
            plot(trajs, robot, args.plot, shield=shield)
            print(f"wrote {args.plot}")
    except JointShieldError as exc:
        print(f"jointshield view: error: {exc}", file=sys.stderr)
        return 2
    return 0
