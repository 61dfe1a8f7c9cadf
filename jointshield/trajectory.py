"""Trajectories: what a rollout recorded, saved to and loaded from ``.npz``."""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError

Array = NDArray[np.float64]

__all__ = ["Trajectory"]

_ARRAYS = ("t", "q", "v", "tau_nominal", "tau", "tau_applied", "margin")


@dataclass(eq=False)
class Trajectory:
    """A rollout sampled at the control period.

    Attributes
    ----------
    t:
        Times ``(N,)`` [s].
    q, v:
        Configurations ``(N, nq)`` and velocities ``(N, nv)`` at those times.
    tau_nominal:
        The nominal controller's torque ``(N, nv)`` [N·m] (held over the following period);
        NaN in the last row.
    tau:
        The torque the (shielded) controller commanded ``(N, nv)``; NaN in the last row.
    tau_applied:
        The torque the plant's actuators applied after its effort clipping ``(N, nv)`` (without
        the ``external`` torque of :func:`~jointshield.simulate`); NaN in the last row.
    margin:
        Distance to the nearest limit per DoF ``(N, nv)`` [rad]; negative is a violation,
        ``inf`` on DoFs without limits. Computed over every plant substep, so a crossing
        between two samples shows in the next row as well.
    meta:
        JSON-serialisable metadata (robot name, control period, label, …).
    """

    t: Array
    q: Array
    v: Array
    tau_nominal: Array
    tau: Array
    tau_applied: Array
    margin: Array
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def min_margin(self) -> Array:
        """Smallest margin per DoF over the run ``(nv,)`` [rad]."""
        return np.min(self.margin, axis=0)

    @property
    def violated(self) -> bool:
        """Whether any limited DoF crossed its limit."""
        return bool(np.any(self.margin < 0.0))

    @property
    def dt(self) -> float:
        """The control period [s]."""
        return float(self.meta.get("control_dt", self.t[1] - self.t[0] if self.t.size > 1 else 0.0))

    def peak_effort_ratio(self, effort_limit: Array) -> Array:
        """Largest ``|tau| / effort_limit`` per DoF over the run ``(nv,)``."""
        with np.errstate(divide="ignore", invalid="ignore"):
            r = np.nanmax(np.abs(self.tau[:-1]), axis=0) / np.asarray(effort_limit)
        return np.where(np.isfinite(r), r, 0.0)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the trajectory to ``path`` (``.npz``); returns the path written."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(p, meta=np.array(json.dumps(self.meta)), **{k: getattr(self, k) for k in _ARRAYS})
        return p

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Trajectory:
        """Read a trajectory written by :meth:`save`."""
        p = Path(path)
        if not p.is_file():
            raise InvalidInputError(f"trajectory file not found: {p}")
        what = f"{p} is not a jointshield trajectory"
        try:
            z = np.load(p, allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InvalidInputError(f"{what}: not a NumPy .npz archive (Trajectory.save writes one)") from exc
        if not isinstance(z, np.lib.npyio.NpzFile):
            raise InvalidInputError(f"{what}: a single array, not the archive Trajectory.save writes")
        try:
            with z:
                missing = [k for k in (*_ARRAYS, "meta") if k not in z.files]
                if missing:
                    raise InvalidInputError(f"{what}: missing {', '.join(missing)} (not written by Trajectory.save)")
                arrays = {k: np.array(z[k]) for k in _ARRAYS}
                meta = json.loads(str(z["meta"]))
        except InvalidInputError:
            raise
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise InvalidInputError(f"{what}: {exc}") from exc
        if not isinstance(meta, dict):
            raise InvalidInputError(f"{what}: its meta is not a JSON object")
        return cls(**arrays, meta=meta)

    def __len__(self) -> int:
        return int(self.t.size)
