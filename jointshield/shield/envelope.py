r"""The speed envelope: bounds on the next-step speeds that keep the digital loop inside the
held range and below the velocity limits.

Toward the near limit a limited DoF may move at most at its reference speed measured in the
complete metric, :math:`v_{ref}\sqrt{m/(m + f'^2)}`, which falls to zero at the limit, and at
most half the remaining distance per control period. Past the frozen depth the bound becomes a
recovery speed back inside. Every DoF with a velocity limit also gets a velocity row.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .parameters import GOVERNOR_DECAY, POSITION_WEIGHT, SIGMA_MAX, VELOCITY_WEIGHT

Array = NDArray[np.float64]
#: The acceleration [rad/s²] a recovering joint gathers its speed at, given which side of its
#: range each limited DoF is on.
GatherRate = Callable[[NDArray[np.bool_]], Array]

__all__ = ["Envelope", "GatherRate", "Rows", "decayed"]


class Rows(NamedTuple):
    """The envelope as soft rows on the next-step speeds, one entry per row."""

    #: The DoF ``(nv,)`` index of each row.
    dof: NDArray[np.intp]
    #: Bounds on the row's next-step speed [rad/s] (``±inf`` where a side is free).
    lo: Array
    hi: Array
    #: The penalty of the row's slack.
    weight: Array
    #: The speed [rad/s] the row's slack is measured in.
    unit: Array


def decayed(bound: Array, v: Array, upper: bool) -> Array:
    """Next-step bound on a speed: ``bound``, or for a speed already beyond it, the speed with
    ``1 − GOVERNOR_DECAY`` of its excess removed (not stopped in one step).
    """
    if upper:
        return bound + GOVERNOR_DECAY * np.maximum(v - bound, 0.0)
    return bound + GOVERNOR_DECAY * np.minimum(v - bound, 0.0)


class Envelope:
    """The envelope of one shield: per limited DoF ``(n_limited,)`` arrays, per DoF ``(nv,)``
    for the velocity rows.

    Parameters
    ----------
    limited:
        ``(nv,)`` indices of the limited DoFs.
    center, band, margin, inertia:
        Centre of the held range, band width and margin [rad], the reference inertia
        :math:`M_{ii,max}` [kg·m²].
    reference_speed, recovery_speed, recovery_ramp:
        See :class:`~jointshield.shield.parameters.ShieldParameters`.
    speed_limit:
        ``(nv,)`` velocity limits, ``inf`` where none.
    control_dt:
        The control period [s].
    govern_velocity:
        Whether the envelope bounds the speeds (off: only the recovery rows).
    banded:
        Whether the barrier is banded (then no position row applies outside the bands).
    """

    def __init__(
        self,
        limited: NDArray[np.intp],
        center: Array,
        band: Array,
        inertia: Array,
        reference_speed: Array,
        recovery_speed: Array,
        recovery_ramp: Array,
        speed_limit: Array,
        control_dt: float,
        govern_velocity: bool,
        banded: bool,
    ) -> None:
        self.limited = limited
        self.center = center
        self.band = band
        self.inertia = inertia
        self.reference_speed = reference_speed
        self.recovery_speed = recovery_speed
        self.recovery_ramp = recovery_ramp
        self.speed_limit = speed_limit
        self.velocity_rows = np.flatnonzero(np.isfinite(speed_limit))
        self.control_dt = control_dt
        self.govern_velocity = govern_velocity
        self.banded = banded

    def position_bounds(
        self, ql: Array, vl: Array, sig: Array, f1: Array | None, gather: GatherRate
    ) -> tuple[Array, Array]:
        """Bounds ``(lo, hi)`` on the next-step speed of each limited DoF [rad/s] (``∓inf``
        where none applies): toward the near limit, the reference speed in the complete metric,
        at most half the remaining distance per period; a negative (recovering) speed past the
        frozen depth, ramping up over the recovery ramp, that a joint already coming back
        reaches at no more than ``gather``. A speed already beyond the envelope keeps
        ``GOVERNOR_DECAY`` of its excess, never more than the half-distance cap. Without
        ``govern_velocity``, only the recovery bound.
        """
        n = ql.size
        if f1 is None:
            return np.full(n, -np.inf), np.full(n, np.inf)
        m = self.inertia
        toward = self.reference_speed * np.sqrt(m / (m + f1 * f1))
        out = sig >= SIGMA_MAX
        hard = 0.5 * np.maximum(1.0 - sig, 0.0) * self.band / self.control_dt
        if out.any():
            excess = (sig - SIGMA_MAX) * self.band
            rec = np.minimum(self.recovery_speed, excess * self.recovery_speed / self.recovery_ramp)
            toward = np.where(out, -rec, toward)
            hard = np.where(out, np.inf, hard)
        upper_side = ql > self.center
        speed_out = np.where(upper_side, vl, -vl)  # speed toward the near limit
        bound = np.minimum(decayed(toward, speed_out, upper=True), hard)
        if out.any():  # a joint already coming back gathers its recovery speed at the gather rate
            coming_back = out & (speed_out <= 0.0)
            if coming_back.any():
                step = gather(upper_side) * self.control_dt
                bound = np.where(coming_back, np.maximum(bound, speed_out - step), bound)
        if not self.govern_velocity:  # only the recovery of a joint past the frozen depth
            bound = np.where(out, bound, np.inf)
        elif self.banded:
            bound = np.where(sig > 0.0, bound, np.inf)
        hi = np.where(upper_side, bound, np.inf)
        lo = np.where(upper_side, -np.inf, -bound)
        return lo, hi

    def rows(self, ql: Array, v: Array, sig: Array, f1: Array | None, gather: GatherRate) -> Rows:
        """The envelope as :class:`Rows`: position rows on the limited DoFs first, then
        velocity-limit rows on every DoF with a velocity limit. A row's slack is measured in
        the velocity limit (the reference speed on a joint without one), so an overspeed costs
        the same share of the limit on a light wrist as on a heavy shoulder.
        """
        lo_p, hi_p = self.position_bounds(ql, v[self.limited], sig, f1, gather)
        keep = np.isfinite(lo_p) | np.isfinite(hi_p)
        dofs, los, his = [self.limited[keep]], [lo_p[keep]], [hi_p[keep]]
        ws, units = [np.full(int(keep.sum()), POSITION_WEIGHT)], [self.reference_speed[keep]]
        vr = self.velocity_rows
        if self.govern_velocity and vr.size:
            cap = self.speed_limit[vr]
            dofs.append(vr)
            los.append(decayed(-cap, v[vr], upper=False))
            his.append(decayed(cap, v[vr], upper=True))
            ws.append(np.full(vr.size, VELOCITY_WEIGHT))
            units.append(cap)
        return Rows(
            np.concatenate(dofs), np.concatenate(los), np.concatenate(his), np.concatenate(ws), np.concatenate(units)
        )
