r"""The torque filter: the torque nearest to a given one, in units of the effort limits,
within the effort limits, whose next-step speeds stay inside the envelope.

Variables: the torque change per effort limit :math:`\xi` and one slack per envelope row, in
the row's speed unit, so the problem is well scaled on every robot. Each row is a soft
constraint with its weight, so the problem always has a solution; a row whose bounds cross
(``lo > hi``: the velocity governor forbidding the deceleration its decay asks for, or both bounds
widened by the inertia error), which no slack meets, is held at their midpoint, where the sum of
its two squared violations is least, and that problem is solved without the lookahead. It is
solved with DAQP; where DAQP stops short, the same problem (without the lookahead) is solved as
bounded least squares.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import daqp
import numpy as np
from numpy.typing import NDArray

from .envelope import Rows
from .lookahead import Lookahead, LookaheadRows, lookahead_reach, lookahead_rows
from .parameters import (
    BVLS_TOLERANCE,
    GATHER_HEADROOM,
    JERK_SHARE,
    LOOKAHEAD_PASSES,
    POSITION_WEIGHT,
    RAMP_END_WEIGHT,
    UNREACHABLE_SHARE,
)

Array = NDArray[np.float64]

__all__ = ["Filtered", "OwnFirst", "Recovery", "filter_torque", "own_first", "soft_rows_least_squares"]


class Filtered(NamedTuple):
    """The filter's result."""

    #: The torque [N·m], ``(nv,)``.
    tau: Array
    #: The model's acceleration under it [rad/s²], ``(nv,)``.
    a: Array
    #: Which solver gave it: ``"daqp"``; ``"daqp-without-lookahead"`` where DAQP stopped short
    #: on a problem with the lookahead's rows and the last one it solved (or the problem without
    #: them) gave it; or ``"bvls"`` for the bounded least-squares fallback.
    solver: Literal["daqp", "daqp-without-lookahead", "bvls"]


def soft_rows_least_squares(A: Array, w: Array, bl: Array, bu: Array) -> Array:
    r"""The filter's problem solved as bounded least squares, the fallback when DAQP stops short:
    with :math:`z` a box variable per row, :math:`\min \lVert\xi\rVert^2 + \sum_k w_k (A_k\xi - z_k)^2`
    over the box bounds of :math:`\xi` (the first ``n`` entries of ``bl``, ``bu``) and :math:`z`
    (the rest), which has the same minimiser. Returns :math:`\xi`, ``(n,)``.
    """
    from scipy.optimize import lsq_linear  # rarely needed: imported on first use

    r, n = A.shape
    sw = np.sqrt(w)
    M = np.zeros((n + r, n + r))
    M[:n, :n] = np.eye(n)
    M[n:, :n] = sw[:, None] * A
    M[n:, n:] = -np.diag(sw)
    lo = np.clip(bl, -1e12, 1e12)
    hi = np.clip(bu, -1e12, 1e12)
    # bounded least squares needs lo < hi: a fixed variable (zero effort) or a row pinned to one
    # value gets a width of one part in 10¹²
    mid = 0.5 * (lo + hi)
    tight = hi - lo <= 1e-12 * np.maximum(1.0, np.abs(mid))
    lo = np.where(tight, mid - 1e-12 * np.maximum(1.0, np.abs(mid)), lo)
    hi = np.where(tight, mid + 1e-12 * np.maximum(1.0, np.abs(mid)), hi)
    res = lsq_linear(M, np.zeros(n + r), bounds=(lo, hi), method="bvls", tol=BVLS_TOLERANCE)
    return np.clip(np.asarray(res.x[:n], dtype=float), lo[:n], hi[:n])


class Recovery(NamedTuple):
    """What caps the push of a recovering joint in :func:`own_first`, per DoF ``(nv,)``."""

    #: The acceleration [rad/s²] a recovering joint gathers its speed at (``inf`` where none).
    gather: Array
    #: The torque applied now [N·m].
    held: Array
    #: The model's acceleration under :attr:`held` [rad/s²].
    a_held: Array
    #: The joint velocities now [rad/s].
    v: Array
    #: The velocity limits [rad/s].
    speed: Array
    #: The torque rates [N·m/s] (``inf`` where none).
    rate: Array


def _turning(recovery: Recovery, dof: NDArray[np.intp], m: Array, down: NDArray[np.bool_], v: Array) -> Array:
    r"""The acceleration back [rad/s²] a recovering joint still moving out can take back in
    time, per row: the :math:`a` whose torque, ramped back down at ``JERK_SHARE`` of its
    rate-limited jerk :math:`J = R_i (M^{-1})_{ii}`, leaves it no faster back than its velocity
    limit, :math:`v_b + a^2/(2J) \le v_{max}`, with :math:`v_b \le 0` its speed back now
    (``down``: back is toward the lower limit; ``m`` is :math:`(M^{-1})_{ii}` per row).
    """
    room = np.maximum(recovery.speed[dof] - np.where(down, -v, v), 0.0)
    jerk = JERK_SHARE * recovery.rate[dof] * m
    return np.sqrt(2.0 * np.where(room > 0.0, jerk * room, 0.0))


class OwnFirst(NamedTuple):
    """What :func:`own_first` decides."""

    #: The torque [N·m] with the joints it fixes at their bound.
    tau: Array
    #: Which DoFs it fixes, ``(nv,)``.
    fixed: NDArray[np.bool_]
    #: The rows, those it gives up on reweighted.
    rows: Rows


def own_first(
    rows: Rows,
    vn: Array,
    minv: Array,
    tau: Array,
    lower: Array,
    upper: Array,
    control_dt: float,
    recovery: Recovery | None = None,
) -> OwnFirst:
    r"""Each limited joint first does what it can for its own position row, and each joint
    already past its velocity limit for its velocity row. Such a row that its own DoF cannot meet
    this step even at the bound of the box ``[lower, upper]`` (its next-step speed ``vn`` under
    ``tau`` moved by :math:`(M^{-1})_{ii}\,\Delta t` times the torque left to that bound, the
    other torques held; a rate limit's box is narrow) fixes that DoF's torque at that bound, and
    keeps only ``UNREACHABLE_SHARE`` of its weight: the filter then does not buy the speed that
    joint lacks with the other joints' torques through the inertia coupling, at the price of
    their own rows. The velocity rows of joints below their limit (``vn`` within the row's
    ``unit``, the velocity limit) stay with the filter: where the inertia couples two joints
    strongly (two aligned continuous joints, a near-singular :math:`M`), fixing each at a bound
    of its own pumps their common motion. A velocity row whose bounds cross (the governor
    forbidding the deceleration the decay asks for) fixes the joint at the bound that brakes it.

    With ``recovery``, a recovering joint (a row in :attr:`Rows.recovering`) pushes no further
    than the torque at which, the other torques as applied now, its acceleration back is
    ``GATHER_HEADROOM`` times its gather rate (within the box) once it moves back, and while it
    still moves out the larger acceleration it can take back in time (:func:`_turning`): behind
    a narrow box, a joint pushed to the bound of the box until its speed meets the row has
    gathered an acceleration its torque then takes as long to ramp down, and in a light
    configuration (a small :math:`M_{ii}`) it overshoots by many times its velocity limit; held
    to the gather rate while it still moves out, a heavy joint is slow to turn and goes far out.
    """
    dof = rows.dof
    m = np.diag(minv)[dof]
    gain = m * control_dt
    # the position rows, and the velocity rows of joints past their limit
    first = (np.arange(dof.size) < rows.positions) | (np.abs(vn) > rows.unit)
    down = first & (rows.hi < vn + gain * (lower - tau)[dof])
    up = first & (rows.lo > vn + gain * (upper - tau)[dof])
    # a row whose bounds cross (a governor that forbids the deceleration its decay asks for)
    # brakes the joint: toward zero speed
    both = down & up
    down, up = down & ~(both & (vn < 0.0)), up & ~(both & (vn >= 0.0))
    push = np.where(down, lower[dof], upper[dof])
    if recovery is not None and rows.recovering is not None:
        vd = recovery.v[dof]
        back = (down & (vd < 0.0)) | (up & (vd > 0.0))
        capped = rows.recovering & (down | up)
        if capped.any():
            gathered = GATHER_HEADROOM * recovery.gather[dof]
            want = np.where(back, gathered, np.maximum(gathered, _turning(recovery, dof, m, down, vd)))
            want = np.where(down, -want, want)
            cap = recovery.held[dof] + (want - recovery.a_held[dof]) / m
            push = np.where(capped, np.clip(cap, lower[dof], upper[dof]), push)
    target, fixed = tau.copy(), np.zeros(tau.size, dtype=bool)
    for k in np.flatnonzero(down | up)[::-1]:  # the first row of a DoF decides
        i = dof[k]
        target[i] = push[k]
        fixed[i] = True
    weight = np.where(down | up, rows.weight * UNREACHABLE_SHARE, rows.weight)
    return OwnFirst(target, fixed, Rows(dof, rows.lo, rows.hi, weight, rows.unit, rows.positions, rows.recovering))


def filter_torque(
    v: Array,
    tau: Array,
    a: Array,
    rows: Rows,
    minv: Array,
    scale: Array,
    lower: Array,
    upper: Array,
    control_dt: float,
    own: bool = False,
    recovery: Recovery | None = None,
    lookahead: Lookahead | None = None,
) -> Filtered:
    r"""The torque nearest to ``tau`` within the box ``[lower, upper]`` [N·m] (the effort limits,
    and a rate limit's reach from the last torque) whose next-step speeds
    :math:`v + \ddot q\,\Delta t` stay inside ``rows``; ``a`` is the acceleration under ``tau``
    and changes by :math:`M^{-1}\Delta\tau`. Torques are measured in units of ``scale`` (the
    effort limits, 1 where a DoF has none). With ``own``, each joint first does what it can for
    its own rows (:func:`own_first`, with ``recovery``) and the rest is solved over the other
    torques. With a ``lookahead`` whose rows apply, the problem also decides the torque the ramp
    after this period heads for, and keeps the state at its horizon within the rows of
    :func:`~jointshield.shield.lookahead.lookahead_rows` (:func:`_ramped`). A row whose bounds
    cross is held at their midpoint, and that problem is solved without the lookahead.
    """
    r = rows.dof.size
    dof, unit = rows.dof, rows.unit
    tau0 = np.minimum(np.maximum(tau, lower), upper)
    a0 = a + minv @ (tau0 - tau)
    free = np.arange(v.size)
    if own:
        first = own_first(rows, v[dof] + a0[dof] * control_dt, minv, tau0, lower, upper, control_dt, recovery)
        a0 = a0 + minv @ (first.tau - tau0)
        tau0, rows, free = first.tau, first.rows, np.flatnonzero(~first.fixed)
    vn = v[dof] + a0[dof] * control_dt
    n, sc = free.size, scale[free]
    A = np.zeros((r, n + r))
    A[:, :n] = (control_dt / unit)[:, None] * minv[np.ix_(dof, free)] * sc
    A[:, n:] = -np.eye(r)
    H = np.ones(n + r)
    H[n:] = rows.weight
    crossed = rows.lo > rows.hi
    mid = 0.5 * (rows.lo + rows.hi)
    bu = np.concatenate([(upper - tau0)[free] / sc, (np.where(crossed, mid, rows.hi) - vn) / unit])
    bl = np.concatenate([(lower - tau0)[free] / sc, (np.where(crossed, mid, rows.lo) - vn) / unit])
    solver: Literal["daqp", "daqp-without-lookahead", "bvls"] = "daqp"
    if lookahead is None or crossed.any():  # with the lookahead there, xarm7 soak seed 100213 crossed
        x = _daqp(H, A, bu, bl)
    else:
        x, short = _ramped(lookahead, v, a0, tau0, minv, scale, free, control_dt, A, H, bu, bl)
        solver = "daqp-without-lookahead" if short else "daqp"
    if x is None:
        x = soft_rows_least_squares(A[:, :n], rows.weight, bl, bu)
        solver = "bvls"
    dtau = np.zeros(v.size)
    dtau[free] = sc * np.asarray(x[:n], dtype=float)
    return Filtered(tau0 + dtau, a0 + minv @ dtau, solver)


def _ramped(
    la: Lookahead,
    v: Array,
    a0: Array,
    tau0: Array,
    minv: Array,
    scale: Array,
    free: NDArray[np.intp],
    control_dt: float,
    A: Array,
    H: Array,
    bu: Array,
    bl: Array,
) -> tuple[Array | None, bool]:
    r"""The filter's problem (``A``, ``H``, ``bu``, ``bl`` over this period's free torques and one
    slack per row) with the lookahead: the torque :math:`\tau_2` the ramp heads for, per effort
    limit within the effort limits and :math:`R\,(T - \Delta t)` of this period's torque, at
    ``RAMP_END_WEIGHT`` of the cost of this period's change, and the rows at the horizon with
    their slacks at ``POSITION_WEIGHT``. Where the solution (without rows, the ramp held at it)
    takes a joint without rows past ``BRAKING_WATCH`` (:func:`lookahead_reach`), the problem is
    solved again with that joint's rows too, ``LOOKAHEAD_PASSES`` problems at most. Returns the
    last solution's torques; where DAQP stops short on the first problem with rows, the
    solution of the problem without them; ``None`` where DAQP stops short on that. The flag says
    whether DAQP stopped short on a problem with rows.
    """
    nv, n = v.size, free.size
    watched = np.zeros(nv, dtype=bool)
    # every active DoF's rows at the candidate, once: each pass keeps those it calls for
    every = lookahead_rows(la, v, a0, minv, free, scale, control_dt, np.ones(nv, dtype=bool))
    x: Array | None = None
    short = False
    for _ in range(LOOKAHEAD_PASSES):
        extra = None if every is None else every.only(every.near | watched[every.dof])
        y = (
            _daqp(H, A, bu, bl)
            if extra is None
            else _with_rows(la, extra, tau0, scale, free, control_dt, (A, H, bu, bl))
        )
        if y is None:
            short = extra is not None
            if x is None and extra is not None:  # the problem with rows stopped short: without them
                x = _daqp(H, A, bu, bl)
            break
        x = y
        dtau = np.zeros(nv)
        dtau[free] = scale[free] * y[:n]
        end = dtau if extra is None else scale * y[n : n + nv]
        if extra is not None:
            watched[extra.dof] = True
        reach = lookahead_reach(la, v, a0 + minv @ dtau, a0 + minv @ end, control_dt)
        if not (reach & ~watched).any():
            break
        watched |= reach
    return (None if x is None else x[:n]), short


def _daqp(H: Array, A: Array, bu: Array, bl: Array) -> Array | None:
    r"""DAQP's solution of :math:`\min \sum_k H_k x_k^2` within ``bl ≤ x ≤ bu`` (the first
    entries) and ``bl ≤ A x ≤ bu`` (the rest), or ``None`` where it stops short.
    """
    x, _, flag, _ = daqp.solve(
        np.diag(H), np.zeros(H.size), A, bu, bl, np.zeros(bu.size, dtype=np.int32), primal_tol=1e-10
    )
    if flag != 1 or not np.all(np.isfinite(x)):
        return None
    return np.asarray(x, dtype=float)


def _with_rows(
    la: Lookahead,
    extra: LookaheadRows,
    tau0: Array,
    scale: Array,
    free: NDArray[np.intp],
    control_dt: float,
    problem: tuple[Array, Array, Array, Array],
) -> Array | None:
    """The filter's ``problem`` (``A``, ``H``, ``bu``, ``bl``) with the ramp's end and the
    lookahead rows ``extra``: its solution (this period's free torques, the ramp's end, the
    slacks) or ``None`` where DAQP stops short.
    """
    A, H, bu, bl = problem
    nv, n, r = scale.size, free.size, A.shape[0]
    r2 = extra.bound.size
    z = n + nv  # this period's free torques, then the ramp's end
    big = np.zeros((nv + r + r2, z + r + r2))
    big[np.arange(nv), n + np.arange(nv)] = scale  # the ramp: τ₂ − τ₁ [N·m]
    big[free, np.arange(n)] = -scale[free]
    big[nv : nv + r, :n] = A[:, :n]
    big[nv : nv + r, z : z + r] = A[:, n:]
    big[nv + r :, :z] = extra.A / extra.unit[:, None]
    big[nv + r :, z + r :] = -np.eye(r2)
    reach = np.minimum(la.rate * (la.horizon - control_dt), 1e30)
    weight = np.concatenate([H[:n], np.full(nv, RAMP_END_WEIGHT), H[n:], np.full(r2, POSITION_WEIGHT)])
    upper = np.concatenate([bu[:n], (la.upper - tau0) / scale, reach, bu[n:], extra.bound / extra.unit])
    lower = np.concatenate([bl[:n], (la.lower - tau0) / scale, -reach, bl[n:], np.full(r2, -1e30)])
    return _daqp(weight, big, upper, lower)
