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
of ``d``. Rows on the speeds at :math:`T` as well, :math:`|v_T| \le v_{max}`, held more rollouts of
the soak but took xarm7 to 1.27 and 1.33 × :math:`v_{max}` on its ±20 % plants in the rate bench
(1.001 and 1.09 without them); they are not used.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .braking import stopping_distance
from .parameters import BRAKING_WATCH

Array = NDArray[np.float64]

__all__ = ["Lookahead", "LookaheadRows", "lookahead_rows", "ramp_weights"]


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


def ramp_weights(control_dt: float, horizon: float) -> tuple[float, float, float, float]:
    r"""``(c₁, c₂, e₁, e₂)``: the displacement at the horizon is :math:`v T + c_1 a_1 + c_2 a_2`
    and the speed :math:`v + e_1 a_1 + e_2 a_2` for an acceleration :math:`a_1` over the period
    and then linear in time to :math:`a_2` at :math:`T` = ``horizon``.
    """
    dt, s = control_dt, horizon - control_dt
    return 0.5 * dt * dt + dt * s + s * s / 3.0, s * s / 6.0, dt + 0.5 * s, 0.5 * s


def lookahead_rows(
    la: Lookahead, v: Array, a0: Array, minv: Array, free: NDArray[np.intp], scale: Array, control_dt: float
) -> LookaheadRows | None:
    """The lookahead's rows at the candidate, whose acceleration is ``a0``; ``free`` are the
    DoFs whose torque this period the filter decides, ``scale`` the effort limits (1 where
    none). ``None`` where no row applies.
    """
    c1, c2, e1, e2 = ramp_weights(control_dt, la.horizon)
    T = la.horizon
    af = np.zeros(v.size) if la.free is None else la.free
    plants = (1.0,) if not la.inertia_error or la.free is None else (1.0 - la.inertia_error, 1.0 + la.inertia_error)
    act, sg = la.limited[la.active], la.sign[la.active]
    blocks: list[tuple[Array, Array, Array, NDArray[np.intp], Array]] = []
    for h in plants:
        a = af + (a0 - af) / h  # the plant's acceleration at the candidate
        xt, vt = sg * (v[act] * T + (c1 + c2) * a[act]), sg * (v[act] + (e1 + e2) * a[act])
        s, s_v, s_a = stopping_distance(vt, sg * a[act], la.deceleration[la.active], la.jerk[la.active])
        d = la.distance[la.active]
        k = np.flatnonzero(xt + s > BRAKING_WATCH * d)
        if k.size:
            g = (minv[act[k]] / h) * sg[k, None]
            g1, g2 = (c1 + s_v[k] * e1)[:, None] * g, (c2 + s_v[k] * e2 + s_a[k])[:, None] * g
            unit = la.unit[la.active][k] * T
            rows = np.hstack([g1[:, free] * scale[free], g2 * scale])
            blocks.append((rows, d[k] - xt[k] - s[k], unit, act[k], np.full(k.size, h)))
    if not blocks:
        return None
    return LookaheadRows(*(np.concatenate(parts) for parts in zip(*blocks, strict=True)))
