"""Figures (matplotlib, imported when a figure is drawn): positions against limits, torques, energy."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigurationError, InvalidInputError
from ..robot import Robot
from ..trajectory import Trajectory
from .colors import BAND_COLOR
from .inputs import Array, check_trajectory, trajectories

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from ..shield import Shield

__all__ = ["plot"]

_FIGURE_FORMATS = ("png", "svg", "pdf")
#: The colours of successive trajectories.
_COLOURS = ["C0", "C3", "C2", "C4", "C1", "C5"]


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
    trajs = trajectories(trajectory)
    for label, tr in trajs.items():
        check_trajectory(robot, label, tr)
        if np.asarray(tr.v).shape != (len(tr.t), robot.nv):
            raise InvalidInputError(f"trajectory {label!r}: v has shape {np.shape(tr.v)}, expected (N, {robot.nv})")
    nv = robot.nv
    rows = nv + (1 if shield is not None else 0)
    fig = Figure(figsize=(11.0, 1.7 * rows + 0.8), layout="constrained")
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(rows, 2)
    band = np.asarray(shield.parameters.band, dtype=float) if shield is not None else None
    pos_axes: list[Any] = []
    tau_axes: list[Any] = []
    for i in range(nv):
        axp = fig.add_subplot(gs[i, 0], sharex=pos_axes[0] if pos_axes else None)
        axt = fig.add_subplot(gs[i, 1], sharex=axp)
        pos_axes.append(axp)
        tau_axes.append(axt)
        _draw_dof(axp, axt, robot, i, trajs, band, max_points)
    pos_axes[0].set_title("position against limits" + (" and barrier bands" if band is not None else ""), fontsize=10)
    tau_axes[0].set_title("applied τ (solid) against nominal τ_nom (dashed)", fontsize=10)
    pos_axes[0].legend(fontsize=7, loc="best")
    if shield is not None:
        axe = fig.add_subplot(gs[nv, :], sharex=pos_axes[0])
        _draw_energy(axe, shield, trajs, max_points)
    else:
        pos_axes[-1].set_xlabel("t [s]")
        tau_axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{robot.name}: {', '.join(trajs)}", fontsize=11)
    if path is not None:
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, format=fmt, dpi=110)
    return fig


def _draw_dof(
    axp: Any,
    axt: Any,
    robot: Robot,
    i: int,
    trajs: Mapping[str, Trajectory],
    band: Array | None,
    max_points: int,
) -> None:
    """Draw DoF ``i``: its position against limits and bands on ``axp``, its torques on ``axt``."""
    name = robot.dof_names[i]
    for k, (label, tr) in enumerate(trajs.items()):
        sel = _decimate(len(tr.t), max_points)
        t = np.asarray(tr.t)[sel]
        c = _COLOURS[k % len(_COLOURS)]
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


def _draw_energy(axe: Any, shield: Shield, trajs: Mapping[str, Trajectory], max_points: int) -> None:
    """Draw the energy of the complete system ``shield.energy(q, v)`` [J] of each trajectory on ``axe``."""
    for k, (label, tr) in enumerate(trajs.items()):
        sel = _decimate(len(tr.t), max_points)
        q, v = np.asarray(tr.q)[sel], np.asarray(tr.v)[sel]
        e = np.array([shield.energy(qk, vk) for qk, vk in zip(q, v, strict=True)])
        axe.plot(np.asarray(tr.t)[sel], e, color=_COLOURS[k % len(_COLOURS)], lw=1.2, label=label, gid="energy")
    axe.set_yscale("symlog", linthresh=1.0)
    axe.set_ylabel("E [J] (symlog)", fontsize=8)
    axe.set_title("energy of the complete system", fontsize=10)
    axe.tick_params(labelsize=7)
    axe.grid(alpha=0.3)
    axe.set_xlabel("t [s]")


def _decimate(n: int, max_points: int) -> NDArray[np.int64]:
    if n <= max_points:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, max(2, max_points)).round().astype(np.int64))
