r"""The methods the benchmark compares, all behind one interface: a nominal controller in,
a filtered controller ``(t, q, v) -> tau`` out, with ``last_nominal`` for the simulator.

- ``unshielded``: the nominal torque as is.
- ``soft_limits``: the ros2_control / PR2 safety-controller formula. With soft limits
  :math:`[s_l, s_u]`, gains :math:`k_p` [1/s] and :math:`k_v` [N·m·s/rad],

  .. math::

      v_{lo} = \operatorname{clip}(-k_p (q - s_l), -v_{max}, v_{max}),\quad
      v_{hi} = \operatorname{clip}(-k_p (q - s_u), -v_{max}, v_{max}),

      \tau \in [\operatorname{clip}(-k_v (v - v_{lo}), \pm\tau_{max}),\
                \operatorname{clip}(-k_v (v - v_{hi}), \pm\tau_{max})].

  Values from the URDF's ``<safety_controller>`` when present, else :data:`SOFT_DEFAULTS`.
- ``cbf_qp``: a continuous-time exponential control barrier function per joint limit (relative degree 2),
  :math:`\ddot h + k_1 \dot h + k_0 h \ge 0` with :math:`h = u - q` and :math:`h = q - l`,
  :math:`\ddot q = M^{-1}(\tau - h(q, v))`, in a QP with the effort bounds, solved by
  ``qpsolvers`` (optional extra ``bench``) with ``daqp``. Slack variables with a large weight
  keep it feasible when the effort cannot satisfy the barrier.
- ``dcbf_qp``: discrete-time braking barriers per joint limit, and velocity barriers, on the next
  control period's state under zero-order hold, effort bounds hard, slack only when infeasible
  (:mod:`jointshield.bench.dcbf`).
- ``tsid``: TSID's ``TaskJointPosVelAccBounds`` (Del Prete's viability bounds) and
  ``TaskActuationBounds`` as priority-0 constraints under a cost tracking the nominal
  acceleration, in TSID's own environment (:mod:`jointshield.bench.tsid_filter`).
- ``cbfpy``: CBFpy's (JAX) CBF-QP with the same barriers and poles as ``cbf_qp``
  (:mod:`jointshield.bench.cbfpy_filter`).
- ``arcsin``: the paper's plain arcsin barrier (``Shield(barrier=Arcsin(), govern_velocity=False)``).
- ``jointshield``: the default :class:`~jointshield.Shield`.

Behind a torque-rate clamp (the ``rate_limited`` scenario) every method runs behind the same
clamp; only ``jointshield`` is told of it (:meth:`Method.make_rate_filter`: a
``Shield(torque_rate=R)`` told the torque applied at the start, :class:`ToldShield`), the
baselines run unchanged.
"""

from __future__ import annotations

import importlib.util
import math
import xml.etree.ElementTree as ET
from abc import ABC, abstractmethod
from dataclasses import dataclass
from time import perf_counter

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..barriers import Arcsin
from ..errors import ConfigurationError
from ..inertia import inverse_mass_matrix
from ..robot import Robot
from ..shield import Shield
from .cbfpy_filter import CBFpyFilter, has_cbfpy
from .dcbf import DiscreteCBFFilter
from .scenarios import NominalController
from .tsid_env import tsid_env_problem
from .tsid_filter import TSIDFilter

Array = NDArray[np.float64]

__all__ = [
    "CBFQPFilter",
    "METHODS",
    "Method",
    "SoftLimitFilter",
    "SoftLimitParameters",
    "TaskTimeout",
    "TimedController",
    "ToldShield",
    "available_methods",
    "has_qpsolvers",
    "soft_limit_parameters",
]

#: Defaults of the soft-limit filter where the URDF has no ``<safety_controller>``:
#: soft limits inset by ``inset`` of the range, ``k_position`` [1/s], and
#: ``k_velocity = effort_limit / velocity_limit`` [N·m·s/rad] (full effort at one velocity limit of error).
SOFT_DEFAULTS = {"inset": 0.02, "k_position": 10.0}


def has_qpsolvers() -> bool:
    """Whether ``qpsolvers`` and ``daqp`` are importable (the ``bench`` extra)."""
    return importlib.util.find_spec("qpsolvers") is not None and importlib.util.find_spec("daqp") is not None


class TaskTimeout(Exception):
    """A rollout ran past the wall-clock deadline of its benchmark task (see :class:`TimedController`)."""


class TimedController:
    """A filtered controller: calls ``nominal``, then ``filter(q, v, tau_nom)``; stores
    ``last_nominal`` and accumulates the time spent in the filter [s].

    Parameters
    ----------
    nominal:
        The nominal controller ``(t, q, v) -> tau`` [N·m].
    filt:
        The method's filter ``(q, v, tau_nom) -> tau`` [N·m].
    deadline:
        Wall-clock deadline on the :func:`time.perf_counter` clock [s]: a call after it raises
        :class:`TaskTimeout`, which ends the rollout from inside the simulation loop (one check per
        control period). Default: none.
    """

    def __init__(self, nominal: NominalController, filt: object, deadline: float = math.inf) -> None:
        self.nominal = nominal
        self.filter = filt
        self.deadline = float(deadline)
        self.last_nominal: Array | None = None
        self.calls = 0
        self.seconds = 0.0

    def __call__(self, t: float, q: Array, v: Array) -> Array:
        if perf_counter() > self.deadline:
            raise TaskTimeout(f"deadline passed at t = {t:.6g} s of the rollout, after {self.calls} control periods")
        tau = np.asarray(self.nominal(t, q, v), dtype=float)
        self.last_nominal = tau
        t0 = perf_counter()
        out = self.filter(q, v, tau)  # type: ignore[operator]
        self.seconds += perf_counter() - t0
        self.calls += 1
        return np.asarray(out, dtype=float)


class Method(ABC):
    """A way of turning a nominal torque into the torque sent to the robot."""

    name: str = ""
    #: One line for the report's method list.
    description: str = ""

    @abstractmethod
    def make_filter(self, robot: Robot, control_dt: float) -> object:
        """A callable ``(q, v, tau_nominal) -> tau`` for ``robot`` at ``control_dt`` [s]."""

    def make_rate_filter(self, robot: Robot, control_dt: float, torque_rate: Array) -> object:
        """The filter for a plant behind a torque-rate clamp ``torque_rate`` [N·m/s] ``(nv,)``.

        A filter with a ``reset(applied)`` method is told the torque [N·m] the clamp holds at the
        start of each rollout. Default: :meth:`make_filter`, the method unchanged (it does not
        know of the clamp).
        """
        return self.make_filter(robot, control_dt)


class Unshielded(Method):
    """The nominal torque, unchanged."""

    name = "unshielded"
    description = "the nominal torque as is"

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return lambda q, v, tau: tau


@dataclass(frozen=True)
class SoftLimitParameters:
    """Per-DoF parameters of the soft-limit filter, all ``(nv,)``.

    Attributes
    ----------
    soft_lower, soft_upper:
        Soft limits [rad].
    k_position:
        Position gain [1/s].
    k_velocity:
        Velocity gain [N·m·s/rad].
    from_urdf:
        Mask of DoFs whose values come from a ``<safety_controller>`` tag.
    """

    soft_lower: Array
    soft_upper: Array
    k_position: Array
    k_velocity: Array
    from_urdf: NDArray[np.bool_]


def soft_limit_parameters(robot: Robot) -> SoftLimitParameters:
    """Read ``<safety_controller>`` tags from the robot's URDF; defaults elsewhere (:data:`SOFT_DEFAULTS`)."""
    lim = robot.limited
    span = np.where(lim, robot.upper - robot.lower, 0.0)
    lo = np.where(lim, robot.lower + SOFT_DEFAULTS["inset"] * span, -np.inf)
    up = np.where(lim, robot.upper - SOFT_DEFAULTS["inset"] * span, np.inf)
    kp = np.full(robot.nv, SOFT_DEFAULTS["k_position"])
    kv = np.asarray(robot.effort_limit, dtype=float) / robot.speed_limit(1.0)
    found = np.zeros(robot.nv, dtype=bool)
    if robot.urdf_path is not None:
        for joint in ET.parse(robot.urdf_path).getroot().iter("joint"):
            sc = joint.find("safety_controller")
            name = joint.get("name")
            if sc is None or name not in robot.dof_names:
                continue
            i = robot.dof_names.index(name)
            if not lim[i]:
                continue
            lo[i] = float(sc.get("soft_lower_limit", lo[i]))
            up[i] = float(sc.get("soft_upper_limit", up[i]))
            kp[i] = float(sc.get("k_position", kp[i]))
            kv[i] = float(sc.get("k_velocity", kv[i]))
            found[i] = True
    return SoftLimitParameters(lo, up, kp, kv, found)


class SoftLimitFilter:
    """The PR2 / ros2_control soft-limit effort clamp, ``(q, v, tau) -> tau`` (see the module docstring)."""

    def __init__(self, robot: Robot, params: SoftLimitParameters | None = None) -> None:
        self.robot = robot
        self.params = params if params is not None else soft_limit_parameters(robot)
        self._lim = np.flatnonzero(robot.limited)
        self._iq = robot.q_index[self._lim]
        self._vmax = robot.speed_limit(1.0)[self._lim]
        self._eff = np.asarray(robot.effort_limit, dtype=float)[self._lim]

    def __call__(self, q: Array, v: Array, tau: Array) -> Array:
        p, i = self.params, self._lim
        qi, vi = q[self._iq], v[i]
        v_lo = np.clip(-p.k_position[i] * (qi - p.soft_lower[i]), -self._vmax, self._vmax)
        v_hi = np.clip(-p.k_position[i] * (qi - p.soft_upper[i]), -self._vmax, self._vmax)
        e_lo = np.clip(-p.k_velocity[i] * (vi - v_lo), -self._eff, self._eff)
        e_hi = np.clip(-p.k_velocity[i] * (vi - v_hi), -self._eff, self._eff)
        out = np.array(tau, dtype=float)
        out[i] = np.minimum(np.maximum(out[i], e_lo), e_hi)
        return out


class SoftLimits(Method):
    """ros2_control-style soft limits."""

    name = "soft_limits"
    description = "ros2_control / PR2 soft-limit effort clamp (`<safety_controller>` values, defaults elsewhere)"

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return SoftLimitFilter(robot)


class CBFQPFilter:
    r"""Exponential-CBF torque filter on every limited joint, ``(q, v, tau_nom) -> tau``.

    Solves :math:`\min_\tau \sum_i ((\tau_i - \tau_{nom,i})/\tau_{max,i})^2 + \rho \|\delta\|^2`
    (barrier rows normalised)
    subject to the barrier rows (relaxed by :math:`\delta \ge 0`) and :math:`|\tau| \le \tau_{max}`.

    Parameters
    ----------
    robot:
        The robot.
    rate:
        Pole :math:`p` of the barrier dynamics [1/s] per DoF, ``(nv,)`` or scalar:
        :math:`k_1 = 2p`, :math:`k_0 = p^2`. Default :math:`a_{brake} / (2 v_{max})`, so that
        the deceleration it asks for at the velocity limit is about the braking capability.
    slack_weight:
        :math:`\rho`.

    Raises
    ------
    ConfigurationError
        When ``qpsolvers`` or ``daqp`` is not installed (``pip install jointshield[bench]``).
    """

    def __init__(self, robot: Robot, rate: float | Array | None = None, slack_weight: float = 1e4) -> None:
        if not has_qpsolvers():
            raise ConfigurationError("the CBF-QP baseline needs qpsolvers and daqp: pip install 'jointshield[bench]'")
        import qpsolvers

        self._solve_qp = qpsolvers.solve_qp
        self.robot = robot
        self._model = robot.model
        self._data = robot.model.createData()
        lim = np.flatnonzero(robot.limited)
        self._lim = lim
        self._iq = robot.q_index[lim]
        self._lo, self._up = robot.lower[lim], robot.upper[lim]
        self._eff = np.asarray(robot.effort_limit, dtype=float)
        if rate is None:
            a_brake = Shield(robot).parameters.brake_acceleration[lim]
            p = np.maximum(a_brake, 1e-3) / (2.0 * robot.speed_limit(1.0)[lim])
        else:
            p = np.broadcast_to(np.asarray(rate, dtype=float), (robot.nv,))[lim]
        self._k1, self._k0 = 2.0 * p, p * p
        n, m = robot.nv, 2 * lim.size
        self._n, self._m = n, m
        # variables x = (tau / effort, slack): unit box on x, unit weights, rows normalised
        self._P = np.diag(np.concatenate([np.ones(n), np.full(m, slack_weight)]))
        self._lb = np.concatenate([-np.ones(n), np.zeros(m)])
        self._ub = np.concatenate([np.ones(n), np.full(m, 1e9)])
        self.failures = 0

    def __call__(self, q: Array, v: Array, tau: Array) -> Array:
        minv = inverse_mass_matrix(self._model, self._data, q)
        nle = np.array(pin.nonLinearEffects(self._model, self._data, q, v))
        rows = minv[self._lim]  # (k, nv): a_i = rows @ (tau - nle)
        qi, vi = q[self._iq], v[self._lim]
        # upper: a_i <= k0 (u - q) - k1 v ; lower: -a_i <= k0 (q - l) + k1 v
        b_up = self._k0 * (self._up - qi) - self._k1 * vi + rows @ nle
        b_lo = self._k0 * (qi - self._lo) + self._k1 * vi - rows @ nle
        k = self._lim.size
        G = np.zeros((self._m, self._n + self._m))
        G[:k, : self._n] = rows * self._eff
        G[k:, : self._n] = -rows * self._eff
        h = np.concatenate([b_up, b_lo])
        scale = np.linalg.norm(G[:, : self._n], axis=1)
        G[:, : self._n] /= scale[:, None]
        h = h / scale
        G[:, self._n :] = -np.eye(self._m)
        xn = np.clip(tau / self._eff, -1.0, 1.0)
        c = np.concatenate([-xn, np.zeros(self._m)])
        x = self._solve_qp(self._P, c, G, h, lb=self._lb, ub=self._ub, solver="daqp")
        if x is None or not np.all(np.isfinite(x)):
            self.failures += 1
            return xn * self._eff
        return np.clip(np.asarray(x[: self._n], dtype=float), -1.0, 1.0) * self._eff


class CBFQP(Method):
    """Exponential-CBF quadratic-program torque filter."""

    name = "cbf_qp"
    description = (
        "continuous-time exponential CBF per joint limit (relative degree 2, ḧ + k₁ḣ + k₀h ≥ 0), effort bounds, "
        "heavily weighted slack, daqp"
    )

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return CBFQPFilter(robot)


class DiscreteCBFQP(Method):
    """Discrete-time braking-CBF quadratic-program torque filter (:class:`~jointshield.bench.dcbf.DiscreteCBFFilter`)."""

    name = "dcbf_qp"
    description = (
        "discrete-time braking CBF: h = distance − v²/(2 a_brake) and velocity barriers on the next period's state "
        "under zero-order hold, h(x⁺) ≥ (1 − γ) h(x), γ = min(1, α·dt) with α = 50 1/s; effort bounds hard, slack only when "
        "infeasible, daqp"
    )

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return DiscreteCBFFilter(robot, control_dt)


class TSID(Method):
    """TSID's viability and actuation bounds in its QP (:class:`~jointshield.bench.tsid_filter.TSIDFilter`)."""

    name = "tsid"
    description = (
        "TSID 1.10.0: TaskJointPosVelAccBounds (Del Prete's viability bounds) and TaskActuationBounds at priority 0, "
        "the nominal acceleration tracked at priority 1, SolverHQuadProgFast; in its own environment (pin 4.0.0)"
    )

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return TSIDFilter(robot, control_dt)


class CBFpy(Method):
    """CBFpy's CBF-QP (:class:`~jointshield.bench.cbfpy_filter.CBFpyFilter`)."""

    name = "cbfpy"
    description = (
        "CBFpy 0.1 (JAX): relative-degree-2 CBFs u − q, q − l with linear class-K functions (the poles of cbf_qp), "
        "effort bounds, CBFpy's relaxation and qpax solver"
    )

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return CBFpyFilter(robot)


class ArcsinBarrier(Method):
    """The paper's plain arcsin barrier without the speed envelope (``govern_velocity=False``)."""

    name = "arcsin"
    description = "the paper's plain arcsin barrier, without the speed envelope"

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return Shield(robot, barrier=Arcsin(), govern_velocity=False, control_dt=control_dt).torque


class ToldShield:
    """A :class:`~jointshield.Shield` with a ``torque_rate`` as a filter ``(q, v, tau) -> tau``,
    told the torque the robot applies at the start of a rollout by :meth:`reset`.
    """

    def __init__(self, shield: Shield) -> None:
        self.shield = shield

    def reset(self, applied: Array) -> None:
        """Tell the shield the torque [N·m] ``(nv,)`` applied now (see :meth:`Shield.reset`)."""
        self.shield.reset(applied=applied)

    def __call__(self, q: Array, v: Array, tau: Array) -> Array:
        return self.shield.torque(q, v, tau)


class JointShield(Method):
    """The default :class:`~jointshield.Shield`; behind a torque-rate clamp, one told the rate."""

    name = "jointshield"
    description = "the default `Shield` (behind a torque-rate clamp, one told the rate)"

    def make_filter(self, robot: Robot, control_dt: float) -> object:
        return Shield(robot, control_dt=control_dt).torque

    def make_rate_filter(self, robot: Robot, control_dt: float, torque_rate: Array) -> object:
        return ToldShield(Shield(robot, control_dt=control_dt, torque_rate=torque_rate))


#: Every method of the benchmark by name, in report order.
METHODS: dict[str, Method] = {
    m.name: m
    for m in (JointShield(), Unshielded(), SoftLimits(), CBFQP(), ArcsinBarrier(), DiscreteCBFQP(), TSID(), CBFpy())
}


def available_methods() -> tuple[list[str], dict[str, str]]:
    """Names of the methods that can run here, and a note per method that cannot."""
    names, notes = [], {}
    for name in METHODS:
        if name in ("cbf_qp", "dcbf_qp") and not has_qpsolvers():
            notes[name] = "skipped: qpsolvers/daqp not installed (pip install 'jointshield[bench]')"
            continue
        if name == "cbfpy" and not has_cbfpy():
            notes[name] = "skipped: cbfpy/jax not installed (pip install 'jointshield[bench]')"
            continue
        if name == "tsid" and (problem := tsid_env_problem()) is not None:
            notes[name] = f"skipped: {problem}"
            continue
        names.append(name)
    return names, notes
