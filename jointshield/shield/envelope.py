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

from .braking import braking_speed_bound, governed_speed_bound, stopping_distance
from .lookahead import Lookahead
from .parameters import (
    BRAKING_WATCH,
    CONFIGURATION_JERK_SHARE,
    GOVERNOR_DECAY,
    JERK_SHARE,
    POSITION_WEIGHT,
    SIGMA_MAX,
    VELOCITY_WEIGHT,
)

Array = NDArray[np.float64]
#: The acceleration [rad/s²] a recovering joint gathers its speed at, given which side of its
#: range each limited DoF is on.
GatherRate = Callable[[NDArray[np.bool_]], Array]

__all__ = ["Envelope", "GatherRate", "RateLimitedBrake", "Rows", "decayed"]


class RateLimitedBrake(NamedTuple):
    """What the braking analysis under a torque-rate limit needs."""

    #: Braking deceleration [rad/s²] per limited DoF.
    deceleration: Array
    #: Braking jerk [rad/s³] per DoF ``(nv,)``.
    jerk: Array
    #: Half-width of each limited DoF's held range [rad].
    halfrange: Array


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
    #: The number of position rows (toward the held limits), which come first; the rest are
    #: velocity-limit rows.
    positions: int = 0
    #: Under a rate limit, per row, whether it is the recovery row of a joint past the frozen
    #: depth (:func:`~jointshield.shield.filter.own_first` caps that joint's push); ``None``
    #: without a rate limit.
    recovering: NDArray[np.bool_] | None = None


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
    rate_limited:
        Under a torque-rate limit, the :class:`RateLimitedBrake`. Then a limited DoF's
        next-step speed toward its limit also keeps the rate-limited brake's stopping distance
        within the held range, everywhere, and the velocity rows leave room to ramp the
        acceleration down (:mod:`~jointshield.shield.braking`). ``None``: no rate limit.
    inertia_error:
        Under a rate limit, how far the plant's masses and inertias may be from the model's, as
        a fraction: every row then holds on every such plant (:meth:`robust`). Without a rate
        limit it is not used.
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
        rate_limited: RateLimitedBrake | None = None,
        inertia_error: float = 0.0,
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
        self.rate_limited = rate_limited
        self.inertia_error = inertia_error if rate_limited is not None else 0.0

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

    def rows(
        self,
        ql: Array,
        v: Array,
        sig: Array,
        f1: Array | None,
        gather: GatherRate,
        a: Array | None = None,
        a_free: Array | None = None,
        jerk: Array | None = None,
    ) -> Rows:
        """The envelope as :class:`Rows`: position rows on the limited DoFs first, then
        velocity-limit rows on every DoF with a velocity limit. A row's slack is measured in
        the velocity limit (the reference speed on a joint without one), so an overspeed costs
        the same share of the limit on a light wrist as on a heavy shoulder. Under a rate limit,
        ``a`` ``(nv,)`` [rad/s²] is the acceleration of the candidate torque, where the braking
        rows are linearised; with an ``inertia_error`` it needs ``a_free`` ``(nv,)``, the free
        acceleration, and every row then holds on every plant within that error
        (:meth:`robust`). ``jerk`` ``(n_limited,)`` [rad/s³] is the jerk the braking rows count
        on at this configuration (:meth:`configuration_jerk`; default the brake's own).
        """
        lo_p, hi_p = self.position_bounds(ql, v[self.limited], sig, f1, gather)
        if self.rate_limited is not None and self.govern_velocity and a is not None:
            lo_p, hi_p = self._braking_bounds(ql, v, a, sig, lo_p, hi_p, jerk)
        keep = np.isfinite(lo_p) | np.isfinite(hi_p)
        dofs, los, his = [self.limited[keep]], [lo_p[keep]], [hi_p[keep]]
        recovering = [(sig >= SIGMA_MAX)[keep]]
        ws, units = [np.full(int(keep.sum()), POSITION_WEIGHT)], [self.reference_speed[keep]]
        vr = self.velocity_rows
        if self.govern_velocity and vr.size:
            cap = self.speed_limit[vr]
            dofs.append(vr)
            if self.rate_limited is None:
                los.append(decayed(-cap, v[vr], upper=False))
                his.append(decayed(cap, v[vr], upper=True))
            else:
                jerk = self.rate_limited.jerk[vr]
                his.append(
                    np.minimum(decayed(cap, v[vr], upper=True), governed_speed_bound(v[vr], cap, jerk, self.control_dt))
                )
                los.append(
                    -np.minimum(
                        decayed(cap, -v[vr], upper=True), governed_speed_bound(-v[vr], cap, jerk, self.control_dt)
                    )
                )
            ws.append(np.full(vr.size, VELOCITY_WEIGHT if self.rate_limited is None else POSITION_WEIGHT))
            units.append(cap)
            recovering.append(np.zeros(vr.size, dtype=bool))
        dof, lo, hi = np.concatenate(dofs), np.concatenate(los), np.concatenate(his)
        if self.inertia_error and a_free is not None:
            lo, hi = self.robust(dof, v, a_free, lo, hi)
        out = np.concatenate(recovering) if self.rate_limited is not None else None
        return Rows(dof, lo, hi, np.concatenate(ws), np.concatenate(units), int(keep.sum()), out)

    def robust(self, dof: NDArray[np.intp], v: Array, a_free: Array, lo: Array, hi: Array) -> tuple[Array, Array]:
        r"""Bounds ``(lo, hi)`` on the plant's next-step speeds of the DoFs ``dof`` turned into
        bounds on the model's that keep them on every plant :math:`h \in [1-e, 1+e]` times the
        model (``inertia_error`` :math:`e`). Such a plant shares the model's free acceleration
        :math:`a_f` and scales the acceleration the torque adds by :math:`1/h`, so its next speed
        is :math:`v_f + w/h` with :math:`v_f = v + a_f\Delta t` and :math:`w` what the torque adds
        on the model. For every :math:`h`, :math:`v_f + w/h \le b` holds exactly when
        :math:`w \le (1 - e)(b - v_f)` for :math:`b \ge v_f` and :math:`w \le (1 + e)(b - v_f)`
        for :math:`b < v_f` (and the mirror image for ``lo``).
        """
        e = self.inertia_error
        vf = v[dof] + a_free[dof] * self.control_dt
        with np.errstate(invalid="ignore"):
            up, down = hi - vf, lo - vf
            hi = np.where(np.isfinite(hi), vf + up * np.where(up >= 0.0, 1.0 - e, 1.0 + e), hi)
            lo = np.where(np.isfinite(lo), vf + down * np.where(down <= 0.0, 1.0 - e, 1.0 + e), lo)
        return lo, hi

    def _ahead(self, ql: Array) -> tuple[Array, Array]:
        """Per limited DoF: the distance to the held limit ahead [rad] and the sign of the way
        toward it (+1 toward the upper limit).
        """
        assert self.rate_limited is not None
        return self.rate_limited.halfrange - np.abs(ql - self.center), np.where(ql > self.center, 1.0, -1.0)

    def _toward(self, ql: Array, v: Array, a: Array) -> tuple[Array, Array, Array, NDArray[np.bool_]]:
        """Per limited DoF: the distance to the held limit ahead [rad], and the next-step speed
        [rad/s] and acceleration [rad/s²] toward it under ``a``, and which side it is on.
        """
        d, sign = self._ahead(ql)
        al = sign * a[self.limited]
        return d, sign * v[self.limited] + al * self.control_dt, al, sign > 0.0

    def lookahead(
        self,
        ql: Array,
        sig: Array,
        jerk: Array,
        minv: Array,
        a_free: Array | None,
        rate: Array,
        box: tuple[Array, Array],
        horizon: float,
    ) -> Lookahead:
        """Under a rate limit, what the filter's lookahead needs at the limited positions ``ql``
        and depths ``sig``: ``jerk`` is the jerk the braking rows count on there
        (:meth:`configuration_jerk`), ``minv`` the configuration's :math:`M^{-1}`, ``a_free``
        the free acceleration (``None`` without an inertia error), ``rate`` the torque rates and
        ``box`` the effort limits, ``(nv,)`` each, and ``horizon`` the lookahead's horizon [s].
        Joints past the frozen depth get no rows. A torque change along the ramp counts for what
        it does in the heaviest configuration, :math:`1/M_{ii,max}` on a joint's own
        acceleration, where this configuration's :math:`(M^{-1})_{ii}` says more: the arm moves
        over the horizon, and a light configuration's inverse inertia does not last.
        """
        assert self.rate_limited is not None
        d, sign = self._ahead(ql)
        trust = np.minimum(1.0, 1.0 / (self.inertia * np.diag(minv)[self.limited]))
        return Lookahead(
            self.limited, sign, d, self.rate_limited.deceleration, jerk, sig < SIGMA_MAX, self.reference_speed,
            a_free, self.inertia_error, rate, box[0], box[1], horizon, trust,
        )  # fmt: skip

    def configuration_jerk(self, minv: Array) -> Array:
        r"""The jerk [rad/s³] the braking rows count on per limited DoF at a configuration whose
        :math:`M^{-1}` is ``minv``: ``CONFIGURATION_JERK_SHARE`` of the joint's own jerk there on
        the heaviest plant, :math:`R_i (M^{-1})_{ii} / (1 + e)` (its acceleration under its own
        torque ramping at the rate, the others held), and never less than the brake's own
        :attr:`RateLimitedBrake.jerk` (``JERK_SHARE`` of :math:`R_i / ((1 + e) M_{ii,max})`),
        which holds at every configuration. It counts on more only where this configuration's
        own jerk is more than ``JERK_SHARE / CONFIGURATION_JERK_SHARE`` times the heaviest's: a
        near-singular :math:`M` (two joints nearly aligned) or a light pose.
        """
        brake = self.rate_limited
        assert brake is not None
        lim = self.limited
        own = brake.jerk[lim] * self.inertia * np.diag(minv)[lim]  # JERK_SHARE of R (M⁻¹)ᵢᵢ/(1+e)
        return np.maximum(brake.jerk[lim], own * (CONFIGURATION_JERK_SHARE / JERK_SHARE))

    def _braking_bounds(
        self, ql: Array, v: Array, a: Array, sig: Array, lo: Array, hi: Array, jerk: Array | None = None
    ) -> tuple[Array, Array]:
        """``(lo, hi)`` tightened by the rate-limited brake's rows where they may bind: the
        stopping distance at the candidate is more than ``BRAKING_WATCH`` of the distance left.
        """
        brake = self.rate_limited
        assert brake is not None
        d, vn, an, upper_side = self._toward(ql, v, a)
        jerk = brake.jerk[self.limited] if jerk is None else jerk
        s = stopping_distance(vn, an, brake.deceleration, jerk)[0]
        watch = (s + vn * self.control_dt > BRAKING_WATCH * d) & (sig < SIGMA_MAX)
        if not watch.any():
            return lo, hi
        bound = braking_speed_bound(vn, an, d, brake.deceleration, jerk, self.control_dt)
        bound = np.where(watch, bound, np.inf)
        return np.where(upper_side, lo, np.maximum(lo, -bound)), np.where(upper_side, np.minimum(hi, bound), hi)

    def holds(self, ql: Array, v: Array, a: Array, a_free: Array | None = None, jerk: Array | None = None) -> bool:
        """Under a rate limit: whether the next-step state under the acceleration ``a``
        ``(nv,)`` keeps every braking and velocity row (the shield may then send its torque
        unchanged); with an ``inertia_error`` and the free acceleration ``a_free``, on the
        lightest and the heaviest plant within it (:meth:`robust`). ``jerk`` as in :meth:`rows`.
        """
        brake = self.rate_limited
        assert brake is not None
        jerk = brake.jerk[self.limited] if jerk is None else jerk
        if self.inertia_error and a_free is not None:
            e = self.inertia_error
            return all(self._holds(ql, v, a_free + (a - a_free) / h, jerk) for h in (1.0 - e, 1.0 + e))
        return self._holds(ql, v, a, jerk)

    def _holds(self, ql: Array, v: Array, a: Array, jerk: Array) -> bool:
        brake = self.rate_limited
        assert brake is not None
        dt = self.control_dt
        d, vn, an, _ = self._toward(ql, v, a)
        s = stopping_distance(vn, an, brake.deceleration, jerk)[0]
        if (s + vn * dt > BRAKING_WATCH * d).any():
            return False
        vr = self.velocity_rows
        if not vr.size:
            return True
        vnext = v[vr] + a[vr] * dt
        cap, jerk = self.speed_limit[vr], brake.jerk[vr]
        over = np.maximum(a[vr] * np.sign(vnext), 0.0)
        return bool((np.abs(vnext) + over * over / (2.0 * jerk) <= cap).all())
