"""Visualisation: self-contained HTML animations (meshcat) and figures (matplotlib).

:func:`export_html` writes one HTML file that replays one or more trajectories side by side
in meshcat's three.js viewer; it opens from ``file://`` without a server or a network.
:func:`plot` draws joint positions against their limits and bands, torques and energy.
:func:`view_main` is the ``jointshield view`` command line.

Colour coding of the HTML animation: every visual of a link driven by a limited joint is
drawn in its own colour while the joint is clear of its barrier band, turns **amber** while
the joint is inside its band (``margin < band``) and **red** once the joint is past its limit
(``margin < 0``). The state of each animation frame is the worst over the trajectory samples
that frame covers, so a brief crossing between two frames still shows.
"""

from __future__ import annotations

import argparse
import base64
import gzip
import json
import math
import os
import struct
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .errors import ConfigurationError, InvalidInputError, JointShieldError
from .robot import Robot
from .trajectory import Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from .shield import Shield

Array = NDArray[np.float64]

__all__ = ["ExportResult", "export_html", "plot", "view_main"]

#: RGB [0-1] of a link whose joint is inside its barrier band.
BAND_COLOR = (1.0, 0.62, 0.0)
#: RGB [0-1] of a link whose joint is past its limit.
LIMIT_COLOR = (0.9, 0.08, 0.08)

_FIGURE_FORMATS = ("png", "svg", "pdf")
_ROOT = "jointshield"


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


# ---------------------------------------------------------------------------------------------- inputs
def _trajectories(trajectory_or_dict: Trajectory | Mapping[str, Trajectory]) -> dict[str, Trajectory]:
    if isinstance(trajectory_or_dict, Trajectory):
        label = str(trajectory_or_dict.meta.get("label") or "trajectory")
        items: dict[str, Trajectory] = {label: trajectory_or_dict}
    elif isinstance(trajectory_or_dict, Mapping):
        items = dict(trajectory_or_dict)
    else:
        raise InvalidInputError(
            f"expected a Trajectory or a mapping label -> Trajectory; got {type(trajectory_or_dict).__name__}"
        )
    if not items:
        raise InvalidInputError("no trajectory given: the mapping label -> Trajectory is empty")
    for label, traj in items.items():
        if not isinstance(label, str) or not label.strip() or "/" in label:
            raise InvalidInputError(f"trajectory label {label!r} must be a non-empty string without '/'")
        if not isinstance(traj, Trajectory):
            raise InvalidInputError(f"trajectory {label!r} is a {type(traj).__name__}, not a jointshield Trajectory")
    return items


def _check_trajectory(robot: Robot, label: str, traj: Trajectory) -> None:
    q = np.asarray(traj.q)
    t = np.asarray(traj.t)
    if q.ndim != 2 or q.shape[1] != robot.nq:
        raise InvalidInputError(
            f"trajectory {label!r}: q has shape {q.shape}, expected (N, {robot.nq}) for robot {robot.name!r}"
        )
    if t.shape != (q.shape[0],) or t.size == 0:
        raise InvalidInputError(f"trajectory {label!r}: t has shape {t.shape}, expected ({q.shape[0]},) with N >= 1")
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(t))):
        raise InvalidInputError(f"trajectory {label!r}: t and q must be finite")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        raise InvalidInputError(f"trajectory {label!r}: times t must be strictly increasing")


def _bands(robot: Robot, shield: Shield | None) -> Array:
    """Band width per DoF ``(nv,)`` [rad]: the shield's, else a default shield's, else 10 % of the range."""
    if shield is not None:
        band = np.asarray(shield.parameters.band, dtype=float)
        if band.shape != (robot.nv,):
            raise ConfigurationError(f"shield.parameters.band has shape {band.shape}; the robot has nv={robot.nv}")
        return band
    from .shield import Shield

    try:
        return np.asarray(Shield(robot).parameters.band, dtype=float)
    except JointShieldError:
        rng = np.where(robot.limited, robot.upper - robot.lower, 0.0)
        return 0.1 * rng


def _margins(robot: Robot, traj: Trajectory) -> Array:
    """Distance to the nearest limit ``(N, nv)`` [rad]: the recorded one, else from q."""
    m = np.asarray(traj.margin, dtype=float)
    if m.shape == (len(traj.t), robot.nv):
        return m
    out = np.full((len(traj.t), robot.nv), np.inf)
    lim = robot.limited
    qd = np.asarray(traj.q)[:, robot.q_index[lim]]
    out[:, lim] = np.minimum(qd - robot.lower[lim], robot.upper[lim] - qd)
    return out


# ---------------------------------------------------------------------------------------------- meshcat
class _SceneRecorder:
    """A meshcat window that keeps the scene in memory instead of sending it to a server.

    It holds the scene like meshcat's server does (one object, transform and property list per
    path, later commands replacing earlier ones) and builds the static HTML in
    :meth:`get_scene`, which is what ``meshcat.Visualizer.static_html()`` calls. No process is
    started and no socket is opened.
    """

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.animation: bytes | None = None
        self.clones: list[tuple[list[str], list[str]]] = []
        self.data: dict[str, Any] = {}
        self.title = "jointshield"
        self.compress = True
        self.web_url = ""

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        kind = data["type"]
        path = [p for p in str(data.get("path", "")).split("/") if p]
        packed = umsgpack.packb(data)
        if kind == "set_animation":
            self.animation = packed
        elif kind == "set_object":
            node = find_node(self.tree, path)
            node.object = packed
            node.properties = []
        elif kind == "set_transform":
            find_node(self.tree, path).transform = packed
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(packed)
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                from meshcat.servers.tree import SceneTree

                self.tree = SceneTree()
        else:
            raise ConfigurationError(f"meshcat command {kind!r} cannot be exported to static HTML")

    def get_image(self) -> None:  # pinocchio checks that the viewer can take images
        raise ConfigurationError("a static HTML export cannot capture images; open the HTML in a browser")

    def _stream(self) -> bytes:
        from meshcat.servers.tree import walk

        blobs: list[bytes] = []
        for node in walk(self.tree):
            if node.object is not None:
                blobs.append(node.object)
            blobs.extend(node.properties)
            if node.transform is not None:
                blobs.append(node.transform)
        out = bytearray()
        for b in blobs:
            out += struct.pack("<I", len(b)) + b
        return bytes(out)

    def get_scene(self) -> str:
        import meshcat

        viewer_js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text(encoding="utf-8")
        stream = self._stream()
        anim = self.animation or b""
        if self.compress:
            stream, anim = gzip.compress(stream, 6), gzip.compress(anim, 6)
        data = dict(self.data, clones=self.clones, compressed=self.compress)
        data_json = json.dumps(data, separators=(",", ":")).replace("<", "\\u003c")
        title = self.title.replace("&", "&amp;").replace("<", "&lt;")
        return _HTML.format(
            title=title,
            viewer_js=viewer_js,
            data=data_json,
            scene=base64.b64encode(stream).decode("ascii"),
            animation=base64.b64encode(anim).decode("ascii"),
            player=_PLAYER_JS,
        )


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
    marg = _margins(robot, traj)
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
    from meshcat.animation import Animation
    from pinocchio.visualize import MeshcatVisualizer
    from pinocchio.visualize.meshcat_visualizer import applyScalingOnHomegeneousTransform

    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and fps > 0):
        raise ConfigurationError(f"fps must be a positive number of frames per second; got {fps!r}")
    if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
        raise ConfigurationError(f"spacing must be a positive distance [m]; got {spacing!r}")
    trajs = _trajectories(trajectory_or_dict)
    for label, tr in trajs.items():
        _check_trajectory(robot, label, tr)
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

    model = robot.model
    data = model.createData()
    vdata = visual.createData()
    times = _resample_times(trajs, float(fps))
    bands = _bands(robot, shield)
    geoms = list(visual.geometryObjects)

    # placements per trajectory, frame and geometry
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
        finite = _margins(robot, tr)[:, robot.limited]
        summaries[label] = float(finite.min()) if finite.size else math.inf

    pts = np.array([T[:3, 3] for fr in poses.values() for frame in fr for T in frame])
    ext = float(np.ptp(pts, axis=0).max()) if pts.size else 0.0
    pad = max(0.1, 0.15 * ext)
    direction, axis, step = _layout(pts, len(trajs), spacing)
    offsets = {label: (k - 0.5 * (len(trajs) - 1)) * step * axis for k, label in enumerate(trajs)}
    all_pts = np.concatenate([pts + off for off in offsets.values()])
    target, cam = _camera(all_pts, direction, pad)

    window = _SceneRecorder()
    window.compress = bool(compress)
    vis = meshcat.Visualizer(window=window)
    anim = Animation(default_framerate=fps)
    names: dict[str, list[str]] = {}
    first: str | None = None
    robots_js: list[dict[str, Any]] = []
    top = float(pts[:, 2].max()) + pad if pts.size else 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # unsupported visuals are reported below
        for label in trajs:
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
    loaded = [g.name for g, fp in zip(geoms, first_paths, strict=True) if _has_object(window, fp)]
    if not loaded:
        raise ConfigurationError(
            f"none of the {len(geoms)} visuals of {robot.name!r} could be loaded by meshcat "
            f"(check package_dirs {list(robot.package_dirs)})"
        )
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


def _translation(p: Sequence[float] | Array) -> Array:
    T = np.eye(4)
    T[:3, 3] = np.asarray(p, dtype=float)
    return T


def _split(path: str) -> list[str]:
    return [p for p in path.split("/") if p]


def _has_object(window: _SceneRecorder, path: list[str]) -> bool:
    from meshcat.servers.tree import find_node

    return find_node(window.tree, path).object is not None


_HTML = """<!DOCTYPE html>
<html>
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
body {{ margin: 0; overflow: hidden; font-family: sans-serif; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
.js-label {{ position: absolute; transform: translate(-50%, -100%); padding: 2px 8px; border-radius: 4px;
  background: rgba(255, 255, 255, 0.85); color: #222; font-size: 15px; font-weight: bold; white-space: nowrap;
  pointer-events: none; text-align: center; }}
.js-label small {{ display: block; font-weight: normal; font-size: 12px; }}
#js-info {{ position: absolute; left: 8px; bottom: 8px; padding: 4px 8px; border-radius: 4px;
  background: rgba(255, 255, 255, 0.85); color: #222; font-size: 13px; pointer-events: none; }}
.js-swatch {{ display: inline-block; width: 10px; height: 10px; margin: 0 3px 0 8px; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{viewer_js}
</script>
<script type="application/json" id="jointshield-data">{data}</script>
<script type="application/octet-stream" id="jointshield-scene">{scene}</script>
<script type="application/octet-stream" id="jointshield-animation">{animation}</script>
<script>
{player}
</script>
</body>
</html>
"""

_PLAYER_JS = r"""
(async function () {
  const D = JSON.parse(document.getElementById("jointshield-data").textContent);
  const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  const query = (location.hash || "").replace(/^#/, "") || (location.search || "").replace(/^\?/, "");
  const opts = new URLSearchParams(query);
  function b64(id) {
    const s = document.getElementById(id).textContent.trim();
    const bin = atob(s);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  async function unpack(bytes) {
    if (!D.compressed || bytes.length === 0) return bytes;
    const ds = new DecompressionStream("gzip");
    const buf = await new Response(new Blob([bytes]).stream().pipeThrough(ds)).arrayBuffer();
    return new Uint8Array(buf);
  }
  const scene = await unpack(b64("jointshield-scene"));
  const dv = new DataView(scene.buffer, scene.byteOffset, scene.byteLength);
  for (let off = 0; off < scene.length;) {
    const n = dv.getUint32(off, true);
    viewer.handle_command_bytearray(scene.slice(off + 4, off + 4 + n));
    off += 4 + n;
  }
  for (const [src, dst] of D.clones) {
    const s = viewer.scene_tree.find(src.concat(["<object>"])).object;
    if (s && s.children.length + (s.geometry ? 1 : 0) > 0) {
      viewer.scene_tree.find(dst.concat(["<object>"])).set_object(s.clone());
    }
  }
  const anim = await unpack(b64("jointshield-animation"));
  if (anim.length > 0) viewer.handle_command_bytearray(anim);
  if (viewer.gui && viewer.gui.close) viewer.gui.close();
  // camera: meshcat's world is z-up, three.js's y-up (x, y, z) -> (x, z, -y)
  const cp = D.camera.position, ct = D.camera.target;
  viewer.camera.position.set(cp[0], cp[2], -cp[1]);
  viewer.controls.target.set(ct[0], ct[2], -ct[1]);
  viewer.controls.update();

  const THREE = MeshCat.THREE;
  const colors = opts.get("colors") !== "0";
  const overlay = opts.get("overlay") !== "0";
  if (opts.get("hide") === "1") {
    viewer.scene_tree.find(["meshcat", "jointshield"]).set_property("visible", false);
  }
  // per geometry: its meshes with their own materials and original colours
  const geoms = [];
  for (const r of D.robots) {
    for (const g of r.geoms) {
      if (!g.states) continue;
      const node = viewer.scene_tree.find(g.path);
      const mats = [];
      node.object.traverse((o) => {
        if (!o.material) return;
        const own = Array.isArray(o.material) ? o.material.map((m) => m.clone()) : o.material.clone();
        o.material = own;
        for (const m of (Array.isArray(own) ? own : [own])) if (m.color) mats.push([m, m.color.clone()]);
      });
      geoms.push({ states: g.states, mats: mats, shown: "0" });
    }
  }
  const band = new THREE.Color(D.band_color[0], D.band_color[1], D.band_color[2]);
  const limit = new THREE.Color(D.limit_color[0], D.limit_color[1], D.limit_color[2]);
  // overlays
  const labels = [];
  let info = null;
  if (overlay) {
    for (const r of D.robots) {
      const el = document.createElement("div");
      el.className = "js-label";
      const mm = r.min_margin === null ? "" : "<small>min margin " + r.min_margin.toFixed(3) + " rad</small>";
      el.innerHTML = "";
      el.appendChild(document.createTextNode(r.label));
      el.insertAdjacentHTML("beforeend", mm);
      document.body.appendChild(el);
      const p = new THREE.Vector3(r.anchor[0], r.anchor[1], r.anchor[2]);
      viewer.scene.updateMatrixWorld();
      labels.push([el, p.applyMatrix4(viewer.scene.matrixWorld)]);
    }
    info = document.createElement("div");
    info.id = "js-info";
    document.body.appendChild(info);
  }
  function sw(c) {
    return '<span class="js-swatch" style="background:#' + c.getHexString() + '"></span>';
  }
  const legend = sw(band) + "in barrier band" + sw(limit) + "past limit";
  function currentTime() {
    const acts = viewer.animator.actions;
    if (!acts.length) return 0;
    return acts.reduce((a, x) => Math.max(a, x.time), 0);
  }
  function tick() {
    const t = currentTime();
    const k = Math.max(0, Math.min(D.frames - 1, Math.round(t * D.fps)));
    let dirty = false;
    for (const g of geoms) {
      const s = colors ? g.states[k] : "0";
      if (s === g.shown) continue;
      for (const [m, c0] of g.mats) m.color.copy(s === "2" ? limit : s === "1" ? band : c0);
      g.shown = s;
      dirty = true;
    }
    if (overlay) {
      const w = viewer.dom_element.clientWidth, h = viewer.dom_element.clientHeight;
      viewer.camera.updateMatrixWorld();
      for (const [el, p] of labels) {
        const v = p.clone().project(viewer.camera);
        el.style.left = ((v.x + 1) / 2 * w).toFixed(1) + "px";
        el.style.top = ((1 - v.y) / 2 * h).toFixed(1) + "px";
        el.style.display = v.z < 1 ? "block" : "none";
      }
      info.innerHTML = D.robot + " &middot; t = " + t.toFixed(2) + " s / " + D.duration.toFixed(2) + " s" + legend;
    }
    if (dirty) viewer.set_dirty();
    requestAnimationFrame(tick);
  }
  if (opts.has("t")) {
    viewer.animator.pause();
    viewer.animator.seek(parseFloat(opts.get("t")) || 0);
  } else if (opts.get("play") === "0") {
    viewer.animator.pause();
    viewer.animator.seek(0);
  }
  tick();
  viewer.set_dirty();
  document.body.dataset.ready = "1";
})().catch((err) => {
  document.body.dataset.ready = "error";
  document.body.insertAdjacentText("afterbegin", "jointshield: could not load the scene: " + err);
  throw err;
});
"""


# ---------------------------------------------------------------------------------------------- figures
def plot(
    trajectory: Trajectory | Mapping[str, Trajectory],
    robot: Robot,
    path: str | os.PathLike[str] | None = None,
    *,
    shield: Shield | None = None,
    max_points: int = 4000,
) -> Figure:
    """Draw a trajectory (or several, overlaid) against the robot's limits.

    One row per DoF: on the left the position [rad] with the limits (red dashed lines,
    ``gid`` ``"lower_limit"``/``"upper_limit"``) and, when a shield is given, its barrier
    bands (amber, ``gid`` ``"band"``); on the right the applied torque τ (solid) against the
    nominal τ_nom (dashed) [N·m] with the effort limits (grey dotted). A last row shows the
    energy of the complete system ``shield.energy(q, v)`` [J] when a shield is given.

    Parameters
    ----------
    trajectory:
        A :class:`~jointshield.Trajectory` or a mapping ``label -> Trajectory``.
    robot:
        The robot the trajectories ran on.
    path:
        Where to save the figure; the extension picks the format (``.png``, ``.svg``,
        ``.pdf``). ``None`` only returns the figure.
    shield:
        The shield whose bands and energy to draw.
    max_points:
        At most this many samples per curve are drawn (evenly decimated).

    Returns
    -------
    matplotlib.figure.Figure
        The figure; its axes are ``fig.axes`` (position and torque per DoF, then energy).

    Raises
    ------
    ConfigurationError
        The extension of ``path`` is not one of png, svg, pdf.
    InvalidInputError
        A trajectory does not fit the robot.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fmt = None
    if path is not None:
        fmt = Path(path).suffix.lower().lstrip(".")
        if fmt not in _FIGURE_FORMATS:
            raise ConfigurationError(
                f"cannot save a figure as {Path(path).name!r}: the extension must be one of "
                + ", ".join("." + f for f in _FIGURE_FORMATS)
            )
    trajs = _trajectories(trajectory)
    for label, tr in trajs.items():
        _check_trajectory(robot, label, tr)
        if np.asarray(tr.v).shape != (len(tr.t), robot.nv):
            raise InvalidInputError(f"trajectory {label!r}: v has shape {np.shape(tr.v)}, expected (N, {robot.nv})")
    nv = robot.nv
    rows = nv + (1 if shield is not None else 0)
    fig = Figure(figsize=(11.0, 1.7 * rows + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(rows, 2)
    band = np.asarray(shield.parameters.band, dtype=float) if shield is not None else None
    colours = ["C0", "C3", "C2", "C4", "C1", "C5"]
    pos_axes: list[Any] = []
    tau_axes: list[Any] = []
    for i in range(nv):
        axp = fig.add_subplot(gs[i, 0], sharex=pos_axes[0] if pos_axes else None)
        axt = fig.add_subplot(gs[i, 1], sharex=axp)
        pos_axes.append(axp)
        tau_axes.append(axt)
        name = robot.dof_names[i]
        for k, (label, tr) in enumerate(trajs.items()):
            sel = _decimate(len(tr.t), max_points)
            t = np.asarray(tr.t)[sel]
            c = colours[k % len(colours)]
            iq = int(robot.q_index[i])
            if iq >= 0:
                axp.plot(t, np.asarray(tr.q)[sel, iq], color=c, lw=1.2, label=label)
            axt.plot(t, np.asarray(tr.tau_applied)[sel, i], color=c, lw=1.2, label=f"τ {label}")
            axt.plot(t, np.asarray(tr.tau_nominal)[sel, i], color=c, lw=1.0, ls="--", alpha=0.8, label=f"τ_nom {label}")
        if robot.limited[i]:
            lo, up = float(robot.lower[i]), float(robot.upper[i])
            axp.axhline(lo, color="red", ls="--", lw=1.0, gid="lower_limit")
            axp.axhline(up, color="red", ls="--", lw=1.0, gid="upper_limit")
            if band is not None and band[i] > 0:
                axp.axhspan(lo, lo + band[i], color=BAND_COLOR, alpha=0.25, lw=0, gid="band")
                axp.axhspan(up - band[i], up, color=BAND_COLOR, alpha=0.25, lw=0, gid="band")
        eff = float(robot.effort_limit[i])
        if math.isfinite(eff) and eff > 0:
            axt.axhline(eff, color="0.5", ls=":", lw=1.0, gid="effort_limit")
            axt.axhline(-eff, color="0.5", ls=":", lw=1.0, gid="effort_limit")
        axp.set_ylabel(f"{name}\n[rad]", fontsize=8)
        axt.set_ylabel("τ [N·m]", fontsize=8)
        for ax in (axp, axt):
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
    pos_axes[0].set_title("position against limits" + (" and barrier bands" if band is not None else ""), fontsize=10)
    tau_axes[0].set_title("applied τ (solid) against nominal τ_nom (dashed)", fontsize=10)
    pos_axes[0].legend(fontsize=7, loc="best")
    if shield is not None:
        axe = fig.add_subplot(gs[nv, :], sharex=pos_axes[0])
        for k, (label, tr) in enumerate(trajs.items()):
            sel = _decimate(len(tr.t), max_points)
            q, v = np.asarray(tr.q)[sel], np.asarray(tr.v)[sel]
            e = np.array([shield.energy(qk, vk) for qk, vk in zip(q, v, strict=True)])
            axe.plot(np.asarray(tr.t)[sel], e, color=colours[k % len(colours)], lw=1.2, label=label, gid="energy")
        axe.set_yscale("symlog", linthresh=1.0)
        axe.set_ylabel("E [J] (symlog)", fontsize=8)
        axe.set_title("energy of the complete system", fontsize=10)
        axe.tick_params(labelsize=7)
        axe.grid(alpha=0.3)
        axe.set_xlabel("t [s]")
    else:
        pos_axes[-1].set_xlabel("t [s]")
        tau_axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{robot.name}: {', '.join(trajs)}", fontsize=11)
    if path is not None:
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, format=fmt, dpi=110)
    return fig


def _decimate(n: int, max_points: int) -> NDArray[np.int64]:
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max(2, max_points)).round().astype(np.int64))


# ---------------------------------------------------------------------------------------------- CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="jointshield view",
        description="Export trajectories (.npz) to a self-contained HTML animation and/or a figure.",
    )
    p.add_argument("runs", nargs="+", help="trajectory files written by Trajectory.save (.npz)")
    p.add_argument("--robot", help="robot name, profile or URDF (default: the trajectory's meta['robot'])")
    p.add_argument("--html", help="write the HTML animation here")
    p.add_argument("--plot", help="write the figure here (.png, .svg or .pdf)")
    p.add_argument("--fps", type=float, default=30.0, help="animation frames per second (default 30)")
    p.add_argument("--no-shield", action="store_true", help="draw no bands and no energy (no default Shield)")
    return p


def _load_robot(name: str) -> Robot:
    """Load a robot by name: example robots directly, everything else through :meth:`Robot.load`."""
    from .robot import EXAMPLE_ROBOTS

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
    from .shield import Shield

    parser = _parser()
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(view_main())
