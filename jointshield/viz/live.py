"""The live viewer: trajectories replayed in a meshcat server through Pinocchio's ``MeshcatVisualizer``."""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from ..errors import ConfigurationError
from ..robot import Robot
from ..trajectory import Trajectory
from .inputs import check_trajectory, frame_times, frames, trajectories

__all__ = ["live"]


def live(
    robot: Robot,
    trajectory_or_dict: Trajectory | Mapping[str, Trajectory],
    *,
    zmq_url: str | None = None,
    speed: float = 1.0,
    fps: float = 30.0,
    spacing: float = 1.0,
    open_browser: bool = False,
    on_ready: Callable[[str], object] | None = None,
) -> Any:
    """Replay one or more trajectories in a live meshcat viewer, side by side.

    Each trajectory gets one copy of the robot, loaded by Pinocchio's ``MeshcatVisualizer``
    under ``/meshcat/jointshield/<label>`` and placed ``spacing`` [m] from the previous one
    along y. The frames are played once, at ``speed`` times real time; the call returns when the
    last frame is shown, and the viewer keeps the scene while its server runs.

    Parameters
    ----------
    robot:
        The robot the trajectories ran on (its :meth:`~jointshield.Robot.visual_geometry`).
    trajectory_or_dict:
        A :class:`~jointshield.Trajectory` or a mapping ``label -> Trajectory``.
    zmq_url:
        The ZeroMQ address of a running ``meshcat-server`` (e.g. ``"tcp://127.0.0.1:6000"``);
        default: start a server of its own, which stops with this process.
    speed:
        Playback speed, a multiple of real time (``inf``: show the frames without waiting).
    fps:
        Frames per second [1/s] the trajectories are resampled at.
    spacing:
        Distance between neighbouring robots [m].
    open_browser:
        Open the viewer's page in the default web browser.
    on_ready:
        Called with the viewer's URL once the robots are loaded, before the frames play.

    Returns
    -------
    meshcat.Visualizer
        The viewer; ``viewer.url()`` is the page to open.

    Raises
    ------
    ConfigurationError
        ``speed``, ``fps`` or ``spacing`` is not positive, or the robot has no visuals.
    InvalidInputError
        A trajectory does not fit the robot.
    """
    import meshcat
    from pinocchio.visualize import MeshcatVisualizer

    for name, value in (("speed", speed), ("fps", fps), ("spacing", spacing)):
        if not (isinstance(value, (int, float)) and value > 0 and not math.isnan(value)):
            raise ConfigurationError(f"{name} must be a positive number; got {value!r}")
    if not math.isfinite(fps) or not math.isfinite(spacing):
        raise ConfigurationError(f"fps and spacing must be finite; got fps={fps!r}, spacing={spacing!r}")
    trajs = trajectories(trajectory_or_dict)
    for label, tr in trajs.items():
        check_trajectory(robot, label, tr)
    visual = robot.visual_geometry()
    viewer = meshcat.Visualizer(zmq_url=zmq_url)
    if open_browser:
        viewer.open()
    times = frame_times(trajs, float(fps))
    shown: list[tuple[Any, np.ndarray]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # meshcat warns about visuals it cannot draw
        for k, (label, tr) in enumerate(trajs.items()):
            root = f"jointshield/{label}"
            offset = np.eye(4)
            offset[1, 3] = (k - 0.5 * (len(trajs) - 1)) * spacing
            pv = MeshcatVisualizer(robot.model, None, visual)
            pv.initViewer(viewer=viewer, open=False, loadModel=False)
            pv.loadViewerModel(rootNodeName=root)
            viewer[root].set_transform(offset)
            shown.append((pv, frames(robot, tr, times)[0]))
    if on_ready is not None:
        on_ready(viewer.url())
    start = time.perf_counter()
    for i, t in enumerate(times):
        for pv, qs in shown:
            pv.display(qs[i])
        if math.isfinite(speed):
            wait = start + float(t) / speed - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
    return viewer
