"""Checks and margins of the trajectories handed to the exports and the figures."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidInputError
from ..robot import Robot
from ..trajectory import Trajectory

Array = NDArray[np.float64]

__all__ = ["check_trajectory", "margins", "trajectories"]


def trajectories(trajectory_or_dict: Trajectory | Mapping[str, Trajectory]) -> dict[str, Trajectory]:
    """The runs by label: a mapping as given, or one trajectory under its own label."""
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


def check_trajectory(robot: Robot, label: str, traj: Trajectory) -> None:
    """Raise :class:`~jointshield.errors.InvalidInputError` when ``traj`` does not fit ``robot``."""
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


def margins(robot: Robot, traj: Trajectory) -> Array:
    """Distance to the nearest limit ``(N, nv)`` [rad]: the recorded one, else from q."""
    m = np.asarray(traj.margin, dtype=float)
    if m.shape == (len(traj.t), robot.nv):
        return m
    return robot.limit_distance(np.asarray(traj.q, dtype=float))
