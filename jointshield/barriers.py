r"""Barrier maps :math:`\varphi(s)` on the normalised joint coordinate :math:`s \in (-1, 1)`.

A joint with limits :math:`l < q < u` is mapped to :math:`s = (2q - u - l)/(u - l)`; the
shield's per-joint map is :math:`f(q) = k\,\varphi(s(q))`. The metric term that the shield
adds is :math:`f'(q)^2`, so what matters for the dynamics is :math:`\varphi'` and
:math:`\varphi''`.

A map is *proper* when :math:`|\varphi(s)| \to \infty` as :math:`|s| \to 1`. Only then is the
augmented metric :math:`M + df \otimes df` complete (Gordon's theorem), and only then can the
joint not reach its limit in finite time.

=============  ========  ==================================================================
family         proper    behaviour at the limit
=============  ========  ==================================================================
``Arcsin``     no        bounded by :math:`\pm\pi/2`; the joint can reach the limit in finite
                         time with zero speed (the limit holds only as ``<=``)
``Atanh``      yes       never reached; active everywhere in the range
``Log``        yes       :math:`-\log(1 - s^2)`, even; never reached; active everywhere
``Banded``     yes       exactly zero (value, first and second derivative) outside a band of
                         width ``width`` next to each limit, C² at the band edge, and a
                         :math:`-\log` tail: never reached; shaped so that an unpushed joint
                         decelerates smoothly (see :func:`band_envelope`)
=============  ========  ==================================================================
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigurationError

Array = NDArray[np.float64]

__all__ = ["Arcsin", "Atanh", "Banded", "Barrier", "Log", "band_envelope", "band_profile", "band_slopes"]


class Barrier(ABC):
    r"""A barrier family :math:`\varphi(s)` on :math:`s \in (-1, 1)`.

    Subclasses implement :meth:`derivatives`; inputs are arrays of any shape, evaluated
    elementwise. Behaviour for :math:`|s| \ge 1` is not defined by the map; the shield never
    evaluates a barrier there (see :class:`jointshield.Shield`).
    """

    #: Whether :math:`|\varphi| \to \infty` at :math:`|s| \to 1`.
    proper: bool = False
    #: Whether :math:`\varphi' = \varphi'' = 0` on a neighbourhood of :math:`s = 0`.
    banded: bool = False

    @abstractmethod
    def derivatives(self, s: ArrayLike) -> tuple[Array, Array, Array]:
        r"""Return :math:`(\varphi(s), \varphi'(s), \varphi''(s))`, each the shape of ``s``."""

    def value(self, s: ArrayLike) -> Array:
        r"""Return :math:`\varphi(s)`."""
        return self.derivatives(s)[0]

    def active(self, s: ArrayLike) -> NDArray[np.bool_]:
        """Return where the barrier's derivatives are not identically zero."""
        return np.ones(np.shape(s), dtype=bool)

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class Arcsin(Barrier):
    r""":math:`\varphi(s) = \arcsin(s)`, the paper's choice. **Not proper**: bounded by
    :math:`\pm\pi/2`, so the augmented metric is not complete and a joint can reach its limit in
    finite time (with zero speed) and turn back.
    """

    proper = False

    def derivatives(self, s: ArrayLike) -> tuple[Array, Array, Array]:
        s = np.asarray(s, dtype=float)
        r = 1.0 - s * s
        d1 = 1.0 / np.sqrt(r)
        return np.arcsin(s), d1, s * d1 / r


class Atanh(Barrier):
    r""":math:`\varphi(s) = \operatorname{atanh}(s)`. Proper: the limit is never reached."""

    proper = True

    def derivatives(self, s: ArrayLike) -> tuple[Array, Array, Array]:
        s = np.asarray(s, dtype=float)
        r = 1.0 - s * s
        return np.arctanh(s), 1.0 / r, 2.0 * s / (r * r)


class Log(Barrier):
    r""":math:`\varphi(s) = -\log(1 - s^2)`, even in :math:`s`. Proper: the limit is never
    reached.
    """

    proper = True

    def derivatives(self, s: ArrayLike) -> tuple[Array, Array, Array]:
        s = np.asarray(s, dtype=float)
        r = 1.0 - s * s
        return -np.log(r), 2.0 * s / r, 2.0 * (1.0 + s * s) / (r * r)


_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)
_TAIL = 1.0 / np.sqrt(6.0)


def band_envelope(sigma: ArrayLike) -> Array:
    r"""The band's kinetic-energy envelope :math:`\psi(\sigma) = 1 - 4\sigma^3 + 3\sigma^4`
    on :math:`\sigma \in [0, 1]` (1 before the band, 0 at the limit).

    With the metric term :math:`f'^2 = m\,w(\sigma)`, :math:`w = (1-\psi)/\psi`, a joint of
    inertia :math:`m` that enters the band at speed :math:`v_0` and is not pushed keeps
    :math:`v^2 = v_0^2\,\psi(\sigma)`: it decelerates smoothly and stops at the limit only
    asymptotically. :math:`\max|\psi'| = 16/9` (at :math:`\sigma = 2/3`), so the largest
    deceleration is :math:`\tfrac{16}{9}\,v_0^2/(2b)` for a band of width :math:`b`.
    """
    x = np.clip(np.asarray(sigma, dtype=float), 0.0, 1.0)
    return 1.0 - x * x * x * (4.0 - 3.0 * x)


def band_slopes(sigma: ArrayLike) -> tuple[Array, Array]:
    r""":math:`(P'(\sigma), P''(\sigma))` of :func:`band_profile` alone, without the quadrature
    for :math:`P` (the shield's per-step path).
    """
    x = np.maximum(np.asarray(sigma, dtype=float), 0.0)
    r = 1.0 - x
    quad = 1.0 + x * (2.0 + 3.0 * x)
    root = np.sqrt(4.0 - 3.0 * x)
    sq = np.sqrt(x)
    sqq = np.sqrt(quad)
    return x * sq * root / (r * sqq), 6.0 * sq / (r * r * quad * sqq * root)


def band_profile(sigma: ArrayLike) -> tuple[Array, Array, Array]:
    r"""The band profile :math:`P(\sigma)` on the depth :math:`\sigma \in [0, 1)` into a band.

    :math:`P'(\sigma) = \sqrt{w(\sigma)}` with :math:`w = (1-\psi)/\psi` and the envelope
    :math:`\psi` of :func:`band_envelope`:

    .. math::

        P'(\sigma) = \frac{\sigma^{3/2}\sqrt{4-3\sigma}}{(1-\sigma)\sqrt{1+2\sigma+3\sigma^2}},
        \qquad
        P''(\sigma) = \frac{6\sqrt{\sigma}}
        {(1-\sigma)^2 (1+2\sigma+3\sigma^2)^{3/2} \sqrt{4-3\sigma}},

    and :math:`P = \int_0^\sigma P'` (24-point Gauss–Legendre in :math:`u = \sqrt\sigma` after
    removing the :math:`-\log` tail, accurate to about 1e-11). :math:`P = P' = P'' = 0` at
    :math:`\sigma = 0` (a C² join to zero), and :math:`P \sim -\log(1-\sigma)/\sqrt6` at
    :math:`\sigma \to 1` (proper). Negative depths give zeros.
    """
    x = np.maximum(np.asarray(sigma, dtype=float), 0.0)
    p1, p2 = band_slopes(x)
    sq = np.sqrt(x)
    u = sq[..., None] * 0.5 * (_GL_X + 1.0)
    u2 = u * u
    integrand = 2.0 * u2 * u2 * np.sqrt((4.0 - 3.0 * u2) / (1.0 + 2.0 * u2 + 3.0 * u2 * u2)) / (1.0 - u2)
    integrand -= _TAIL / (1.0 - u)
    p = 0.5 * sq * (integrand @ _GL_W) - _TAIL * np.log1p(-sq)
    return p, p1, p2


class Banded(Barrier):
    r"""A proper barrier that is exactly zero away from the limits.

    With band width :math:`\beta \in (0, 1]` in :math:`s` units and the depth
    :math:`\sigma = (|s| - (1-\beta))/\beta`,

    .. math::

        \varphi(s) = \beta\,P(\sigma), \qquad \varphi'(s) = \operatorname{sign}(s)\,P'(\sigma),
        \qquad \varphi''(s) = P''(\sigma)/\beta,

    with :math:`P` from :func:`band_profile`. Outside the bands (:math:`|s| \le 1-\beta`) all
    three vanish, so a shield built on it is exactly transparent there.

    Parameters
    ----------
    width:
        Band width :math:`\beta` as a share of the half range, in ``(0, 1]``; a scalar or one
        value per joint.
    """

    proper = True
    banded = True

    def __init__(self, width: ArrayLike = 0.2) -> None:
        w = np.asarray(width, dtype=float)
        if not np.all(np.isfinite(w)) or np.any(w <= 0.0) or np.any(w > 1.0):
            raise ConfigurationError(f"band width must lie in (0, 1]; got {width!r}")
        self.width = w

    def derivatives(self, s: ArrayLike) -> tuple[Array, Array, Array]:
        s = np.asarray(s, dtype=float)
        sigma = (np.abs(s) - (1.0 - self.width)) / self.width
        p, p1, p2 = band_profile(sigma)
        return self.width * p, np.sign(s) * p1, p2 / self.width

    def active(self, s: ArrayLike) -> NDArray[np.bool_]:
        return np.asarray(np.abs(np.asarray(s, dtype=float)) > 1.0 - self.width)

    def __repr__(self) -> str:
        return f"Banded(width={self.width.tolist()!r})"
