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

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from .barriers import Arcsin, Barrier
from .errors import ConfigurationError
from .general import GeneralShield, PinocchioPlant
from .maps import LogHalfPlane, LogOutsideDisk, StripBarrier, ZMap
from .robot import Robot, profiles_dir

Array = NDArray[np.float64]

__all__ = [
    "CartPoleConstants",
    "cartpole",
    "cartpole_constants",
    "case_a",
    "case_b",
    "disk_bouncing",
    "disk_obstacle",
    "landing",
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


def disk_obstacle(radius: float = 1.0) -> GeneralShield:
    r"""Avoiding the unit disk with :math:`\ddot x = x u,\ \ddot y = y u` and :math:`f = \ln(x^2 + y^2 - 1)`."""
    return GeneralShield(
        point_mass(), [LogOutsideDisk(2, radius=radius, name="ln(x²+y²-1)")], actuation=lambda q: q.reshape(2, 1).copy()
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
