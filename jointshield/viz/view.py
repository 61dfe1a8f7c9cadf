"""The ``jointshield view`` command: saved trajectories to an HTML animation, a figure or a live viewer.

A run saved by :func:`~jointshield.simulate` records the robot it ran on (its URDF path and
text, package directories, locked joints and limit overrides) and the shield's bands, so it is
shown against the limits and bands it ran with (:mod:`jointshield.record`). ``--robot`` names
the robot instead; the run's recorded limits must then be that robot's.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import InvalidInputError, JointShieldError
from ..record import check_limits, robot_from_record, shield_from_record
from ..robot import Robot
from ..trajectory import Trajectory

__all__ = ["load_runs", "run_robot", "run_shield", "view_main"]


def load_runs(files: Sequence[str]) -> dict[str, Trajectory]:
    """Read trajectory files, labelled by their ``meta["label"]`` (else the file name), unique."""
    trajs: dict[str, Trajectory] = {}
    for f in files:
        tr = Trajectory.load(f)
        label = str(tr.meta.get("label") or Path(f).stem).replace("/", "_")
        base, n = label, 2
        while label in trajs:
            label = f"{base} ({n})"
            n += 1
        trajs[label] = tr
    return trajs


def run_robot(trajs: Mapping[str, Trajectory], spec: str | None = None, package_dirs: Sequence[str] = ()) -> Robot:
    """The robot the runs were made on: ``spec`` if given (:meth:`Robot.load`), else rebuilt
    from the runs' record (``meta["robot_source"]``), else, for runs saved before runs carried
    one, loaded by the name in ``meta["robot"]``. The runs' recorded limits must be the robot's.

    Raises
    ------
    InvalidInputError
        The runs were made on different robots, or with other limits than the robot has.
    """
    if spec is not None:
        robot = Robot.load(spec, package_dirs)
    else:
        records = {
            json.dumps(tr.meta["robot_source"], sort_keys=True) for tr in trajs.values() if tr.meta.get("robot_source")
        }
        names = sorted({str(tr.meta.get("robot")) for tr in trajs.values() if tr.meta.get("robot")})
        if len(records) > 1:
            raise InvalidInputError(
                f"the runs were made on different robots ({', '.join(names)}); view them one robot at a time"
            )
        if records:
            robot = robot_from_record(json.loads(records.pop()), package_dirs)
        elif len(names) == 1:
            robot = Robot.load(names[0], package_dirs)
        else:
            raise InvalidInputError(
                "give --robot: the runs name "
                + (f"different robots ({', '.join(names)})" if names else "no robot in meta['robot']")
            )
    for label, tr in trajs.items():
        check_limits(robot, tr.meta, label)
    return robot


def run_shield(robot: Robot, trajs: Mapping[str, Trajectory]) -> tuple[Any, str | None]:
    """The shield whose bands and energy the figures show, and a note on where it came from.

    The first recorded shield (``meta["shield"]``) of the runs; if none recorded one (unshielded
    runs), a default ``Shield(robot)`` at the runs' control period, said so in the note; ``None``
    when the robot cannot be shielded.
    """
    from ..shield import Shield

    for label, tr in trajs.items():
        record = tr.meta.get("shield")
        if record:
            others = [k for k, t in trajs.items() if t.meta.get("shield") and t.meta["shield"] != record]
            note = f"bands of the shield of run {label!r} (runs {', '.join(others)} had others)" if others else None
            return shield_from_record(robot, record), note
    dt = next(iter(trajs.values())).dt
    try:
        shield = Shield(robot, control_dt=dt) if dt > 0 else Shield(robot)
    except JointShieldError as exc:
        return None, f"no bands: {exc}"
    return shield, "no run recorded a shield: bands and energy of a default Shield(robot)"


def view_main(argv: list[str] | None = None) -> int:
    """Run ``jointshield view run.npz [more.npz] [--html out.html] [--plot out.png] [--live]``.

    Parameters
    ----------
    argv:
        The arguments after ``view`` (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 on success, 2 on an error (printed to stderr as one line).
    """
    from ..cli import view_parser
    from .html import export_html
    from .live import live
    from .plot import plot

    parser = view_parser()
    args = parser.parse_args(argv)
    if not (args.html or args.plot or args.live):
        parser.error("nothing to do: give --html, --plot and/or --live")
    try:
        trajs = load_runs(args.runs)
        robot = run_robot(trajs, args.robot, args.package_dirs or ())
        shield, note = (None, None) if args.no_shield else run_shield(robot, trajs)
        if note:
            print(f"note: {note}")
        if args.html:
            res = export_html(robot, trajs, args.html, fps=args.fps, shield=shield)
            print(f"wrote {res.path} ({res.size_bytes / 1e6:.1f} MB, {res.frames} frames, {res.duration:.2f} s)")
        if args.plot:
            plot(trajs, robot, args.plot, shield=shield)
            print(f"wrote {args.plot}")
        if args.live:
            live(robot, trajs, zmq_url=args.zmq_url, speed=args.speed, fps=args.fps, open_browser=args.open,
                 on_ready=lambda url: print(f"live viewer: {url}", flush=True))  # fmt: skip
            if not args.no_wait:
                _wait()
    except (JointShieldError, OSError) as exc:
        print(f"jointshield view: error: {exc}", file=sys.stderr)
        return 2
    return 0


def _wait() -> None:
    """Keep the live viewer's server running until Ctrl-C."""
    import time

    print("the viewer runs until Ctrl-C", flush=True)
    try:
        while True:
            time.sleep(3600.0)
    except KeyboardInterrupt:
        pass
