r"""Braking with a rate-limited torque: the torque is part of the state.

A joint whose torque can change only at a rate :math:`R` [N·m/s] cannot brake at once: its
acceleration can fall at most at a jerk :math:`J \approx R / M_{ii}` [rad/s³]. Take a joint at
speed :math:`v` and acceleration :math:`a` toward its limit, both signed toward it, and the
brake that lowers the acceleration at :math:`J` until it reaches the braking deceleration
:math:`-A`, then holds it:

.. math::

    a(t) = \max(a - J t,\ -A), \qquad
    v(t) = v + a t - \tfrac12 J t^2 \quad (t \le t_1 = (a + A)/J).

The distance it covers before it stops, :func:`stopping_distance`, is

.. math::

    S(v, a) = \begin{cases}
        x(t_+) & 0 < t_+ \le t_1 \ \text{(it stops during the ramp)},\\
        x(t_1) + \dfrac{v_1^2}{2A} & t_+ > t_1,\\
        0 & \text{it never ends up further toward the limit},
    \end{cases}

with :math:`x(t) = v t + \tfrac12 a t^2 - \tfrac16 J t^3`, :math:`t_+ = (a + \sqrt{a^2 + 2Jv})/J`
the time the ramp would stop it, and :math:`v_1 = v + (a^2 - A^2)/(2J)` its speed when the
ramp ends; :math:`S = v^2/(2A)` when :math:`a \le -A` already. Its gradient is

.. math::

    \partial_v S = t_1 + v_1/A,\quad \partial_a S = \tfrac12 t_1^2 + \frac{v_1}{J}\Big(1 + \frac{a}{A}\Big)
    \quad\text{(full ramp)},\qquad
    \partial_v S = t_+,\quad \partial_a S = \tfrac12 t_+^2 \quad\text{(stop in the ramp)},

continuous where the cases meet. As :math:`J \to \infty`, :math:`S \to v^2/(2A)`, the braking
distance of an unlimited torque.

The shield keeps :math:`S(v', a') + v'\Delta t \le d` at the next step (:math:`d` the distance
to the held limit), linearised in the next-step speed :math:`v' = v + a'\Delta t`
(:func:`braking_speed_bound`); and a speed below its limit :math:`\bar v` only where the ramp
can still stop the acceleration before it passes it: :math:`v' + \max(a', 0)^2/(2J) \le \bar v`
(:func:`governed_speed_bound`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["braking_speed_bound", "governed_speed_bound", "stopping_distance"]


def stopping_distance(v: Array, a: Array, A: Array, J: Array) -> tuple[Array, Array, Array]:
    r"""``(S, ∂S/∂v, ∂S/∂a)``: the distance [rad] a joint at speed ``v`` [rad/s] and
    acceleration ``a`` [rad/s²] toward its limit covers before the rate-limited brake stops it
    (deceleration ``A`` [rad/s²], jerk ``J`` [rad/s³]), and its gradient. Elementwise.
    """
    v, a = np.asarray(v, dtype=float), np.asarray(a, dtype=float)
    if not np.isfinite(J).all():  # an unlimited rate brakes at -A at once
        unlimited = ~np.isfinite(J)
        J = np.where(unlimited, 1.0, J)
        s, ds_v, ds_a = stopping_distance(v, a, A, J)
        v_out = np.maximum(v, 0.0)
        return (
            np.where(unlimited, v_out * v_out / (2.0 * A), s),
            np.where(unlimited, v_out / A, ds_v),
            np.where(unlimited, 0.0, ds_a),
        )
    t1 = np.maximum((a + A) / J, 0.0)
    disc = a * a + 2.0 * J * v
    tp = np.where(disc >= 0.0, (a + np.sqrt(np.maximum(disc, 0.0))) / J, -np.inf)
    half_a = 0.5 * a
    v1 = v + a * t1 - 0.5 * J * t1 * t1
    x1 = t1 * (v + t1 * (half_a - J * t1 / 6.0))
    tps = np.maximum(tp, 0.0)
    xp = tps * (v + tps * (half_a - J * tps / 6.0))
    ramp = tp > t1  # still moving when the ramp ends
    v1_out = np.maximum(v1, 0.0)
    s = np.where(ramp, x1 + v1_out**2 / (2.0 * A), xp)
    ds_v = np.where(ramp, t1 + v1_out / A, tps)
    ds_a = np.where(ramp, 0.5 * t1 * t1 + v1_out / J * np.maximum(1.0 + a / A, 0.0), 0.5 * tps * tps)
    # the joint never ends up further toward the limit than it is now: nothing to stop
    still = (tp <= 0.0) | (s <= 0.0)
    return np.where(still, 0.0, s), np.where(still, 0.0, ds_v), np.where(still, 0.0, ds_a)


def braking_speed_bound(v_next: Array, a_next: Array, d: Array, A: Array, J: Array, dt: float) -> Array:
    r"""The largest next-step speed toward the limit [rad/s] that keeps
    :math:`S(v', a') + v'\Delta t \le d`, linearised at the candidate ``(v_next, a_next)``; with
    :math:`a' = (v' - v)/\Delta t` the constraint's slope in :math:`v'` is
    :math:`\partial_v S + \partial_a S/\Delta t + \Delta t`.
    """
    s, ds_v, ds_a = stopping_distance(v_next, a_next, A, J)
    slope = ds_v + ds_a / dt + dt
    return v_next + (d - s - v_next * dt) / slope


def governed_speed_bound(v: Array, vmax: Array, J: Array, dt: float) -> Array:
    r"""The largest next-step speed [rad/s] with :math:`v' + \max(a', 0)^2/(2J) \le \bar v`,
    :math:`a' = (v' - v)/\Delta t`: :math:`v + \Delta t\,J(\sqrt{\Delta t^2 + 2(\bar v - v)/J} - \Delta t)`
    for :math:`v \le \bar v`; ``inf`` for a speed already above it (the caller decays it).
    """
    room = np.maximum(vmax - v, 0.0)
    with np.errstate(invalid="ignore"):
        step = J * (np.sqrt(dt * dt + 2.0 * room / J) - dt)
    step = np.where(np.isfinite(J), step, room / dt)
    return np.where(v <= vmax, v + dt * step, np.inf)
