"""The self-contained HTML export: trajectories replayed side by side in meshcat's viewer.

The page is the package data file ``player.html``, filled with its style sheet
``player.css``, meshcat's three.js viewer, the recorded scene and the player script
``player.js`` (the overlays, the colour coding and the URL fragment's options).
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from ..errors import ConfigurationError, JointShieldError
from ..robot import Robot
from ..trajectory import Trajectory
from .colors import BAND_COLOR, LIMIT_COLOR
from .inputs import Array, check_trajectory, margins, trajectories
from .recorder import SceneRecorder, has_object

if TYPE_CHECKING:  # pragma: no cover
    from ..shield import Shield

__all__ = ["ExportResult", "export_html"]

_ROOT = "jointshield"
_PACKAGE = "jointshield.viz"
#: The player's package data files: the page template, its style sheet and its script.
_PLAYER_FILES = ("player.html", "player.css", "player.js")


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_html` wrote.

    Attributes
    ----------
    path:
        The HTML file.
    size_bytes:
        Its size [bytes].
    frames:
        Number of animation frames.
    duration:
        Length of the animation [s] (the longest trajectory).
    """

    path: Path
    size_bytes: int
    frames: int
    duration: float


def _bands(robot: Robot, shield: Shield | None) -> Array:
    """Band width per DoF ``(nv,)`` [rad]: the shield's, else a default shield's, else 10 % of the range."""
    if shield is not None:
        band = np.asarray(shield.parameters.band, dtype=float)
        if band.shape != (robot.nv,):
            raise ConfigurationError(f"shield.parameters.band has shape {band.shape}; the robot has nv={robot.nv}")
        return band
    from ..shield import Shield

    try:
        return np.asarray(Shield(robot).parameters.band, dtype=float)
    except JointShieldError:
        rng = np.where(robot.limited, robot.upper - robot.lower, 0.0)
        return 0.1 * rng


def _look_at_basis(direction: Array) -> tuple[Array, Array, Array]:
    """Right, up and forward (towards the target) of a camera looking along ``-direction``."""
    fwd = -direction / np.linalg.norm(direction)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    return right, up, fwd


def _layout(points: Array, n: int, spacing: float | None) -> tuple[Array, Array, float]:
    """Choose the viewing direction (target → camera), offset axis and spacing [m] for ``n`` robots.

    The camera looks along the horizontal axis in which the swept points are thinnest, so the
    motion is seen broadside; the robots stand side by side across the screen.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    ext = hi - lo
    if ext[0] <= ext[1]:
        base, axis = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    else:
        base, axis = np.array([0.0, -1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    az, el = math.radians(25.0), math.radians(24.0)
    c, s = math.cos(az), math.sin(az)
    d = np.array([c * base[0] - s * base[1], s * base[0] + c * base[1], 0.0])
    d = math.cos(el) * d + np.array([0.0, 0.0, math.sin(el)])
    width = float(ext @ np.abs(axis))
    step = spacing if spacing is not None else max(width + 0.35 * float(ext.max()), 0.3)
    return d, axis, step


def _camera(points: Array, direction: Array, pad: float) -> tuple[Array, Array]:
    """Return the target and the camera's offset from it [m] framing ``points``.

    Each point is grown by ``pad`` [m]; the frame is meshcat's 75° vertical field of view in a
    4:3 or wider window.
    """
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    target = 0.5 * (lo + hi)
    right, up, fwd = _look_at_basis(direction)
    rel = points - target
    half_v = math.tan(math.radians(75.0) / 2.0)
    half_h = half_v * 4.0 / 3.0
    depth = rel @ fwd - pad  # nearest point of each padded sphere along the view
    dist_v = (np.abs(rel @ up) + pad) / half_v - depth
    dist_h = (np.abs(rel @ right) + pad) / half_h - depth
    dist = max(float(np.max(dist_v)), float(np.max(dist_h)), 0.2) * 1.05
    return target, direction / np.linalg.norm(direction) * dist


def _resample_times(trajs: Mapping[str, Trajectory], fps: float) -> Array:
    duration = max(float(tr.t[-1] - tr.t[0]) for tr in trajs.values())
    n = int(math.floor(duration * fps + 1e-9)) + 1
    return np.arange(n) / fps


def _frames(robot: Robot, traj: Trajectory, times: Array) -> tuple[Array, Array]:
    """Resample a trajectory at ``times`` [s] from its start.

    Returns the configurations ``(F, nq)`` and, per frame, the smallest margin over the samples
    since the previous frame ``(F, nv)`` [rad].
    """
    t = np.asarray(traj.t, dtype=float) - float(traj.t[0])
    q = np.asarray(traj.q, dtype=float)
    marg = margins(robot, traj)
    qs = np.empty((times.size, robot.nq))
    ms = np.empty((times.size, robot.nv))
    ends = np.searchsorted(t, times + 1e-12, side="right")  # samples with t <= times[k]
    for k, tk in enumerate(times):
        i = int(min(max(ends[k] - 1, 0), t.size - 1))
        if i + 1 < t.size:
            a = (tk - t[i]) / (t[i + 1] - t[i])
            qs[k] = pin.interpolate(robot.model, q[i], q[i + 1], float(min(max(a, 0.0), 1.0)))
        else:
            qs[k] = q[-1]
        lo = int(ends[k - 1]) if k > 0 else 0
        hi = max(int(ends[k]), lo + 1)
        lo = min(lo, t.size - 1)
        ms[k] = np.min(marg[lo : min(hi, t.size)], axis=0)
    return qs, ms


def export_html(
    robot: Robot,
    trajectory_or_dict: Trajectory | Mapping[str, Trajectory],
    path: str | os.PathLike[str],
    *,
    fps: float = 30.0,
    shield: Shield | None = None,
    spacing: float | None = None,
    loop: bool = True,
    compress: bool = True,
    title: str | None = None,
) -> ExportResult:
    """Write a self-contained HTML animation of one or more trajectories.

    The file embeds meshcat's three.js viewer, the robot's visual meshes (or primitive
    shapes) and one animation; it opens from ``file://`` with no server and no network and
    plays at real time. Several trajectories stand side by side, each labelled.

    Colour coding: the visuals of a link driven by a limited joint keep their own colour while
    the joint is clear of its barrier band, turn amber (:data:`BAND_COLOR`) while the joint is
    inside its band and red (:data:`LIMIT_COLOR`) once it is past its limit; per frame, the worst
    state over the samples the frame covers. Overlays show each trajectory's label with its
    smallest margin, the time, and a legend.

    The URL fragment controls the player: ``#t=1.5`` pauses at 1.5 s, ``#play=0`` pauses at
    the start, ``#hide=1`` hides the robots, ``#overlay=0`` hides the text overlays and
    ``#colors=0`` turns the colour coding off (combine with ``&``). The page sets
    ``document.body.dataset.ready = "1"`` when the scene is loaded.

    Parameters
    ----------
    robot:
        The robot the trajectories ran on; its ``model`` may be a reduced model.
    trajectory_or_dict:
        A :class:`~jointshield.Trajectory` (labelled by ``meta["label"]``) or a mapping
        ``label -> Trajectory``, shown left to right in the mapping's order.
    path:
        The HTML file to write (parent directories are created).
    fps:
        Frames per second [1/s] the trajectories are resampled at (default 30).
    shield:
        The shield whose ``parameters.band`` (nv,) [rad] defines the amber band; default a
        ``Shield(robot)`` with default parameters (10 % of each range if that fails).
    spacing:
        Distance between neighbouring robots [m]; default the width of the swept volume plus
        a gap.
    loop:
        Repeat the animation (default on); otherwise it plays once.
    compress:
        Gzip the embedded scene (default on; needs a browser with ``DecompressionStream``,
        e.g. Chromium 80+, Firefox 113+, Safari 16.4+).
    title:
        The page title; default ``"<robot name>: <labels>"``.

    Returns
    -------
    ExportResult
        The path, its size [bytes], the number of frames and the duration [s].

    Raises
    ------
    InvalidInputError
        A trajectory does not fit the robot, or a label is empty or contains ``/``.
    ConfigurationError
        ``fps`` or ``spacing`` is not positive, the robot has no URDF or no visual geometry.
    """
    import meshcat

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ConfigurationError(f"fps must be a positive number of frames per second; got {fps!r}")
    if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
        raise ConfigurationError(f"spacing must be a positive distance [m]; got {spacing!r}")
    trajs = trajectories(trajectory_or_dict)
    for label, tr in trajs.items():
        check_trajectory(robot, label, tr)
    visual = _visual_model(robot)
    times = _resample_times(trajs, float(fps))
    bands = _bands(robot, shield)
    poses, states, summaries = _poses_and_states(robot, visual, trajs, times, bands)

    pts = np.array([T[:3, 3] for fr in poses.values() for frame in fr for T in frame])
    ext = float(np.ptp(pts, axis=0).max()) if pts.size else 0.0
    pad = max(0.1, 0.15 * ext)
    direction, axis, step = _layout(pts, len(trajs), spacing)
    offsets = {label: (k - 0.5 * (len(trajs) - 1)) * step * axis for k, label in enumerate(trajs)}
    all_pts = np.concatenate([pts + off for off in offsets.values()])
    target, cam = _camera(all_pts, direction, pad)

    window = SceneRecorder(_page)
    window.compress = bool(compress)
    vis = meshcat.Visualizer(window=window)
    top = float(pts[:, 2].max()) + pad if pts.size else 0.5
    anim, robots_js = _record(vis, window, robot, visual, poses, states, summaries, offsets, top, fps)
    vis["/Grid"].set_transform(_translation([target[0], target[1], 0.0]))
    vis.set_animation(anim, play=True, repetitions=1_000_000 if loop else 1)

    window.title = title if title is not None else f"{robot.name}: {', '.join(trajs)}"
    window.data = {
        "fps": float(fps),
        "frames": int(times.size),
        "duration": float(times[-1]),
        "robot": robot.name,
        "robots": robots_js,
        "camera": {"target": target.tolist(), "position": (target + cam).tolist()},
        "band_color": list(BAND_COLOR),
        "limit_color": list(LIMIT_COLOR),
    }
    html = vis.static_html()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(html, encoding="utf-8")
    return ExportResult(path=out, size_bytes=out.stat().st_size, frames=int(times.size), duration=float(times[-1]))


def _visual_model(robot: Robot) -> Any:
    """Return the robot's visual ``pin.GeometryModel``, read from its URDF."""
    if robot.urdf_path is None:
        raise ConfigurationError(f"robot {robot.name!r} has no urdf_path; export_html needs the URDF's visuals")
    try:
        visual = pin.buildGeomFromUrdf(
            robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=list(robot.package_dirs)
        )
    except Exception as exc:  # noqa: BLE001 - Pinocchio raises bare exceptions
        raise ConfigurationError(f"could not build the visual geometry of {robot.urdf_path}: {exc}") from exc
    if visual.ngeoms == 0:
        raise ConfigurationError(f"robot {robot.name!r} has no visual geometry in {robot.urdf_path}")
    return visual


def _poses_and_states(
    robot: Robot, visual: Any, trajs: Mapping[str, Trajectory], times: Array, bands: Array
) -> tuple[dict[str, list[list[Array]]], dict[str, list[str]], dict[str, float]]:
    """Per trajectory: the placements per frame and geometry, the state strings and the smallest margin.

    A geometry's state string has one character per frame, ``"0"`` clear, ``"1"`` in the band
    and ``"2"`` past the limit (the worst over the DoFs of its parent joint); it is empty when
    the geometry hangs on no moving joint or never leaves ``"0"``. The smallest margin [rad]
    is over every limited DoF and sample (``inf`` when there is none).
    """
    model = robot.model
    data = model.createData()
    vdata = visual.createData()
    geoms = list(visual.geometryObjects)
    poses: dict[str, list[list[Array]]] = {}
    states: dict[str, list[str]] = {}
    summaries: dict[str, float] = {}
    for label, tr in trajs.items():
        qs, ms = _frames(robot, tr, times)
        frames_t: list[list[Array]] = []
        for qk in qs:
            pin.forwardKinematics(model, data, qk)
            pin.updateGeometryPlacements(model, data, visual, vdata)
            frames_t.append([np.array(vdata.oMg[i].homogeneous) for i in range(len(geoms))])
        poses[label] = frames_t
        code = np.zeros(ms.shape, dtype=np.int8)
        lim = robot.limited
        code[:, lim] = np.where(ms[:, lim] < 0.0, 2, np.where(ms[:, lim] < bands[lim], 1, 0))
        per_geom: list[str] = []
        for g in geoms:
            jm = model.joints[g.parentJoint]
            if g.parentJoint == 0 or jm.nv == 0:
                per_geom.append("")
                continue
            c = code[:, jm.idx_v : jm.idx_v + jm.nv].max(axis=1)
            per_geom.append("".join("012"[int(x)] for x in c) if c.any() else "")
        states[label] = per_geom
        finite = margins(robot, tr)[:, robot.limited]
        summaries[label] = float(finite.min()) if finite.size else math.inf
    return poses, states, summaries


def _record(
    vis: Any,
    window: SceneRecorder,
    robot: Robot,
    visual: Any,
    poses: dict[str, list[list[Array]]],
    states: dict[str, list[str]],
    summaries: dict[str, float],
    offsets: dict[str, Array],
    top: float,
    fps: float,
) -> tuple[Any, list[dict[str, Any]]]:
    """Load one robot per trajectory into ``vis`` and record their animation.

    The first robot's visuals are loaded by Pinocchio's meshcat visualiser, the others clone
    them. Returns the animation and, per trajectory, what the player reads: its label, root
    path, label anchor [m], smallest margin [rad] and, per geometry, its path and state string.
    """
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer
    from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

    model = robot.model
    geoms = list(visual.geometryObjects)
    anim = Animation(default_framerate=fps)
    names: dict[str, list[str]] = {}
    first: str | None = None
    robots_js: list[dict[str, Any]] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unsupported visuals are reported below
        for label in poses:
            root = f"{_ROOT}/{label}"
            vis[root].set_transform(_translation(offsets[label]))
            if first is None:
                viz = MeshcatVisualizer(model, None, visual)
                viz.initViewer(viewer=vis, open=False, loadModel=False)
                viz.loadViewerModel(rootNodeName=root)
                first = label
            names[label] = [f"{root}/visuals/{g.name}" for g in geoms]
            for gi, g in enumerate(geoms):
                node = names[label][gi]
                if label != first:
                    window.clones.append((_split(vis[names[first][gi]].path.lower()), _split(vis[node].path.lower())))
                T0 = applyScalingOnHomegeneousTransform(poses[label][0][gi], g.meshScale)
                vis[node].set_transform(T0)
            for k, frame in enumerate(poses[label]):
                af = anim.at_frame(vis, k)
                for gi in range(len(geoms)):
                    af[names[label][gi]].set_transform(frame[gi])
            robots_js.append(
                {
                    "label": label,
                    "root": _split(vis[root].path.lower()),
                    "anchor": (np.array([0.0, 0.0, top]) + offsets[label]).tolist(),
                    "min_margin": summaries[label] if math.isfinite(summaries[label]) else None,
                    "geoms": [
                        {"path": _split(vis[names[label][gi]].path.lower()), "states": states[label][gi]}
                        for gi in range(len(geoms))
                    ],
                }
            )
    first_paths = [_split(vis[n].path.lower()) for n in names[first or ""]]
    loaded = [g.name for g, fp in zip(geoms, first_paths, strict=True) if has_object(window, fp)]
    if not loaded:
        raise ConfigurationError(
            f"none of the {len(geoms)} visuals of {robot.name!r} could be loaded by meshcat "
            f"(check package_dirs {list(robot.package_dirs)})"
        )
    return anim, robots_js


def _translation(p: Sequence[float] | Array) -> Array:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float)
    return T


def _split(path: str) -> list[str]:
    return [p for p in path.split("/") if p]


def _player_file(name: str) -> str:
    """Return the text of one of the player's package data files (:data:`_PLAYER_FILES`)."""
    if name not in _PLAYER_FILES:
        raise ConfigurationError(f"{name!r} is not a player file; they are: {', '.join(_PLAYER_FILES)}")
    return resources.files(_PACKAGE).joinpath(name).read_text(encoding="utf-8")


def _page(**fields: str) -> str:
    """Return the HTML page: ``player.html`` filled with ``fields``, the style sheet and the player script."""
    return _player_file("player.html").format(
        style=_player_file("player.css"), player=_player_file("player.js"), **fields
    )
