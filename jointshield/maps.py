r"""Proper maps of the configuration: the barrier functions of the general (dense) path.

A *map* is a smooth function :math:`f(q, t)` on an open region :math:`M` of the configuration
space. It is *proper* on :math:`M` when :math:`|f| \to \infty` at the boundary of :math:`M`;
then :math:`\bar g + df \otimes df` is a complete metric on :math:`M` (Gordon's theorem) and a
system that moves as the complete system cannot leave :math:`M` in finite time.

What the dynamics needs from a map is its gradient and the *drift* term

.. math::

    a(q, \dot q, t) = \frac{d}{dt}\big(\nabla f \cdot \dot q + \partial_t f\big) - \nabla f \cdot \ddot q
    = \dot q^\top \nabla^2 f\, \dot q + 2\,\partial_t \nabla f \cdot \dot q + \partial_t^2 f,

which is :math:`\dot J \dot q` for a map that does not depend on time. Subclasses give the value
and, where they can, analytic derivatives; the base class falls back to central finite
differences, and :meth:`ProperMap.check_derivatives` compares the two.

Several maps form a :class:`MapSet` with Jacobian :math:`J` of shape ``(p, nv)`` and drift
:math:`\dot J \dot q` of shape ``(p,)``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .barriers import Atanh, Barrier
from .errors import ConfigurationError
from .validation import vector

Array = NDArray[np.float64]

__all__ = [
    "BoxBarrier",
    "CoordinateBarrier",
    "LogHalfPlane",
    "LogOutsideDisk",
    "MapSet",
    "MovingHalfPlane",
    "ProperMap",
    "StripBarrier",
    "ZMap",
]

#: Relative step of the central finite differences [-].
FD_STEP = 1e-5


class ProperMap(ABC):
    r"""A smooth scalar map :math:`f(q, t)` of the configuration, with its derivatives.

    Subclasses implement :meth:`value` and :meth:`inside`, and override :meth:`gradient`,
    :meth:`hessian` and the time derivatives when they have closed forms; otherwise these
    are central finite differences of :meth:`value` (step :data:`FD_STEP` relative to
    ``max(1, |q|)``).

    Parameters
    ----------
    nv:
        Size of the configuration [-].
    name:
        A label used in error messages.
    """

    #: Whether :math:`|f| \to \infty` at the boundary of the region (a complete metric).
    proper: bool = True
    #: Whether the map depends on time.
    time_varying: bool = False

    def __init__(self, nv: int, name: str | None = None) -> None:
        if int(nv) < 1:
            raise ConfigurationError(f"a map needs nv >= 1; got {nv}")
        self.nv = int(nv)
        self.name = name or type(self).__name__

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def value(self, q: Array, t: float = 0.0) -> float:
        r"""Return :math:`f(q, t)` [-]."""

    @abstractmethod
    def inside(self, q: Array, t: float = 0.0) -> bool:
        """Return whether ``q`` lies in the open region where the map is defined."""

    # ------------------------------------------------------------------ derivatives
    def _h(self, q: Array) -> float:
        return FD_STEP * max(1.0, float(np.max(np.abs(q))))

    def gradient(self, q: Array, t: float = 0.0) -> Array:
        r"""Return :math:`\nabla f(q, t)`, shape ``(nv,)``."""
        h = self._h(q)
        out = np.empty(self.nv)
        for i in range(self.nv):
            e = np.zeros(self.nv)
            e[i] = h
            out[i] = (self.value(q + e, t) - self.value(q - e, t)) / (2.0 * h)
        return out

    def hessian(self, q: Array, t: float = 0.0) -> Array:
        r"""Return :math:`\nabla^2 f(q, t)`, shape ``(nv, nv)`` (symmetrised)."""
        h = self._h(q)
        out = np.empty((self.nv, self.nv))
        for i in range(self.nv):
            e = np.zeros(self.nv)
            e[i] = h
            out[:, i] = (self.gradient(q + e, t) - self.gradient(q - e, t)) / (2.0 * h)
        return 0.5 * (out + out.T)

    def time_derivatives(self, q: Array, t: float = 0.0) -> tuple[float, Array, float]:
        r"""Return :math:`(\partial_t f, \partial_t \nabla f, \partial_t^2 f)`; zero for a static map."""
        if not self.time_varying:
            return 0.0, np.zeros(self.nv), 0.0
        h = FD_STEP * max(1.0, abs(t))
        f_p, f_0, f_m = self.value(q, t + h), self.value(q, t), self.value(q, t - h)
        g_t = (self.gradient(q, t + h) - self.gradient(q, t - h)) / (2.0 * h)
        return (f_p - f_m) / (2.0 * h), g_t, (f_p - 2.0 * f_0 + f_m) / (h * h)

    def drift(self, q: Array, v: Array, t: float = 0.0) -> float:
        r"""Return :math:`\dot q^\top \nabla^2 f \dot q + 2\,\partial_t\nabla f\cdot\dot q + \partial_t^2 f`.

        For a static map this is :math:`\dot J \dot q` [1/s²].
        """
        out = float(v @ self.hessian(q, t) @ v)
        if self.time_varying:
            _, g_t, f_tt = self.time_derivatives(q, t)
            out += 2.0 * float(g_t @ v) + f_tt
        return out

    def rate(self, q: Array, v: Array, t: float = 0.0) -> float:
        r"""Return :math:`\dot f = \nabla f \cdot \dot q + \partial_t f` [1/s]."""
        out = float(self.gradient(q, t) @ v)
        if self.time_varying:
            out += self.time_derivatives(q, t)[0]
        return out

    def check_derivatives(self, q: ArrayLike, t: float = 0.0, rtol: float = 1e-5) -> None:
        """Compare the analytic gradient and Hessian with central finite differences.

        Raises
        ------
        ConfigurationError
            When they differ by more than ``rtol`` relative to their size.
        """
        qq = vector(q, self.nv, "q")
        g_an, h_an = self.gradient(qq, t), self.hessian(qq, t)
        g_fd = ProperMap.gradient(self, qq, t)
        h = self._h(qq)
        h_fd = np.empty((self.nv, self.nv))
        for i in range(self.nv):
            e = np.zeros(self.nv)
            e[i] = h
            h_fd[:, i] = (self.gradient(qq + e, t) - self.gradient(qq - e, t)) / (2.0 * h)
        for what, an, fd in (("gradient", g_an, g_fd), ("Hessian", h_an, h_fd)):
            scale = max(1.0, float(np.max(np.abs(fd))))
            err = float(np.max(np.abs(an - fd)))
            if err > rtol * scale:
                raise ConfigurationError(
                    f"map {self.name!r}: analytic {what} differs from finite differences by {err:.3g} "
                    f"(scale {scale:.3g}) at q={qq.tolist()}"
                )

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class CoordinateBarrier(ProperMap):
    r"""A map of one coordinate: :math:`f(q) = k\,\psi(q_i)` with closed-form derivatives.

    Subclasses give :meth:`scalar` returning :math:`(\psi, \psi', \psi'')` at :math:`q_i`.
    """

    def __init__(self, nv: int, index: int, k: float = 1.0, name: str | None = None) -> None:
        super().__init__(nv, name)
        if not 0 <= int(index) < self.nv:
            raise ConfigurationError(f"map {self.name!r}: index {index} is not in 0..{self.nv - 1}")
        if not (np.isfinite(k) and k > 0.0):
            raise ConfigurationError(f"map {self.name!r}: gain k must be finite and > 0; got {k!r}")
        self.index = int(index)
        self.k = float(k)

    @abstractmethod
    def scalar(self, x: float) -> tuple[float, float, float]:
        r"""Return :math:`(\psi(x), \psi'(x), \psi''(x))` of the coordinate value ``x``."""

    def value(self, q: Array, t: float = 0.0) -> float:
        return self.k * self.scalar(float(q[self.index]))[0]

    def gradient(self, q: Array, t: float = 0.0) -> Array:
        out = np.zeros(self.nv)
        out[self.index] = self.k * self.scalar(float(q[self.index]))[1]
        return out

    def hessian(self, q: Array, t: float = 0.0) -> Array:
        out = np.zeros((self.nv, self.nv))
        out[self.index, self.index] = self.k * self.scalar(float(q[self.index]))[2]
        return out


class LogHalfPlane(CoordinateBarrier):
    r"""The landing map :math:`f(q) = k \ln(q_i - c)` on the half space :math:`q_i > c`.

    Parameters
    ----------
    nv:
        Size of the configuration.
    index:
        The constrained coordinate :math:`i`.
    offset:
        The boundary :math:`c` [m or rad].
    k:
        Gain [-].
    """

    def __init__(self, nv: int, index: int, offset: float = 0.0, k: float = 1.0, name: str | None = None) -> None:
        super().__init__(nv, index, k, name)
        self.offset = float(offset)

    def inside(self, q: Array, t: float = 0.0) -> bool:
        return bool(q[self.index] > self.offset)

    def scalar(self, x: float) -> tuple[float, float, float]:
        d = x - self.offset
        return float(np.log(d)), 1.0 / d, -1.0 / (d * d)


class StripBarrier(CoordinateBarrier):
    r"""A barrier family on a strip :math:`l < q_i < u`.

    :math:`f = k\,\varphi(s)`,
    :math:`s = (2 q_i - u - l)/(u - l)`.

    ``barrier`` is any :class:`jointshield.barriers.Barrier` (``Atanh()`` by default; the
    paper's ``Arcsin()`` is bounded, hence not proper).
    """

    def __init__(
        self,
        nv: int,
        index: int,
        lower: float,
        upper: float,
        barrier: Barrier | None = None,
        k: float = 1.0,
        name: str | None = None,
    ) -> None:
        super().__init__(nv, index, k, name)
        if not (np.isfinite(lower) and np.isfinite(upper) and lower < upper):
            raise ConfigurationError(f"map {self.name!r}: need finite lower < upper; got ({lower!r}, {upper!r})")
        self.lower, self.upper = float(lower), float(upper)
        self.barrier = barrier if barrier is not None else Atanh()
        self.proper = bool(self.barrier.proper)

    def inside(self, q: Array, t: float = 0.0) -> bool:
        return bool(self.lower < q[self.index] < self.upper)

    def scalar(self, x: float) -> tuple[float, float, float]:
        c = 2.0 / (self.upper - self.lower)
        s = c * x - (self.upper + self.lower) / (self.upper - self.lower)
        p, p1, p2 = self.barrier.derivatives(s)
        return float(p), float(p1) * c, float(p2) * c * c


class ZMap(ProperMap):
    r"""A barrier of a scalar *coordinate function*: :math:`f(q) = k\,\varphi(z(q)/r)`.

    This is the paper's case b) map :math:`\bar f = k_b \arcsin(z/r)` with
    :math:`z = s + \kappa\frac{\beta}{\gamma}\sin\phi`: ``z`` returns :math:`(z, \nabla z,
    \nabla^2 z)` and the region is :math:`|z| < r`.
    """

    def __init__(
        self,
        nv: int,
        z: Callable[[Array], tuple[float, Array, Array]],
        radius: float = 1.0,
        barrier: Barrier | None = None,
        k: float = 1.0,
        name: str | None = None,
    ) -> None:
        super().__init__(nv, name)
        if not (np.isfinite(radius) and radius > 0.0 and np.isfinite(k) and k > 0.0):
            raise ConfigurationError(f"map {self.name!r}: need radius > 0 and k > 0; got r={radius!r}, k={k!r}")
        self.z, self.radius, self.k = z, float(radius), float(k)
        self.barrier = barrier if barrier is not None else Atanh()
        self.proper = bool(self.barrier.proper)

    def _phi(self, q: Array) -> tuple[float, float, float, Array, Array]:
        z, dz, ddz = self.z(q)
        p, p1, p2 = self.barrier.derivatives(z / self.radius)
        r = self.radius
        return float(p), float(p1) / r, float(p2) / (r * r), np.asarray(dz, float), np.asarray(ddz, float)

    def inside(self, q: Array, t: float = 0.0) -> bool:
        return bool(abs(self.z(q)[0]) < self.radius)

    def value(self, q: Array, t: float = 0.0) -> float:
        return self.k * self._phi(q)[0]

    def gradient(self, q: Array, t: float = 0.0) -> Array:
        _, p1, _, dz, _ = self._phi(q)
        return self.k * p1 * dz

    def hessian(self, q: Array, t: float = 0.0) -> Array:
        _, p1, p2, dz, ddz = self._phi(q)
        return self.k * (p2 * np.outer(dz, dz) + p1 * ddz)


class LogOutsideDisk(ProperMap):
    r"""The disk-obstacle map :math:`f = k \ln(|q_{ij} - c|^2/\rho^2 - 1)`.

    Its region is the outside of the disk of radius :math:`\rho` centred at :math:`c` in the plane
    of coordinates ``(i, j)``.

    With ``inside_disk=True`` the region is the open disk and
    :math:`f = k\ln(1 - |q_{ij} - c|^2/\rho^2)`.
    """

    def __init__(
        self,
        nv: int = 2,
        indices: tuple[int, int] = (0, 1),
        center: Sequence[float] = (0.0, 0.0),
        radius: float = 1.0,
        k: float = 1.0,
        inside_disk: bool = False,
        name: str | None = None,
    ) -> None:
        super().__init__(nv, name)
        if len(indices) != 2 or not all(0 <= int(i) < self.nv for i in indices) or indices[0] == indices[1]:
            raise ConfigurationError(f"map {self.name!r}: indices must be two distinct coordinates; got {indices!r}")
        if not (np.isfinite(radius) and radius > 0.0 and np.isfinite(k) and k > 0.0):
            raise ConfigurationError(f"map {self.name!r}: need radius > 0 and k > 0")
        self.idx = np.array([int(i) for i in indices])
        self.center = np.array(center, dtype=float)
        self.radius, self.k, self.sign = float(radius), float(k), (-1.0 if inside_disk else 1.0)

    def _w(self, q: Array) -> tuple[float, Array]:
        d = (q[self.idx] - self.center) / self.radius
        return self.sign * (float(d @ d) - 1.0), d

    def inside(self, q: Array, t: float = 0.0) -> bool:
        return self._w(q)[0] > 0.0

    def value(self, q: Array, t: float = 0.0) -> float:
        return self.k * float(np.log(self._w(q)[0]))

    def gradient(self, q: Array, t: float = 0.0) -> Array:
        w, d = self._w(q)
        out = np.zeros(self.nv)
        out[self.idx] = self.k * self.sign * 2.0 * d / (w * self.radius)
        return out

    def hessian(self, q: Array, t: float = 0.0) -> Array:
        w, d = self._w(q)
        r = self.radius
        block = self.k * (self.sign * 2.0 * np.eye(2) / (w * r * r) - 4.0 * np.outer(d, d) / (w * w * r * r))
        out = np.zeros((self.nv, self.nv))
        out[np.ix_(self.idx, self.idx)] = block
        return out


class MovingHalfPlane(ProperMap):
    r"""A time-varying landing map :math:`f(q, t) = k\ln(q_i - c(t))`.

    The floor moves as
    :math:`c(t) = c_0 + A\sin(\omega t)` (the paper's remark on time-dependent maps).

    Parameters
    ----------
    offset, amplitude:
        :math:`c_0` and :math:`A` [m].
    omega:
        :math:`\omega` [rad/s].
    """

    time_varying = True

    def __init__(
        self,
        nv: int,
        index: int,
        offset: float = 0.0,
        amplitude: float = 0.1,
        omega: float = 1.0,
        k: float = 1.0,
        name: str | None = None,
    ) -> None:
        super().__init__(nv, name)
        self.index, self.offset, self.amplitude, self.omega, self.k = (
            int(index),
            float(offset),
            float(amplitude),
            float(omega),
            float(k),
        )

    def floor(self, t: float) -> tuple[float, float, float]:
        r"""Return :math:`(c, \dot c, \ddot c)` at time ``t``."""
        s, c = np.sin(self.omega * t), np.cos(self.omega * t)
        a, w = self.amplitude, self.omega
        return self.offset + a * s, a * w * c, -a * w * w * s

    def inside(self, q: Array, t: float = 0.0) -> bool:
        return bool(q[self.index] > self.floor(t)[0])

    def value(self, q: Array, t: float = 0.0) -> float:
        return self.k * float(np.log(q[self.index] - self.floor(t)[0]))

    def gradient(self, q: Array, t: float = 0.0) -> Array:
        out = np.zeros(self.nv)
        out[self.index] = self.k / (q[self.index] - self.floor(t)[0])
        return out

    def hessian(self, q: Array, t: float = 0.0) -> Array:
        out = np.zeros((self.nv, self.nv))
        d = q[self.index] - self.floor(t)[0]
        out[self.index, self.index] = -self.k / (d * d)
        return out

    def time_derivatives(self, q: Array, t: float = 0.0) -> tuple[float, Array, float]:
        c, cd, cdd = self.floor(t)
        d = q[self.index] - c
        g_t = np.zeros(self.nv)
        g_t[self.index] = self.k * cd / (d * d)
        return -self.k * cd / d, g_t, self.k * (-cdd / d - cd * cd / (d * d))


class BoxBarrier:
    """Factory: one :class:`StripBarrier` per coordinate of a box ``lower < q < upper``."""

    @staticmethod
    def maps(lower: Sequence[float], upper: Sequence[float], barrier: Barrier | None = None, k: float = 1.0) -> MapSet:
        """Return the :class:`MapSet` of the box (the paper's square for ``(0, 0)``–``(1, 1)``)."""
        nv = len(lower)
        if len(upper) != nv:
            raise ConfigurationError(f"lower and upper must have the same length; got {nv} and {len(upper)}")
        return MapSet([StripBarrier(nv, i, lower[i], upper[i], barrier, k, name=f"box[{i}]") for i in range(nv)])


class MapSet:
    r"""Several maps :math:`F = (f_1, \dots, f_p)` on the same configuration space.

    Parameters
    ----------
    maps:
        The maps; all must have the same ``nv``.
    """

    def __init__(self, maps: Iterable[ProperMap] = ()) -> None:
        self.maps: list[ProperMap] = list(maps)
        sizes = {m.nv for m in self.maps}
        if len(sizes) > 1:
            raise ConfigurationError(f"maps have different nv: {sorted(sizes)}")
        for m in self.maps:
            if not isinstance(m, ProperMap):
                raise ConfigurationError(f"{m!r} is not a ProperMap")

    def __len__(self) -> int:
        return len(self.maps)

    def __iter__(self):  # type: ignore[no-untyped-def]
        return iter(self.maps)

    @property
    def proper(self) -> bool:
        """Whether every map is proper."""
        return all(m.proper for m in self.maps)

    def values(self, q: Array, t: float = 0.0) -> Array:
        """Return :math:`F(q, t)`, shape ``(p,)``."""
        return np.array([m.value(q, t) for m in self.maps])

    def jacobian(self, q: Array, t: float = 0.0, nv: int | None = None) -> Array:
        r"""Return :math:`J = \partial F/\partial q`, shape ``(p, nv)``."""
        if not self.maps:
            return np.zeros((0, nv if nv is not None else q.shape[0]))
        return np.array([m.gradient(q, t) for m in self.maps])

    def drift(self, q: Array, v: Array, t: float = 0.0) -> Array:
        r"""Return :math:`\dot J \dot q` (plus the time terms), shape ``(p,)``."""
        return np.array([m.drift(q, v, t) for m in self.maps])

    def rates(self, q: Array, v: Array, t: float = 0.0) -> Array:
        r"""Return :math:`\dot F`, shape ``(p,)``."""
        return np.array([m.rate(q, v, t) for m in self.maps])

    def outside(self, q: Array, t: float = 0.0) -> list[str]:
        """Return the names of the maps whose region does not contain ``q``."""
        return [m.name for m in self.maps if not m.inside(q, t)]
