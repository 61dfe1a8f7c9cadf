"""What a saved run records about the robot and the shield it ran with, and how it is read back.

:func:`~jointshield.simulate` stores :func:`robot_record` in ``Trajectory.meta["robot_source"]``
and :func:`shield_record` in ``meta["shield"]``, so that ``jointshield view`` shows a run against
the limits and bands it ran with, not against whatever a robot of the same name has today.
Every value is JSON: non-finite numbers are ``None``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError, RobotLoadError
from .robot import Robot

Array = NDArray[np.float64]

__all__ = ["check_limits", "robot_from_record", "robot_record", "shield_from_record", "shield_record"]


def _json_list(values: Any) -> list[float | None] | None:
    """A float array as a JSON list (``None`` for non-finite entries), or ``None``."""
    if values is None:
        return None
    return [float(x) if math.isfinite(float(x)) else None for x in np.asarray(values, dtype=float).ravel()]


def _array(values: Any, n: int, fill: float) -> Array | None:
    """A JSON list read back as ``(n,)``, ``fill`` for ``None``; ``None`` if absent or the wrong size."""
    if not isinstance(values, list) or len(values) != n:
        return None
    return np.array([fill if x is None else float(x) for x in values], dtype=float)


def robot_record(robot: Robot) -> dict[str, Any]:
    """What rebuilds ``robot``: its name, URDF path and text, package directories, locked joints
    and limit overrides (torque rate included). A robot made from a model in code records no URDF.
    """
    return {
        "name": robot.name,
        "urdf": str(robot.urdf_path) if robot.urdf_path is not None else None,
        "urdf_text": robot.urdf_text,
        "package_dirs": list(robot.package_dirs),
        "locked_joints": {k: float(v) for k, v in robot.locked_joints.items()},
        "effort_override": _json_list(robot.effort_override),
        "velocity_override": _json_list(robot.velocity_override),
        "torque_rate_override": _json_list(robot.torque_rate_override),
    }


def robot_from_record(record: Mapping[str, Any], package_dirs: Sequence[str | os.PathLike[str]] = ()) -> Robot:
    """Rebuild the robot of :func:`robot_record`: from the recorded URDF text (the file at the
    recorded path may since have changed or gone), meshes resolved against ``package_dirs``
    and then the recorded ones.

    Raises
    ------
    RobotLoadError
        The record holds no URDF (a model built in code): give the robot explicitly.
    """
    text, path = record.get("urdf_text"), record.get("urdf")
    if not isinstance(text, str):
        if not (isinstance(path, str) and Path(path).is_file()):
            raise RobotLoadError(
                f"the run of robot {record.get('name')!r} recorded no URDF (a model built in code?); "
                "give the robot (--robot NAME_OR_URDF)"
            )
        text = Path(path).read_text(encoding="utf-8", errors="replace")
    dirs = [*(str(d) for d in package_dirs), *(str(d) for d in record.get("package_dirs") or [])]
    robot = Robot.from_urdf_string(
        text,
        dirs,
        locked_joints=dict(record.get("locked_joints") or {}),
        name=str(record.get("name") or "robot"),
        urdf_path=path if isinstance(path, str) else None,
    )
    eff = _array(record.get("effort_override"), robot.nv, math.nan)
    vel = _array(record.get("velocity_override"), robot.nv, math.nan)
    rate = _array(record.get("torque_rate_override"), robot.nv, math.nan)
    if eff is None and vel is None and rate is None:
        return robot
    return Robot(
        model=robot.model,
        name=robot.name,
        urdf_path=robot.urdf_path,
        package_dirs=robot.package_dirs,
        locked_joints=robot.locked_joints,
        effort_override=eff,
        velocity_override=vel,
        torque_rate_override=rate,
        urdf_text=robot.urdf_text,
    )


def check_limits(robot: Robot, meta: Mapping[str, Any], label: str) -> None:
    """Raise :class:`~jointshield.errors.InvalidInputError` when the limits a run recorded
    (``meta["lower"]``, ``meta["upper"]``) are not ``robot``'s; a run that recorded none passes.
    """
    for side in ("lower", "upper"):
        fill = -math.inf if side == "lower" else math.inf
        rec = _array(meta.get(side), robot.nv, fill)
        if meta.get(side) is None:
            continue
        if rec is None:
            raise InvalidInputError(
                f"run {label!r} recorded {len(meta[side])} {side} limits; robot {robot.name!r} has nv={robot.nv}"
            )
        now = np.asarray(getattr(robot, side), dtype=float)
        bad = [i for i in range(robot.nv) if not (rec[i] == now[i] or abs(rec[i] - now[i]) <= 1e-9)]
        if bad:
            i = bad[0]
            raise InvalidInputError(
                f"run {label!r} ran with {side} limit {rec[i]:.6g} on joint {robot.dof_names[i]!r}, but robot "
                f"{robot.name!r} has {now[i]:.6g}; give the URDF the run was made with (--robot PATH)"
            )


def shield_record(controller: object) -> dict[str, Any] | None:
    """The shield behind ``controller`` (a :class:`~jointshield.ShieldedController`, or
    anything with a ``shield`` attribute that has ``parameters``): its bands and margins [rad],
    control period [s], gain, latency and barrier; ``None`` for any other
    controller.
    """
    shield = getattr(controller, "shield", None)
    params = getattr(shield, "parameters", None)
    band = getattr(params, "band", None)
    if band is None:
        return None
    return {
        "band": _json_list(band),
        "margin": _json_list(getattr(params, "margin", None)),
        "control_dt": float(getattr(shield, "control_dt", math.nan)),
        "gain": float(getattr(shield, "gain", 1.0)),
        "latency": int(getattr(shield, "latency", 0)),
        "barrier": repr(getattr(shield, "barrier", None)),
    }


def shield_from_record(robot: Robot, record: Mapping[str, Any]) -> Any:
    """A :class:`~jointshield.Shield` with the recorded bands, margins, gain and control period,
    whose ``parameters.band`` are the recorded bands (for the figures' bands and energy).

    Raises
    ------
    InvalidInputError
        The record does not fit ``robot`` (a different number of DoFs).
    """
    from .shield import Shield

    band = _array(record.get("band"), robot.nv, 0.0)
    margin = _array(record.get("margin"), robot.nv, 0.0)
    if band is None:
        raise InvalidInputError(f"the recorded shield bands do not fit robot {robot.name!r} (nv={robot.nv})")
    dt = record.get("control_dt")
    kwargs: dict[str, Any] = {"band": band, "gain": float(record.get("gain") or 1.0)}
    if margin is not None:
        kwargs["margin"] = margin
    if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0:
        kwargs["control_dt"] = float(dt)
    return Shield(robot, **kwargs)
