r"""The general (dense) path: any proper maps, any actuation, a shaped metric.

The plant is :math:`M(q)\ddot q + h(q, \dot q) = B(q)\,u` with :math:`h = C(q,\dot q)\dot q + \nabla V`.
:class:`GeneralShield` makes it move as the *complete target system*

.. math::

    \bar G_f(q)\,\ddot q + \bar c(q, \dot q) + \nabla V(q) + J^\top \dot J \dot q
        = B\,u_{nom} + \bar G_f\,Y\,w,
    \qquad \bar G_f = \bar G + J^\top J,\quad Y = M^{-1} B,

where :math:`\bar G` is the target metric (the plant's :math:`M` unless a shaped metric is given,
Theorem teo-2), :math:`\bar c` its Coriolis vector, :math:`J` and :math:`\dot J\dot q` the
Jacobian and drift of the maps. :math:`u_{nom}` is a nominal input acting as a force (the shield
semantics of the design note) and :math:`w` an input acting as the acceleration :math:`Y w`, as
the paper's dissipation (Propositions pr:diss and pr:diss_sg). The plant input is the :math:`u`
with :math:`B u = M \ddot q + h`; with :math:`u_{nom} = w = 0` it is the paper's :math:`u_*`.

It exists only when

* every map pushes along an actuated direction of the target,
  :math:`\operatorname{range} J^\top \subseteq \operatorname{range} \bar G M^{-1} B` (the
  paper's :math:`df \in \bar{\mathcal F}_c`; :class:`~jointshield.errors.ActuationError`), and
* the target satisfies the matching conditions in the unactuated directions,
  :math:`N^\top\big(h - M\bar G^{-1}(\bar c + \nabla V)\big) = 0` for :math:`N^\top B = 0`
  (:class:`~jointshield.errors.ConfigurationError`).

Both are checked numerically at every call.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .errors import ActuationError, ConfigurationError, InvalidInputError
from .inertia import mass_matrix
from .maps import FD_STEP, MapSet, ProperMap
from .robot import Robot
from .validation import vector

Array = NDArray[np.float64]

__all__ = [
    "GeneralShield",
    "PinocchioPlant",
    "Plant",
    "PointMassPlant",
    "ShieldState",
]

Actuation = Array | Callable[[Array], Array] | None


def _actuation(actuation: Actuation, nv: int, q: Array) -> Array:
    if actuation is None:
        return np.eye(nv)
    b = np.asarray(actuation(q) if callable(actuation) else actuation, dtype=float)
    if b.ndim == 1:
        b = b[:, None]
    if b.ndim != 2 or b.shape[0] != nv or b.shape[1] < 1:
        raise ConfigurationError(f"the actuation matrix B must have shape ({nv}, m) with m >= 1; got {b.shape}")
    return b


class Plant(ABC):
    r"""A mechanical control system :math:`M(q)\ddot q + h(q,\dot q) = B(q) u`."""

    nv: int

    @abstractmethod
    def mass(self, q: Array) -> Array:
        """Return :math:`M(q)`, shape ``(nv, nv)``."""

    @abstractmethod
    def nle(self, q: Array, v: Array) -> Array:
        r"""Return :math:`h(q, \dot q) = C\dot q + \nabla V`, shape ``(nv,)``."""

    @abstractmethod
    def gravity(self, q: Array) -> Array:
        r"""Return :math:`\nabla V(q)`, shape ``(nv,)``."""

    @abstractmethod
    def potential(self, q: Array) -> float:
        """Return :math:`V(q)` [J]."""

    @abstractmethod
    def actuation(self, q: Array) -> Array:
        """Return :math:`B(q)`, shape ``(nv, m)``."""


class PinocchioPlant(Plant):
    r"""A :class:`~jointshield.Robot` with an actuation matrix.

    :math:`M` from ``pin.crba``, :math:`h` from ``pin.nonLinearEffects``, :math:`\nabla V` from
    ``pin.computeGeneralizedGravity`` and :math:`V` from ``pin.computePotentialEnergy``.

    Parameters
    ----------
    robot:
        A robot with ``nq == nv`` (no continuous joints).
    actuation:
        :math:`B`, an ``(nv, m)`` array or a callable ``q -> (nv, m)``; default identity.
    """

    def __init__(self, robot: Robot, actuation: Actuation = None) -> None:
        if robot.nq != robot.nv:
            raise ConfigurationError(f"robot {robot.name!r} has nq={robot.nq} != nv={robot.nv}; use bounded joints")
        self.robot = robot
        self.nv = robot.nv
        self._b = actuation
        self._data = robot.model.createData()
        _actuation(actuation, self.nv, pin.neutral(robot.model))

    def mass(self, q: Array) -> Array:
        return mass_matrix(self.robot.model, self._data, q)

    def nle(self, q: Array, v: Array) -> Array:
        return np.array(pin.nonLinearEffects(self.robot.model, self._data, q, v))

    def gravity(self, q: Array) -> Array:
        return np.array(pin.computeGeneralizedGravity(self.robot.model, self._data, q))

    def potential(self, q: Array) -> float:
        return float(pin.computePotentialEnergy(self.robot.model, self._data, q))

    def actuation(self, q: Array) -> Array:
        return _actuation(self._b, self.nv, q)


class PointMassPlant(Plant):
    r"""The plain plant :math:`\ddot q + \nabla V(q) = B(q) u` (unit mass, Euclidean metric).

    Parameters
    ----------
    nv:
        Dimension.
    actuation:
        :math:`B`, default identity.
    potential:
        ``q -> (V, grad V)``; default :math:`V = 0`.
    """

    def __init__(
        self, nv: int, actuation: Actuation = None, potential: Callable[[Array], tuple[float, Array]] | None = None
    ) -> None:
        self.nv = int(nv)
        self._b = actuation
        self._v = potential
        _actuation(actuation, self.nv, np.zeros(self.nv))

    def mass(self, q: Array) -> Array:
        return np.eye(self.nv)

    def gravity(self, q: Array) -> Array:
        return np.zeros(self.nv) if self._v is None else np.asarray(self._v(q)[1], dtype=float)

    def nle(self, q: Array, v: Array) -> Array:
        return self.gravity(q)

    def potential(self, q: Array) -> float:
        return 0.0 if self._v is None else float(self._v(q)[0])

    def actuation(self, q: Array) -> Array:
        return _actuation(self._b, self.nv, q)


@dataclass(frozen=True)
class ShieldState:
    r"""Everything the general shield computes at one state.

    Attributes
    ----------
    a:
        Closed-loop acceleration :math:`\ddot q`, ``(nv,)``.
    u:
        Plant input, ``(m,)``.
    metric:
        :math:`\bar G_f = \bar G + J^\top J`, ``(nv, nv)``.
    jacobian:
        :math:`J`, ``(p, nv)``.
    energy:
        :math:`E = \tfrac12 \dot q^\top \bar G_f \dot q + V` [J].
    """

    a: Array
    u: Array
    metric: Array
    jacobian: Array
    energy: float


class GeneralShield:
    r"""The complete target system as a controller for any plant (dense linear algebra).

    Parameters
    ----------
    plant:
        A :class:`Plant`, or a :class:`~jointshield.Robot` (wrapped in :class:`PinocchioPlant`
        with ``actuation``).
    maps:
        Proper maps (a :class:`~jointshield.maps.MapSet` or a list of
        :class:`~jointshield.maps.ProperMap`).
    actuation:
        :math:`B` when ``plant`` is a robot; default identity.
    metric:
        The shaped target metric :math:`\bar G(q)`, a callable ``q -> (nv, nv)``; default the
        plant's :math:`M(q)` (Theorem teore).
    metric_derivative:
        ``q -> (nv, nv, nv)`` with ``[k, i, j]`` :math:`= \partial \bar G_{ij}/\partial q_k`;
        default central finite differences of ``metric``.
    tol:
        Relative tolerance of the actuation and matching checks [-].
    """

    def __init__(
        self,
        plant: Plant | Robot,
        maps: MapSet | Iterable[ProperMap] = (),
        *,
        actuation: Actuation = None,
        metric: Callable[[Array], ArrayLike] | None = None,
        metric_derivative: Callable[[Array], ArrayLike] | None = None,
        tol: float = 1e-7,
    ) -> None:
        if isinstance(plant, Robot):
            plant = PinocchioPlant(plant, actuation)
        elif actuation is not None:
            raise ConfigurationError("pass actuation to the Plant, not to GeneralShield, when plant is a Plant")
        self.plant = plant
        self.nv = plant.nv
        self.maps = maps if isinstance(maps, MapSet) else MapSet(maps)
        for m in self.maps:
            if m.nv != self.nv:
                raise ConfigurationError(f"map {m.name!r} has nv={m.nv}; the plant has nv={self.nv}")
        if metric_derivative is not None and metric is None:
            raise ConfigurationError("metric_derivative given without metric")
        self._metric = metric
        self._dmetric = metric_derivative
        if not (np.isfinite(tol) and tol > 0.0):
            raise ConfigurationError(f"tol must be > 0; got {tol!r}")
        self.tol = float(tol)

    # ------------------------------------------------------------------ target metric
    @property
    def shaped(self) -> bool:
        """Whether a shaped target metric (Theorem teo-2) is used."""
        return self._metric is not None

    def target_metric(self, q: Array) -> Array:
        r"""Return :math:`\bar G(q)`, shape ``(nv, nv)``."""
        if self._metric is None:
            return self.plant.mass(q)
        g = np.asarray(self._metric(q), dtype=float)
        if g.shape != (self.nv, self.nv) or not np.all(np.isfinite(g)):
            raise ConfigurationError(f"metric(q) must be a finite ({self.nv}, {self.nv}) array; got shape {g.shape}")
        return 0.5 * (g + g.T)

    def metric_derivative(self, q: Array) -> Array:
        r"""Return :math:`\partial_k \bar G_{ij}`, shape ``(nv, nv, nv)`` indexed ``[k, i, j]``."""
        if self._dmetric is not None:
            d = np.asarray(self._dmetric(q), dtype=float)
            if d.shape != (self.nv,) * 3:
                raise ConfigurationError(f"metric_derivative(q) must have shape {(self.nv,) * 3}; got {d.shape}")
            return d
        h = FD_STEP * max(1.0, float(np.max(np.abs(q))))
        out = np.empty((self.nv, self.nv, self.nv))
        for k in range(self.nv):
            e = np.zeros(self.nv)
            e[k] = h
            out[k] = (self.target_metric(q + e) - self.target_metric(q - e)) / (2.0 * h)
        return out

    def target_coriolis(self, q: Array, v: Array) -> Array:
        r"""Return :math:`\bar c = \bar C(q, \dot q)\dot q`, shape ``(nv,)``.

        .. math::

            \bar c_i = \partial_k \bar G_{ij}\,\dot q^j \dot q^k - \tfrac12 \partial_i \bar G_{jk}\,\dot q^j\dot q^k.
        """
        if self._metric is None:
            return self.plant.nle(q, v) - self.plant.gravity(q)
        d = self.metric_derivative(q)
        return np.einsum("kij,j,k->i", d, v, v) - 0.5 * np.einsum("ijk,j,k->i", d, v, v)

    # ------------------------------------------------------------------ checks
    def _state(self, q: ArrayLike, v: ArrayLike, t: float) -> tuple[Array, Array]:
        qq, vv = vector(q, self.nv, "q"), vector(v, self.nv, "v")
        out = self.maps.outside(qq, t)
        if out:
            raise InvalidInputError(f"q={qq.tolist()} is outside the region of map(s) {', '.join(map(repr, out))}")
        return qq, vv

    def _target_actuation(self, q: Array, mass: Array, b: Array) -> Array:
        return b if self._metric is None else self.target_metric(q) @ np.linalg.solve(mass, b)

    def check_actuation(self, q: ArrayLike, t: float = 0.0) -> None:
        r"""Check :math:`\nabla f_a \in \operatorname{range}(\bar G M^{-1} B)` for every map.

        Raises
        ------
        ActuationError
            Naming the first map whose gradient has a component no actuator can produce.
        """
        qq = np.array(q, dtype=float)
        mass, b = self.plant.mass(qq), self.plant.actuation(qq)
        self._check_actuation(qq, t, self.maps.jacobian(qq, t, self.nv), self._target_actuation(qq, mass, b))

    def _check_actuation(self, q: Array, t: float, jac: Array, bbar: Array) -> None:
        if jac.shape[0] == 0:
            return
        basis, sv, _ = np.linalg.svd(bbar, full_matrices=False)
        basis = basis[:, sv > self.tol * max(1.0, float(sv[0]) if sv.size else 1.0)]
        for m, row in zip(self.maps, jac, strict=True):
            rest = row - basis @ (basis.T @ row)
            size = float(np.linalg.norm(row))
            if float(np.linalg.norm(rest)) > self.tol * max(1.0, size):
                target = "the shaped target's actuated directions" if self.shaped else "range(B)"
                raise ActuationError(
                    f"map {m.name!r}: its gradient {np.round(row, 6).tolist()} at q={q.tolist()} is not in {target}; "
                    f"unactuated component {np.round(rest, 6).tolist()} (the paper's df must lie in F_c)"
                )

    # ------------------------------------------------------------------ closed loop
    def evaluate(
        self,
        q: ArrayLike,
        v: ArrayLike,
        u_nom: ArrayLike | None = None,
        w: ArrayLike | None = None,
        t: float = 0.0,
    ) -> ShieldState:
        r"""Return the closed-loop acceleration, plant input, metric and energy at one state.

        Parameters
        ----------
        q, v:
            State, ``(nv,)`` [m or rad], [m/s or rad/s].
        u_nom:
            Nominal input acting as the force :math:`B u_{nom}` on the complete system, ``(m,)``.
        w:
            Input acting as the acceleration :math:`Y w = M^{-1} B w`, ``(m,)`` (dissipation).
        t:
            Time [s], for time-varying maps.

        Raises
        ------
        ActuationError
            A map pushes along an unactuated direction.
        ConfigurationError
            The shaped metric violates the matching conditions, or the complete metric is
            singular.
        """
        qq, vv = self._state(q, v, t)
        mass, h, grav, b = self.plant.mass(qq), self.plant.nle(qq, vv), self.plant.gravity(qq), self.plant.actuation(qq)
        m = b.shape[1]
        un = np.zeros(m) if u_nom is None else np.array(u_nom, dtype=float).reshape(-1)
        ww = np.zeros(m) if w is None else np.array(w, dtype=float).reshape(-1)
        for name, x in (("u_nom", un), ("w", ww)):
            if x.shape != (m,) or not np.all(np.isfinite(x)):
                raise InvalidInputError(f"{name} must be a finite array of shape ({m},); got {x.tolist()}")
        gbar = self.target_metric(qq)
        jac = self.maps.jacobian(qq, t, self.nv)
        self._check_actuation(qq, t, jac, self._target_actuation(qq, mass, b))
        gf = gbar + jac.T @ jac
        barrier = jac.T @ self.maps.drift(qq, vv, t) if jac.shape[0] else np.zeros(self.nv)
        rhs0 = -self.target_coriolis(qq, vv) - grav - barrier
        try:
            a = np.linalg.solve(gf, rhs0 + b @ un) + np.linalg.solve(mass, b @ ww)
        except np.linalg.LinAlgError as exc:
            raise ConfigurationError(f"the complete metric G + JᵀJ is singular at q={qq.tolist()}") from exc
        force = mass @ a + h
        u, *_ = np.linalg.lstsq(b, force, rcond=None)
        resid = force - b @ u
        # the force is a difference of the barrier terms, which grow without bound at the boundary:
        # the residual is judged against the largest term that entered it
        terms = (force, mass @ a, h, barrier, jac.T @ (jac @ a) if jac.shape[0] else force)
        scale = max(1.0, *(float(np.max(np.abs(x))) for x in terms))
        if float(np.max(np.abs(resid))) > self.tol * scale:
            self._explain_mismatch(qq, vv, mass, h, grav, b, gbar, resid, bool(np.any(un)))
        energy = 0.5 * float(vv @ gf @ vv) + self.plant.potential(qq)
        return ShieldState(a=a, u=np.asarray(u, dtype=float), metric=gf, jacobian=jac, energy=energy)

    def _explain_mismatch(
        self, q: Array, v: Array, mass: Array, h: Array, grav: Array, b: Array, gbar: Array, resid: Array, nominal: bool
    ) -> None:
        force0 = mass @ np.linalg.solve(gbar, -self.target_coriolis(q, v) - grav) + h
        u0, *_ = np.linalg.lstsq(b, force0, rcond=None)
        r0 = force0 - b @ u0
        if self.shaped and float(np.max(np.abs(r0))) > self.tol * max(1.0, float(np.max(np.abs(force0)))):
            raise ConfigurationError(
                "the shaped metric fails the matching conditions in the unactuated directions at "
                f"q={q.tolist()}, v={v.tolist()}: unmatched generalised force {np.round(r0, 9).tolist()} "
                "(the target's accelerations cannot be produced by B u)"
            )
        if self.shaped and nominal:
            raise ConfigurationError(
                f"the nominal input cannot be matched through B on the shaped target at q={q.tolist()}: "
                f"unmatched generalised force {np.round(resid, 9).tolist()}; pass it as w instead of u_nom"
            )
        raise ConfigurationError(
            f"the closed loop's generalised force at q={q.tolist()}, v={v.tolist()} is not in range(B): "
            f"unmatched {np.round(resid, 9).tolist()} (relative tolerance {self.tol:g}); "
            "the complete metric may be too ill-conditioned here"
        )

    def acceleration(
        self, q: ArrayLike, v: ArrayLike, u_nom: ArrayLike | None = None, w: ArrayLike | None = None, t: float = 0.0
    ) -> Array:
        r"""Return the closed-loop :math:`\ddot q`, ``(nv,)`` (see :meth:`evaluate`)."""
        return self.evaluate(q, v, u_nom, w, t).a

    def control(
        self, q: ArrayLike, v: ArrayLike, u_nom: ArrayLike | None = None, w: ArrayLike | None = None, t: float = 0.0
    ) -> Array:
        r"""Return the plant input :math:`u`, ``(m,)`` (see :meth:`evaluate`).

        It is the paper's :math:`u_*` when ``u_nom`` and ``w`` are zero.
        """
        return self.evaluate(q, v, u_nom, w, t).u

    def metric(self, q: ArrayLike, t: float = 0.0) -> Array:
        r"""Return the complete metric :math:`\bar G_f = \bar G + J^\top J`, ``(nv, nv)``."""
        qq = np.array(q, dtype=float)
        jac = self.maps.jacobian(qq, t, self.nv)
        return self.target_metric(qq) + jac.T @ jac

    def energy(self, q: ArrayLike, v: ArrayLike, t: float = 0.0) -> float:
        r"""Return :math:`E = \tfrac12 \dot q^\top \bar G_f \dot q + V(q)` [J]."""
        qq, vv = self._state(q, v, t)
        return 0.5 * float(vv @ self.metric(qq, t) @ vv) + self.plant.potential(qq)

    # ------------------------------------------------------------------ dissipation
    def passive_output(self, q: ArrayLike, v: ArrayLike, t: float = 0.0) -> Array:
        r"""Return :math:`y_a = (\bar G_f)_{ij} Y_a^i \dot q^j`, ``(m,)``: :math:`\dot E = w \cdot y`."""
        qq, vv = self._state(q, v, t)
        mass, b = self.plant.mass(qq), self.plant.actuation(qq)
        return np.linalg.solve(mass, b).T @ (self.metric(qq, t) @ vv)

    def damping(self, q: ArrayLike, v: ArrayLike, kd: float = 1.0, t: float = 0.0) -> Array:
        r"""Proposition pr:diss: :math:`w = -k_d\,(\bar G_f)_{ij} Y_a^i \dot q^j`, ``(m,)``.

        Applied as ``w``, it gives :math:`\dot E = -k_d |y|^2 \le 0`.
        """
        if not (np.isfinite(kd) and kd >= 0.0):
            raise ConfigurationError(f"kd must be finite and >= 0; got {kd!r}")
        return -kd * self.passive_output(q, v, t)

    def energy_shaping(self, q: ArrayLike, v: ArrayLike, target: float, kd: float = 1.0, t: float = 0.0) -> Array:
        r"""Return the storage-function input of Proposition pr:diss_sg, ``(m,)``.

        With :math:`H = (E - E^*)^2/2`:
        :math:`w = -k_d (E - E^*)\,(\bar G_f)_{ij} Y_a^i \dot q^j`, ``(m,)``.

        Applied as ``w``, it gives :math:`\dot H = -k_d (E - E^*)^2 |y|^2 \le 0`.
        """
        if not (np.isfinite(kd) and kd >= 0.0 and np.isfinite(target)):
            raise ConfigurationError(f"kd must be >= 0 and target finite; got kd={kd!r}, target={target!r}")
        return -kd * (self.energy(q, v, t) - target) * self.passive_output(q, v, t)

    def __repr__(self) -> str:
        return f"GeneralShield(nv={self.nv}, maps={[m.name for m in self.maps]}, shaped={self.shaped})"
