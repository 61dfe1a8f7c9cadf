r"""The lookahead: rows on the state a horizon ahead, under a torque ramp the rate allows.

Behind a rate limit a torque change allowed now is small, but the same change kept up by the
other joints for the next hundred milliseconds can take a joint past the point its own brake
stops it in time: through :math:`M^{-1}` a neighbour's brake can lift it toward its limit faster
than its own torque takes that back (docs/hardening.md section 8). The one-step rows see only
the next period. So the filter also decides where the torque is headed: a second torque
:math:`\tau_2`, reached from this period's :math:`\tau_1` by a ramp that ends at the horizon
:math:`T`, :math:`|\tau_2 - \tau_1| \le R\,(T - \Delta t)`, within the effort limits; and rows keep
the state at :math:`T` within the rate-limited brake's reach. :math:`T` is the longest time the
rate takes to reverse full effort, :math:`2\tau_{max}/R`
(:func:`~jointshield.shield.parameters.reversal_time`; 174 ms on a Franka).

With :math:`M^{-1}` and the free acceleration :math:`a_f` held at this period's values, the
acceleration under a torque is :math:`a(\tau) = a_f + M^{-1}\tau` (on a plant :math:`h` times the
model, :math:`a_f + M^{-1}\tau/h`): :math:`a_1` over the period, then linear in time to :math:`a_2`
at :math:`T`. With :math:`s = T - \Delta t` (:func:`ramp_weights`):

.. math::

    x_T = v T + c_1 a_1 + c_2 a_2, \qquad v_T = v + e_1 a_1 + e_2 a_2, \qquad a_T = a_2,

    c_1 = \tfrac12\Delta t^2 + \Delta t\, s + \tfrac13 s^2, \quad c_2 = \tfrac16 s^2, \quad
    e_1 = \Delta t + \tfrac12 s, \quad e_2 = \tfrac12 s.

The rows, linearised at :math:`\tau_1 = \tau_2` = the candidate torque, on every plant within the
``inertia_error``: each limited joint that is not recovering keeps, toward its near limit,
:math:`x_T + S(v_T, a_T) \le d` (:func:`~jointshield.shield.braking.stopping_distance`, ``d`` the
distance to the held limit now) where the candidate takes :math:`x_T + S` past ``BRAKING_WATCH``
of ``d``, or where the filter's solution does (:func:`lookahead_reach`): the torques it chooses
for the other joints' rows can take toward its limit a joint the candidate leaves room, and the
filter then solves again with that joint's rows, up to ``LOOKAHEAD_PASSES`` problems in all.
Linearised at the solution instead, the rows held as many of the soak's rollouts but let xarm7's
shoulder reach 1.14 × :math:`v_{max}` on its 20 % lighter plant in the rate bench (1.001 at the
candidate).

:math:`M^{-1}` frozen at this configuration overstates what a torque change along the ramp does
where the configuration is light: the arm moves over the horizon. In the rows the ramp's change
:math:`\tau_2 - \tau_1` counts for the share ``trust`` of what the frozen :math:`M^{-1}` says,
:math:`\min(1, 1/(M_{ii,max} (M^{-1})_{ii}))` on joint ``i``'s rows: what its own torque does in
the heaviest configuration. The torque held over the horizon counts in full. Without it, on xarm7
(soak seed 103392) the filter kept raising a joint's torque toward its limit for its neighbours'
rows, counting on a ramp back through an :math:`(M^{-1})_{ii}` of 22 that had fallen to 4 by the
time the ramp ran. Rows on the speeds at :math:`T` as well, :math:`|v_T| \le v_{max}`, held more rollouts of
the soak but took xarm7 to 1.27 and 1.33 × :math:`v_{max}` on its ±20 % plants in the rate bench
(1.001 and 1.09 without them, before the share above); they are not used.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .braking import stopping_distance
from .parameters import BRAKING_WATCH

Array = NDArray[np.float64]

__all__ = ["Lookahead", "LookaheadRows", "lookahead_reach", "lookahead_rows", "ramp_weights"]


class Lookahead(NamedTuple):
    """What the lookahead needs at one step: per limited DoF ``(n_limited,)`` arrays, per DoF
    ``(nv,)`` where marked.
    """

    #: The ``(nv,)`` indices of the limited DoFs.
    limited: NDArray[np.intp]
    #: +1 where the near limit is the upper one, −1 where it is the lower one.
    sign: Array
    #: Distance left to the held limit ahead [rad].
    distance: Array
    #: The rate-limited brake's deceleration [rad/s²] and the jerk its rows count on [rad/s³].
    deceleration: Array
    jerk: Array
    #: Which limited DoFs get position rows (not recovering).
    active: NDArray[np.bool_]
    #: The speed [rad/s] a position row's slack is measured in, per horizon.
    unit: Array
    #: ``(nv,)`` the model's free acceleration [rad/s²], ``None`` without an inertia error.
    free: Array | None
    #: The inertia error the rows hold against.
    inertia_error: float
    #: ``(nv,)`` the torque rates [N·m/s] and the effort box [N·m].
    rate: Array
    lower: Array
    upper: Array
    #: The horizon :math:`T` [s].
    horizon: float
    #: The share of what this configuration's :math:`M^{-1}` says a torque change along the ramp
    #: does to a limited DoF that its rows count on, :math:`\min(1, 1/(M_{ii,max} (M^{-1})_{ii}))`.
    trust: Array


class LookaheadRows(NamedTuple):
    """The lookahead's rows ``A z ≤ bound`` in ``z = ((τ₁ − τ₀)[free], τ₂ − τ₀)`` per effort
    limit, each row measured in its ``unit`` [rad or rad/s].
    """

    A: Array
    bound: Array
    unit: Array
    #: The DoF each row is about, and the plant (a multiple of the model's masses) it holds on.
    dof: NDArray[np.intp]
    plant: Array
    #: Where the candidate itself takes the row's DoF past ``BRAKING_WATCH`` on that plant.
    near: NDArray[np.bool_]

    def only(self, keep: NDArray[np.bool_]) -> LookaheadRows | None:
        """The rows where ``keep`` (per row), in their order; ``None`` where none is kept."""
        if not keep.any():
            return None
        return LookaheadRows(
            self.A[keep], self.bound[keep], self.unit[keep], self.dof[keep], self.plant[keep], self.near[keep]
        )


def ramp_weights(control_dt: float, horizon: float) -> tuple[float, float, float, float]:
    r"""``(c₁, c₂, e₁, e₂)``: the displacement at the horizon is :math:`v T + c_1 a_1 + c_2 a_2`
    and the speed :math:`v + e_1 a_1 + e_2 a_2` for an acceleration :math:`a_1` over the period
    and then linear in time to :math:`a_2` at :math:`T` = ``horizon``.
    """
    dt, s = control_dt, horizon - control_dt
    return 0.5 * dt * dt + dt * s + s * s / 3.0, s * s / 6.0, dt + 0.5 * s, 0.5 * s


def _stops(la: Lookahead, v: Array, a1: Array, a2: Array, control_dt: float) -> tuple[Array, Array, Array, Array]:
    """Per active limited DoF, for the plants' accelerations ``a1`` over the period and ``a2`` at
    the horizon (``(p, nv)``, a row per plant): the displacement toward the near limit at the
    horizon plus the stopping distance from there [rad], and that stopping distance's gradient
    in the speed and in the acceleration there (``(p, n_active)`` each), and the distance left
    to the held limit now.
    """
    c1, c2, e1, e2 = ramp_weights(control_dt, la.horizon)
    act, sg = la.limited[la.active], la.sign[la.active]
    xt = sg * (v[act] * la.horizon + c1 * a1[:, act] + c2 * a2[:, act])
    vt = sg * (v[act] + e1 * a1[:, act] + e2 * a2[:, act])
    s, s_v, s_a = stopping_distance(vt, sg * a2[:, act], la.deceleration[la.active], la.jerk[la.active])
    return xt + s, s_v, s_a, la.distance[la.active]


def _plants(la: Lookahead, a: Array) -> tuple[Array, tuple[float, ...]]:
    """The accelerations ``(p, nv)`` of the plants the rows hold on, a row per plant, for the
    model's acceleration ``a``, and those plants (multiples of the model's masses).
    """
    af = np.zeros(a.size) if la.free is None else la.free
    plants = (1.0,) if not la.inertia_error or la.free is None else (1.0 - la.inertia_error, 1.0 + la.inertia_error)
    return af + (a - af)[None, :] / np.array(plants)[:, None], plants


def lookahead_rows(
    la: Lookahead,
    v: Array,
    a0: Array,
    minv: Array,
    free: NDArray[np.intp],
    scale: Array,
    control_dt: float,
    watched: NDArray[np.bool_] | None = None,
) -> LookaheadRows | None:
    """The lookahead's rows at the candidate, whose acceleration is ``a0``; ``free`` are the
    DoFs whose torque this period the filter decides, ``scale`` the effort limits (1 where
    none). A DoF in ``watched`` ``(nv,)`` gets its rows even where the candidate leaves it room
    (:func:`lookahead_reach`). ``None`` where no row applies.
    """
    c1, c2, e1, e2 = ramp_weights(control_dt, la.horizon)
    a, plants = _plants(la, a0)  # the plants' accelerations at the candidate
    act, sg = la.limited[la.active], la.sign[la.active]
    stops, s_vs, s_as, d = _stops(la, v, a, a, control_dt)
    blocks: list[tuple[Array, Array, Array, NDArray[np.intp], Array, NDArray[np.bool_]]] = []
    for p, h in enumerate(plants):
        stop, s_v, s_a = stops[p], s_vs[p], s_as[p]
        near = stop > BRAKING_WATCH * d
        k = np.flatnonzero(near if watched is None else near | watched[act])
        if k.size:
            g = (minv[act[k]] / h) * sg[k, None]
            g1, g2 = (c1 + s_v[k] * e1)[:, None] * g, (c2 + s_v[k] * e2 + s_a[k])[:, None] * g
            kappa = la.trust[la.active][k, None]  # the ramp's change from τ₁ counts for its share
            g1, g2 = g1 + (1.0 - kappa) * g2, kappa * g2
            unit = la.unit[la.active][k] * la.horizon
            rows = np.hstack([g1[:, free] * scale[free], g2 * scale])
            blocks.append((rows, d[k] - stop[k], unit, act[k], np.full(k.size, h), near[k]))
    if not blocks:
        return None
    return LookaheadRows(*(np.concatenate(parts) for parts in zip(*blocks, strict=True)))


def lookahead_reach(la: Lookahead, v: Array, a1: Array, a2: Array, control_dt: float) -> NDArray[np.bool_]:
    """Which DoFs ``(nv,)`` the model's accelerations ``a1`` this period and ``a2`` at the
    ramp's end (a solution of the filter's) take past ``BRAKING_WATCH`` of the distance left,
    on any plant within the inertia error: those get lookahead rows too.
    """
    stop, _, _, d = _stops(la, v, _plants(la, a1)[0], _plants(la, a2)[0], control_dt)
    out = np.zeros(v.size, dtype=bool)
    out[la.limited[la.active][(stop > BRAKING_WATCH * d).any(axis=0)]] = True
    return out
