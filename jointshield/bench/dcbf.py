r"""A discrete-time braking control barrier function as a torque filter (the ``dcbf_qp`` method).

Per limited joint :math:`i` with limits :math:`l < q < u`, braking deceleration :math:`a_b`
[rad/s²] and control period :math:`\Delta t` [s], the barriers are the distances to the limits
less the distance needed to stop,

.. math::

    h_u(q, v) = u - q - \frac{\max(v, 0)^2}{2 a_b},\qquad
    h_l(q, v) = q - l - \frac{\min(v, 0)^2}{2 a_b},

enforced on the state one control period ahead under zero-order hold, with the joint
acceleration :math:`a = M(q)^{-1}(\tau - n(q, v))` (:math:`n`: Coriolis, centrifugal and gravity) held over the period,
:math:`q^+ = q + v\Delta t + \tfrac12 a \Delta t^2`, :math:`v^+ = v + a \Delta t`:

.. math::

    h(q^+, v^+) \ge (1 - \gamma)\, h(q, v),\qquad \gamma = \min(1, \alpha \Delta t).

:math:`h(q^+, v^+)` decreases in :math:`a`, so each condition is one exact bound on
:math:`a_i` (:func:`acceleration_bounds`, closed form), linear in :math:`\tau`. The velocity
limits are barriers too, :math:`v_{max} \mp v^+ \ge (1 - \gamma)(v_{max} \mp v)`
(:func:`velocity_bounds`): without them dynamic coupling drove panda's joints to up to 4.5
times their velocity limits in the PD-past-limits run, where the fixed per-joint :math:`a_b` no longer
stops them. The QP

.. math::

    \min_\tau \sum_i \Big(\frac{\tau_i - \tau_{nom,i}}{\tau_{max,i}}\Big)^2
    \quad\text{s.t.}\quad a_{min} \le M^{-1}(\tau - n) \le a_{max},\ |\tau| \le \tau_{max}

is solved with the effort bounds and the barrier rows hard (``daqp`` through ``qpsolvers``).
Only when it is infeasible (the effort cannot satisfy the barriers) is it solved again with a
slack per barrier row of weight :math:`10^6`; the effort bounds stay hard. Tuning:
:math:`a_b` is the benchmark shield's braking deceleration (as for ``cbf_qp`` and ``tsid``),
:math:`\alpha = 50` 1/s (``gamma = 0.05`` at 1 kHz, ``0.2`` at 250 Hz), picked from
20, 50, 200 and 1000 1/s on panda and ur5 (docs/benchmark.md): the largest that held every
rollout of that sweep at 1 kHz; 20 held them too but strayed from the nominal torque up to 13 % of
the effort outside the shield's bands.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..errors import ConfigurationError
from ..inertia import inverse_mass_matrix
from ..robot import Robot
from ..shield import Shield

Array = NDArray[np.float64]

__all__ = ["DCBF_RATE", "DiscreteCBFFilter", "acceleration_bounds", "braking_barriers", "velocity_bounds"]

#: Default decay rate :math:`\alpha` [1/s] of the discrete barrier condition.
DCBF_RATE = 50.0
#: Weight of a barrier row's slack, used only when the hard QP is infeasible.
SLACK_WEIGHT = 1e6


def braking_barriers(q: Array, v: Array, lower: Array, upper: Array, a_brake: Array) -> tuple[Array, Array]:
    """The braking barriers ``(h_lower, h_upper)`` [rad] of joints at ``q``, ``v`` (see the module docstring)."""
    h_up = upper - q - np.maximum(v, 0.0) ** 2 / (2.0 * a_brake)
    h_lo = q - lower - np.minimum(v, 0.0) ** 2 / (2.0 * a_brake)
    return h_lo, h_up


def _upper_bound(dist: Array, v: Array, a_brake: Array, dt: float, keep: Array) -> Array:
    """The largest acceleration with ``dist - (q+ - q) - max(v+, 0)² / (2 a_b) >= keep``."""
    # with w = v+ = v + a dt, q+ - q = (v + w) dt / 2: the condition decreases in w
    d = dist - 0.5 * v * dt - keep
    root = a_brake * (-0.5 * dt + np.sqrt(0.25 * dt * dt + 2.0 * np.maximum(d, 0.0) / a_brake))
    w = np.where(d >= 0.0, root, 2.0 * (dist - keep) / dt - v)
    return (w - v) / dt


def acceleration_bounds(
    q: Array, v: Array, lower: Array, upper: Array, a_brake: Array, dt: float, gamma: float | Array
) -> tuple[Array, Array]:
    r"""The exact acceleration interval ``(a_min, a_max)`` [rad/s²] of the discrete barrier conditions.

    :math:`a \le a_{max}` if and only if :math:`h_u(q^+, v^+) \ge (1 - \gamma) h_u(q, v)`, and
    :math:`a \ge a_{min}` if and only if the same holds for :math:`h_l`, with :math:`q^+, v^+`
    one period ``dt`` [s] of constant acceleration ahead. All arrays are per joint.
    """
    h_lo, h_up = braking_barriers(q, v, lower, upper, a_brake)
    g = np.asarray(gamma, dtype=float)
    a_max = _upper_bound(upper - q, v, a_brake, dt, (1.0 - g) * h_up)
    a_min = -_upper_bound(q - lower, -v, a_brake, dt, (1.0 - g) * h_lo)
    return a_min, a_max


def velocity_bounds(v: Array, v_max: Array, dt: float, gamma: float | Array) -> tuple[Array, Array]:
    r"""The acceleration interval ``(a_min, a_max)`` [rad/s²] of the velocity barriers
    :math:`v_{max} \mp v \ge 0` in discrete time: :math:`v_{max} - v^+ \ge (1 - \gamma)(v_{max} - v)`
    and :math:`v_{max} + v^+ \ge (1 - \gamma)(v_{max} + v)` with :math:`v^+ = v + a\,\Delta t`.
    Unbounded where ``v_max`` is infinite.
    """
    g = np.asarray(gamma, dtype=float)
    with np.errstate(invalid="ignore"):
        a_max = np.where(np.isfinite(v_max), g * (v_max - v) / dt, np.inf)
        a_min = np.where(np.isfinite(v_max), -g * (v_max + v) / dt, -np.inf)
    return a_min, a_max


class DiscreteCBFFilter:
    r"""Discrete-time braking-CBF torque filter on every limited joint, ``(q, v, tau_nom) -> tau``.

    Parameters
    ----------
    robot:
        The robot.
    control_dt:
        Control period :math:`\Delta t` [s] of the zero-order hold.
    rate:
        Decay rate :math:`\alpha` [1/s]: :math:`\gamma = \min(1, \alpha\,\Delta t)`.
    a_brake:
        Braking deceleration [rad/s²] ``(nv,)`` or scalar; default the benchmark shield's.

    Attributes
    ----------
    relaxed:
        Control periods in which the hard QP was infeasible and the barrier rows were relaxed.
    failures:
        Control periods in which no QP could be solved (the effort-clipped nominal was sent).

    Raises
    ------
    ConfigurationError
        When ``qpsolvers`` or ``daqp`` is not installed (``pip install jointshield[bench]``),
        or a parameter is not positive.
    """

    def __init__(
        self, robot: Robot, control_dt: float, rate: float = DCBF_RATE, a_brake: float | Array | None = None
    ) -> None:
        if importlib.util.find_spec("qpsolvers") is None or importlib.util.find_spec("daqp") is None:
            raise ConfigurationError("the discrete CBF-QP needs qpsolvers and daqp: pip install 'jointshield[bench]'")
        if not (control_dt > 0.0 and rate > 0.0):
            raise ConfigurationError(f"control_dt and rate must be > 0; got {control_dt!r} [s] and {rate!r} [1/s]")
        import qpsolvers

        self._solve_qp = qpsolvers.solve_qp
        self.robot = robot
        self.dt = float(control_dt)
        self.gamma = min(1.0, rate * self.dt)
        self._model, self._data = robot.model, robot.model.createData()
        lim = np.flatnonzero(robot.limited)
        self._lim, self._iq = lim, robot.q_index[lim]
        self._lo, self._up = robot.lower[lim], robot.upper[lim]
        if a_brake is None:
            ab = Shield(robot, control_dt=control_dt).parameters.brake_acceleration[lim]
        else:
            ab = np.broadcast_to(np.asarray(a_brake, dtype=float), (robot.nv,))[lim]
        if not np.all(ab > 0.0):
            raise ConfigurationError(f"a_brake must be > 0 [rad/s²] on every limited joint; got {ab}")
        self.a_brake = np.array(ab, dtype=float)
        self.v_max = robot.speed_limit(np.inf)[lim]
        self._eff = np.asarray(robot.effort_limit, dtype=float)
        self.relaxed = 0
        self.failures = 0

    def bounds(self, q: Array, v: Array) -> tuple[Array, Array]:
        """The acceleration interval [rad/s²] of the limited joints at ``q``, ``v``: the position
        barriers' (:func:`acceleration_bounds`) and the velocity barriers'.
        """
        qi, vi = q[self._iq], v[self._lim]
        a_min, a_max = acceleration_bounds(qi, vi, self._lo, self._up, self.a_brake, self.dt, self.gamma)
        a_min_v, a_max_v = velocity_bounds(vi, self.v_max, self.dt, self.gamma)
        return np.maximum(a_min, a_min_v), np.minimum(a_max, a_max_v)

    def __call__(self, q: Array, v: Array, tau: Array) -> Array:
        n = self.robot.nv
        minv = inverse_mass_matrix(self._model, self._data, q)
        nle = np.array(pin.nonLinearEffects(self._model, self._data, q, v))
        rows = minv[self._lim] * self._eff  # a_lim = rows @ x - minv[lim] @ nle, x = tau / effort
        drift = minv[self._lim] @ nle
        a_min, a_max = self.bounds(q, v)
        G = np.vstack([rows, -rows])
        h = np.concatenate([a_max + drift, -(a_min + drift)])
        keep = np.isfinite(h)
        scale = np.linalg.norm(G[keep], axis=1)
        G, h = G[keep] / scale[:, None], h[keep] / scale
        xn = np.clip(tau / self._eff, -1.0, 1.0)
        ones = np.ones(n)
        x = self._solve_qp(np.eye(n), -xn, G, h, lb=-ones, ub=ones, solver="daqp")
        if x is None or not np.all(np.isfinite(x)):
            self.relaxed += 1
            m = G.shape[0]
            P = np.diag(np.concatenate([ones, np.full(m, SLACK_WEIGHT)]))
            Gs = np.hstack([G, -np.eye(m)])
            lb = np.concatenate([-ones, np.zeros(m)])
            ub = np.concatenate([ones, np.full(m, 1e9)])
            x = self._solve_qp(P, np.concatenate([-xn, np.zeros(m)]), Gs, h, lb=lb, ub=ub, solver="daqp")
            if x is None or not np.all(np.isfinite(x)):
                self.failures += 1
                return xn * self._eff
        return np.clip(np.asarray(x[:n], dtype=float), -1.0, 1.0) * self._eff
