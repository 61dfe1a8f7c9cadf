r"""The systems of the paper's examples, built on the general path (:mod:`jointshield.general`).

Every builder returns a :class:`~jointshield.general.GeneralShield` on a Pinocchio model loaded
from the URDFs shipped in ``robots/`` (``point_mass_vertical.urdf``, ``point_mass_planar.urdf``,
``cartpole.urdf``). Configuration order is Pinocchio's: ``(x, y)`` for the point mass and
``(s, phi)`` for the pendulum on a cart (the paper sorts the latter as ``(phi, s)``).

The "Poincaré-type" examples (half-plane bouncing, strip, square, disk bouncing) are not of the
form :math:`g + df\otimes df`: the paper gives the closed-loop Lagrangian directly, a conformal
metric :math:`\lambda(q)\,(dx^2 + dy^2)`. They are built here as a shaped target metric
:math:`\bar G = W` (the Hessian of the paper's Lagrangian in the velocities) on the fully actuated
point mass. ``variant="complete"`` gives instead the positive complete metric
:math:`g_{eucl} + \tfrac{2}{\kappa}\,(\ldots)` with the same barrier terms (see
``docs/paper-errata.md``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import beta as beta_function

from .barriers import Arcsin, Barrier
from .errors import ConfigurationError
from .general import GeneralShield, PinocchioPlant, Plant, PointMassPlant
from .maps import CoordinateBarrier, LogHalfPlane, LogOutsideDisk, MapSet, ProperMap, StripBarrier, ZMap
from .robot import Robot, profiles_dir
from .validation import real_number, vector

Array = NDArray[np.float64]

__all__ = [
    "BarrierLagrangian",
    "CartPoleConstants",
    "CovariantForce",
    "LagrangianTerm",
    "NumericLagrangian",
    "PlantLagrangian",
    "PowerMap",
    "blow_up",
    "blow_up_time",
    "cartpole",
    "cartpole_constants",
    "case_a",
    "case_b",
    "covariant_force",
    "disk_bouncing",
    "disk_obstacle",
    "landing",
    "metric_sum",
    "poincare_half_plane",
    "point_mass",
    "square",
    "strip",
]

Variant = Literal["paper", "complete"]


def _urdf(name: str) -> Path:
    return profiles_dir() / f"{name}.urdf"


def point_mass(vertical: bool = False) -> Robot:
    """Return the 1 kg planar point mass; ``vertical=True`` puts gravity on ``y``."""
    return Robot.from_urdf(_urdf("point_mass_vertical" if vertical else "point_mass_planar"))


def cartpole() -> Robot:
    """Return the pendulum on a cart, ``q = (s, phi)``."""
    return Robot.from_urdf(_urdf("cartpole"))


@dataclass(frozen=True)
class CartPoleConstants:
    r"""The constants of the paper's pendulum-on-a-cart Lagrangian.

    .. math::

        L_o = \tfrac12(\alpha\dot\phi^2 + 2\beta\cos\phi\,\dot\phi\dot s + \gamma\dot s^2) + D\cos\phi

    Attributes
    ----------
    alpha:
        :math:`m l^2` [kg·m²].
    beta:
        :math:`m l` [kg·m].
    gamma:
        :math:`M + m` [kg].
    D:
        :math:`-m g l` [J].
    """

    alpha: float
    beta: float
    gamma: float
    D: float


def cartpole_constants(robot: Robot | None = None) -> CartPoleConstants:
    r"""Read :math:`\alpha, \beta, \gamma, D` off the Pinocchio model (``crba`` and the potential)."""
    plant = PinocchioPlant(robot or cartpole())
    m0 = plant.mass(np.zeros(2))
    d = -(plant.potential(np.zeros(2)) - plant.potential(np.array([0.0, np.pi / 2])))
    return CartPoleConstants(alpha=float(m0[1, 1]), beta=float(m0[0, 1]), gamma=float(m0[0, 0]), D=float(d))


def landing() -> GeneralShield:
    r"""Landing: :math:`\ddot x = 0,\ \ddot y = u - g`, :math:`f = \ln y` (``q = (x, y)``)."""
    return GeneralShield(
        point_mass(vertical=True), [LogHalfPlane(2, 1, name="ln y")], actuation=np.array([[0.0], [1.0]])
    )


def _conformal(
    lam: Callable[[Array], float], dlam: Callable[[Array], Array]
) -> tuple[Callable[[Array], Array], Callable[[Array], Array]]:
    def metric(q: Array) -> Array:
        return lam(q) * np.eye(2)

    def derivative(q: Array) -> Array:
        g = dlam(q)
        return g[:, None, None] * np.eye(2)[None, :, :]

    return metric, derivative


def _check_kappa(kappa: float) -> None:
    if not (np.isfinite(kappa) and kappa > 0.0):
        raise ConfigurationError(f"kappa must be finite and > 0; got {kappa!r}")


def _offset(variant: Variant) -> float:
    """Return the Euclidean part of the metric: ``-1`` for the paper's Lagrangians, ``+1`` for the complete variant."""
    if variant not in ("paper", "complete"):
        raise ConfigurationError(f"variant must be 'paper' or 'complete'; got {variant!r}")
    return -1.0 if variant == "paper" else 1.0


def _planar(lam: Callable[[Array], float], dlam: Callable[[Array], Array]) -> GeneralShield:
    metric, derivative = _conformal(lam, dlam)
    return GeneralShield(point_mass(), metric=metric, metric_derivative=derivative)


def poincare_half_plane(kappa: float = 1e4, variant: Variant = "paper") -> GeneralShield:
    r"""Return the half-plane bouncing system.

    ``"paper"``: :math:`\bar G = (2/(\kappa y^2) - 1) I`, the Hessian of
    :math:`L_P = (\dot x^2 + \dot y^2)/(\kappa y^2) - \tfrac12(\dot x^2 + \dot y^2)`;
    ``"complete"``: :math:`\bar G = (1 + 2/(\kappa y^2)) I`.
    """
    _check_kappa(kappa)
    c = _offset(variant)
    return _planar(
        lambda q: 2.0 / (kappa * q[1] ** 2) + c,
        lambda q: np.array([0.0, -4.0 / (kappa * q[1] ** 3)]),
    )


def strip(kappa: float = 1e4, variant: Variant = "paper") -> GeneralShield:
    r"""Return the strip :math:`0 < y < 1`: :math:`\bar G = (\tfrac{2}{\kappa}(y^{-2} + (y-1)^{-2}) - 1) I`."""
    _check_kappa(kappa)
    c = _offset(variant)
    return _planar(
        lambda q: 2.0 / kappa * (q[1] ** -2 + (q[1] - 1.0) ** -2) + c,
        lambda q: np.array([0.0, -4.0 / kappa * (q[1] ** -3 + (q[1] - 1.0) ** -3)]),
    )


def square(kappa: float = 1e4, variant: Variant = "paper") -> GeneralShield:
    r"""Return the square :math:`0 < x, y < 1`: :math:`\bar G = (\tfrac2\kappa\sum(\ldots) - 1) I` (:math:`L_{P''}`)."""
    _check_kappa(kappa)
    c = _offset(variant)
    return _planar(
        lambda q: 2.0 / kappa * float(np.sum(q**-2 + (q - 1.0) ** -2)) + c,
        lambda q: -4.0 / kappa * (q**-3 + (q - 1.0) ** -3),
    )


def disk_obstacle(radius: float = 1.0, weight: float = 1.0) -> GeneralShield:
    r"""Avoiding the disk of radius ``radius`` [m] with :math:`\ddot x = x u,\ \ddot y = y u`.

    The closed loop moves as the metric :math:`I + w\,df\otimes df`,
    :math:`f = \ln(x^2 + y^2 - \rho^2)`. ``weight`` :math:`w = 1` is the Lagrangian the paper
    states; :math:`w = 1/30` is the metric whose law the paper prints (``docs/paper-errata.md``).

    Raises
    ------
    ConfigurationError
        ``weight`` is not finite and positive.
    """
    w = real_number(weight, "weight")
    if not (np.isfinite(w) and w > 0.0):
        raise ConfigurationError(f"weight must be finite and > 0; got {weight!r}")
    name = "ln(x²+y²-1)" if w == 1.0 else f"√{w:g}·ln(x²+y²-1)"
    return GeneralShield(
        point_mass(),
        [LogOutsideDisk(2, radius=radius, k=float(np.sqrt(w)), name=name)],
        actuation=lambda q: q.reshape(2, 1).copy(),
    )


def disk_bouncing(kappa: float = 1e3, variant: Variant = "paper") -> GeneralShield:
    r"""Return the bouncing-inside-the-unit-disk system.

    ``"paper"``: :math:`\bar G = (1 - 1/(\kappa w^2)) I`,
    :math:`w = x^2 + y^2 - 1`; ``"complete"``: :math:`\bar G = (1 + 1/(\kappa w^2)) I`.
    """
    _check_kappa(kappa)
    sg = -_offset(variant)

    def lam(q: Array) -> float:
        w = float(q @ q) - 1.0
        return 1.0 - sg / (kappa * w * w)

    def dlam(q: Array) -> Array:
        w = float(q @ q) - 1.0
        return sg * 4.0 * q / (kappa * w**3)

    return _planar(lam, dlam)


def case_a(barrier: Barrier | None = None, half_width: float = 1.0) -> GeneralShield:
    r"""Pendulum on a cart, case a): :math:`f = \arcsin(s)` on :math:`|s| < 1`, unshaped metric."""
    return GeneralShield(
        cartpole(),
        [StripBarrier(2, 0, -half_width, half_width, barrier or Arcsin(), name="arcsin(s)")],
        actuation=np.array([[1.0], [0.0]]),
    )


def case_b(
    kappa: float = 1.2, kb: float = 0.1, r: float = 1.0, barrier: Barrier | None = None, analytic: bool = True
) -> GeneralShield:
    r"""Return the pendulum on a cart, case b).

    Controlled-Lagrangian metric :math:`\bar g` and
    :math:`\bar f = k_b\arcsin(z/r)`, :math:`z = s + \kappa\frac\beta\gamma\sin\phi`. ``kb = 0``:
    no barrier. ``analytic=False`` differentiates :math:`\bar g` numerically.
    """
    c = cartpole_constants()
    al, be, ga = c.alpha, c.beta, c.gamma

    def metric(q: Array) -> Array:
        cs = np.cos(q[1])
        off = (1.0 + kappa) * be * cs
        return np.array([[ga, off], [off, al + kappa * (kappa + 1.0) * be * be * cs * cs / ga]])

    def derivative(q: Array) -> Array:
        cs, sn = np.cos(q[1]), np.sin(q[1])
        d = np.zeros((2, 2, 2))
        d[1, 0, 1] = d[1, 1, 0] = -(1.0 + kappa) * be * sn
        d[1, 1, 1] = -2.0 * kappa * (kappa + 1.0) * be * be * cs * sn / ga
        return d

    def z(q: Array) -> tuple[float, Array, Array]:
        k = kappa * be / ga
        return (
            float(q[0] + k * np.sin(q[1])),
            np.array([1.0, k * np.cos(q[1])]),
            np.array([[0.0, 0.0], [0.0, -k * np.sin(q[1])]]),
        )

    maps = [] if kb == 0.0 else [ZMap(2, z, radius=r, barrier=barrier or Arcsin(), k=kb, name="kb·arcsin(z/r)")]
    return GeneralShield(
        cartpole(),
        maps,
        actuation=np.array([[1.0], [0.0]]),
        metric=metric,
        metric_derivative=derivative if analytic else None,
    )


# ---------------------------------------------------------------------------- Theorem teo1
MetricPair = tuple[Callable[[Array], Array], Callable[[Array], Array]]


def metric_sum(s: float, g0: MetricPair, t: float, g1: MetricPair) -> MetricPair:
    r"""Return the metric :math:`s\,g_0 + t\,g_1` of Theorem teo1 and its derivative.

    Theorem teo1 (Fegan–Millman): if :math:`g_0` is complete, :math:`s g_0 + t g_1` is complete
    for every :math:`s > 0` and :math:`t \ge 0`. The pair can be passed to
    :class:`~jointshield.general.GeneralShield` as ``metric=..., metric_derivative=...``.

    Parameters
    ----------
    s, t:
        Weights [-], :math:`s > 0`, :math:`t \ge 0`.
    g0, g1:
        ``(metric, derivative)`` pairs: ``q -> (nv, nv)`` and ``q -> (nv, nv, nv)`` indexed
        ``[k, i, j]`` :math:`= \partial_k g_{ij}`.

    Raises
    ------
    ConfigurationError
        The weights are outside the theorem's hypothesis (the paper's Poincaré-type Lagrangians
        have :math:`t < 0`).
    """
    a, b = real_number(s, "s"), real_number(t, "t")
    if not (np.isfinite(a) and a > 0.0 and np.isfinite(b) and b >= 0.0):
        raise ConfigurationError(f"Theorem teo1 needs s > 0 and t >= 0; got s={s!r}, t={t!r}")
    (m0, d0), (m1, d1) = g0, g1

    def metric(q: Array) -> Array:
        return a * np.asarray(m0(q), dtype=float) + b * np.asarray(m1(q), dtype=float)

    def derivative(q: Array) -> Array:
        return a * np.asarray(d0(q), dtype=float) + b * np.asarray(d1(q), dtype=float)

    return metric, derivative


# ---------------------------------------------------------------------------- Section 3, teo-principal
class PowerMap(CoordinateBarrier):
    r"""The map :math:`f(q) = k\,(1 + q_i^2)^{p/2}` on all of :math:`\mathbb R`, :math:`p > 0`.

    Proper (:math:`|f| \to \infty` as :math:`|q_i| \to \infty`) and smooth; the distance of
    :math:`g + df\otimes df` from 0 grows at least like :math:`k|q_i|^p`.
    """

    def __init__(self, nv: int, index: int, power: float, k: float = 1.0, name: str | None = None) -> None:
        super().__init__(nv, index, k, name)
        p = real_number(power, "power")
        if not (np.isfinite(p) and p > 0.0):
            raise ConfigurationError(f"map {self.name!r}: power must be finite and > 0; got {power!r}")
        self.power = p

    def inside(self, q: Array, t: float = 0.0) -> bool:
        return bool(np.isfinite(q[self.index]))

    def scalar(self, x: float) -> tuple[float, float, float]:
        p, w = self.power, 1.0 + x * x
        return w ** (p / 2), p * x * w ** (p / 2 - 1), p * w ** (p / 2 - 1) + p * (p - 2) * x * x * w ** (p / 2 - 2)


def _check_epsilon(epsilon: float) -> float:
    e = real_number(epsilon, "epsilon")
    if not (np.isfinite(e) and e > 0.0):
        raise ConfigurationError(f"epsilon must be finite and > 0; got {epsilon!r}")
    return e


def blow_up(epsilon: float = 1.0, complete: bool = False) -> GeneralShield:
    r"""Return the Section-3 example :math:`L = \tfrac12\dot x^2 - V`, :math:`V = -\tfrac12 |x|^{2(1+\epsilon)}`.

    ``complete=False``: :math:`\ddot x = (1+\epsilon)|x|^{2\epsilon}x`, which blows up in finite
    time (:func:`blow_up_time`). ``complete=True``: the metric is completed with the proper map
    :class:`PowerMap` :math:`f = (1 + x^2)^{(1+\epsilon)/2}`; then
    :math:`d(x, 0) \ge |x|^{1+\epsilon} - 1`, so :math:`V \ge V_0(d) = -\tfrac12(d + 1)^2` with
    :math:`V_0` positively complete, and Theorem teo-principal gives solutions for all time.

    Raises
    ------
    ConfigurationError
        ``epsilon`` is not finite and positive.
    """
    e = _check_epsilon(epsilon)

    def potential(q: Array) -> tuple[float, Array]:
        x = float(q[0])
        return -0.5 * abs(x) ** (2 + 2 * e), np.array([-(1 + e) * abs(x) ** (2 * e) * x])

    maps = [PowerMap(1, 0, 1.0 + e, name="(1+x²)^((1+ε)/2)")] if complete else []
    return GeneralShield(PointMassPlant(1, potential=potential), maps)


def blow_up_time(epsilon: float = 1.0) -> float:
    r"""Return the time [s] at which :math:`\ddot x = (1+\epsilon)x^{1+2\epsilon}` from :math:`x = 1, \dot x = 0` blows up.

    .. math::

        T = \int_1^\infty \frac{ds}{\sqrt{s^{2(1+\epsilon)} - 1}}
          = \frac{1}{2(1+\epsilon)}\,B\!\left(\frac{\epsilon}{2(1+\epsilon)}, \frac12\right).
    """
    e = _check_epsilon(epsilon)
    return float(beta_function(e / (2 * (1 + e)), 0.5) / (2 * (1 + e)))


# ---------------------------------------------------------------------------- Remark remark-1
class LagrangianTerm(ABC):
    r"""A term :math:`L(q, \dot q)` of a Lagrangian, by the two pieces of its Euler–Lagrange operator.

    .. math::

        \frac{d}{dt}\frac{\partial L}{\partial \dot q^i} - \frac{\partial L}{\partial q^i}
            = W_{ij}\,\ddot q^j + b_i,\qquad
        W_{ij} = \frac{\partial^2 L}{\partial \dot q^i \partial \dot q^j},\quad
        b_i = \frac{\partial^2 L}{\partial \dot q^i \partial q^k}\dot q^k - \frac{\partial L}{\partial q^i}.
    """

    nv: int

    @abstractmethod
    def hessian(self, q: Array, v: Array) -> Array:
        """Return :math:`W(q, \\dot q)`, shape ``(nv, nv)``."""

    @abstractmethod
    def bias(self, q: Array, v: Array) -> Array:
        """Return :math:`b(q, \\dot q)`, shape ``(nv,)``."""


class PlantLagrangian(LagrangianTerm):
    r""":math:`L = \tfrac12 \dot q^\top M \dot q - V` of a plant: :math:`W = M`, :math:`b = h = C\dot q + \nabla V`."""

    def __init__(self, plant: Plant | Robot) -> None:
        self.plant = PinocchioPlant(plant) if isinstance(plant, Robot) else plant
        self.nv = self.plant.nv

    def hessian(self, q: Array, v: Array) -> Array:
        return self.plant.mass(q)

    def bias(self, q: Array, v: Array) -> Array:
        return self.plant.nle(q, v)


class BarrierLagrangian(LagrangianTerm):
    r""":math:`\tilde L = \tfrac12 \sum_a (df_a \cdot \dot q)^2`: :math:`W = J^\top J`, :math:`b = J^\top \dot J\dot q`.

    The remark writes :math:`\tilde L = df\otimes df`; the Lagrangian :math:`L_f` of Theorem teore
    has the factor :math:`\tfrac12`.
    """

    def __init__(self, maps: MapSet | Iterable[ProperMap], nv: int) -> None:
        self.maps = maps if isinstance(maps, MapSet) else MapSet(maps)
        self.nv = int(nv)

    def hessian(self, q: Array, v: Array) -> Array:
        jac = self.maps.jacobian(q, 0.0, self.nv)
        return jac.T @ jac

    def bias(self, q: Array, v: Array) -> Array:
        jac = self.maps.jacobian(q, 0.0, self.nv)
        return jac.T @ self.maps.drift(q, v) if jac.shape[0] else np.zeros(self.nv)


class NumericLagrangian(LagrangianTerm):
    r"""Any Lagrangian ``fn(q, v) -> float``, differentiated by central finite differences.

    Parameters
    ----------
    fn:
        :math:`L(q, \dot q)` [J].
    nv:
        Size of the configuration.
    step:
        Finite-difference step, relative to ``max(1, |x|)`` [-].
    """

    def __init__(self, fn: Callable[[Array, Array], float], nv: int, step: float = 1e-4) -> None:
        self.fn, self.nv, self.step = fn, int(nv), float(step)

    def _l(self, q: Array, v: Array) -> float:
        return float(self.fn(q, v))

    def _second(self, q: Array, v: Array, first_in_q: bool) -> Array:
        """Return :math:`\\partial^2 L/\\partial \\dot q^i \\partial x^k`, ``x = q`` or ``x = \\dot q``."""
        n, hv = self.nv, self.step * max(1.0, float(np.max(np.abs(v))))
        hx = self.step * max(1.0, float(np.max(np.abs(q if first_in_q else v))))
        out = np.empty((n, n))
        for i in range(n):
            ei = np.zeros(n)
            ei[i] = hv
            for k in range(n):
                ek = np.zeros(n)
                ek[k] = hx
                if first_in_q:
                    pp, pm = self._l(q + ek, v + ei), self._l(q - ek, v + ei)
                    mp, mm = self._l(q + ek, v - ei), self._l(q - ek, v - ei)
                else:
                    pp, pm = self._l(q, v + ei + ek), self._l(q, v + ei - ek)
                    mp, mm = self._l(q, v - ei + ek), self._l(q, v - ei - ek)
                out[i, k] = (pp - pm - mp + mm) / (4.0 * hv * hx)
        return out

    def hessian(self, q: Array, v: Array) -> Array:
        w = self._second(q, v, first_in_q=False)
        return 0.5 * (w + w.T)

    def bias(self, q: Array, v: Array) -> Array:
        h = self.step * max(1.0, float(np.max(np.abs(q))))
        grad = np.array([(self._l(q + e, v) - self._l(q - e, v)) / (2.0 * h) for e in h * np.eye(self.nv)])
        return self._second(q, v, first_in_q=True) @ v - grad


@dataclass(frozen=True)
class CovariantForce:
    r"""Remark remark-1 at one state.

    Attributes
    ----------
    a:
        :math:`\ddot q` of :math:`\mathbf L = L + \tilde L`, ``(nv,)``.
    force:
        :math:`Q = \frac{d}{dt}\frac{\partial L}{\partial \dot q} - \frac{\partial L}{\partial q}`
        along it, ``(nv,)``: the generalised force the plant :math:`L` needs [N or N·m].
    """

    a: Array
    force: Array


def covariant_force(base: LagrangianTerm, extra: LagrangianTerm, q: ArrayLike, v: ArrayLike) -> CovariantForce:
    r"""Return Remark remark-1's acceleration and force for :math:`\mathbf L = L + \tilde L`.

    .. math::

        \ddot q = -\mathbf W^{-1}\mathbf b,\qquad
        Q = \tilde W\,\mathbf W^{-1}\mathbf b - \tilde b,

    with :math:`\mathbf W = W + \tilde W`, :math:`\mathbf b = b + \tilde b` (see
    :class:`LagrangianTerm`). The remark prints :math:`\partial^2\mathbf L/\partial\dot q^i\partial\dot q^k`
    where :math:`b` needs :math:`\partial^2\mathbf L/\partial\dot q^i\partial q^k`.

    Raises
    ------
    ConfigurationError
        The terms have different sizes, or :math:`\mathbf L` is not regular at this state.
    """
    if base.nv != extra.nv:
        raise ConfigurationError(f"the Lagrangian terms have nv={base.nv} and nv={extra.nv}")
    qq, vv = vector(q, base.nv, "q"), vector(v, base.nv, "v")
    wt, bt = extra.hessian(qq, vv), extra.bias(qq, vv)
    w, b = base.hessian(qq, vv) + wt, base.bias(qq, vv) + bt
    try:
        y = np.asarray(np.linalg.solve(w, b), dtype=float)
    except np.linalg.LinAlgError as exc:
        raise ConfigurationError(f"L + L~ is not regular at q={qq.tolist()}: its velocity Hessian is singular") from exc
    return CovariantForce(a=-y, force=wt @ y - bt)
