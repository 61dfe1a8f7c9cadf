r"""The per-joint barrier maps of a shield, :math:`f_i(q_i) = k_i\,\varphi(s_i)`, and their
derivatives on the limited DoFs.

A :class:`~jointshield.barriers.Banded` barrier is evaluated in the band's own depth
:math:`\sigma` (only the slopes per step, the value on demand, which costs a quadrature);
any other family through :meth:`~jointshield.barriers.Barrier.derivatives` on the normalised
coordinate :math:`s`. Both are frozen at the depth ``SIGMA_MAX``, where the recovery takes over.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..barriers import Banded, Barrier, band_profile, band_slopes
from .parameters import SIGMA_MAX

Array = NDArray[np.float64]

__all__ = ["BarrierTerms"]


class BarrierTerms:
    r"""The maps of the limited DoFs, ``(n_limited,)`` arrays throughout.

    With the held range's centre :math:`c`, half-width :math:`h`, band :math:`b` and strength
    :math:`\kappa\sqrt{m}` (``strength``), :math:`s = (q - c)/h` and
    :math:`f' = \kappa\sqrt{m}\,\varphi'(s)`, so that :math:`f'^2 = \kappa^2 m\,\varphi'^2`.

    Parameters
    ----------
    barrier:
        The barrier family; a :class:`~jointshield.barriers.Banded` one takes the band path.
    center, halfrange, band:
        Centre and half-width of the held range, and the band width [rad].
    strength:
        :math:`\kappa\sqrt{M_{ii,max}}` [√(kg·m²)].
    """

    def __init__(self, barrier: Barrier, center: Array, halfrange: Array, band: Array, strength: Array) -> None:
        self.barrier = barrier
        self.banded = isinstance(barrier, Banded)
        self.center = center
        self.halfrange = halfrange
        self.band = band
        self.inner = halfrange - band  # half-width of the region where no band is active
        self.strength = strength
        self.scale = strength * halfrange  # k in f = k φ(s)
        self._smax = 1.0 - (1.0 - SIGMA_MAX) * np.min(band / halfrange)

    def depth(self, ql: Array) -> Array:
        r"""Depth :math:`\sigma` into the nearest band: ``<= 0`` outside, 1 at the held range's
        edge, ``> 1`` beyond it.
        """
        return (np.abs(ql - self.center) - self.inner) / self.band

    def slopes(self, ql: Array, sig: Array) -> tuple[Array, Array]:
        r""":math:`(f', f'')` at positions ``ql`` of depth ``sig`` (from :meth:`depth`)."""
        if self.banded:
            p1, p2 = band_slopes(np.minimum(sig, SIGMA_MAX))
            return self.strength * np.sign(ql - self.center) * p1, self.strength * p2 / self.band
        _, p1, p2 = self.barrier.derivatives(self._s(ql))
        return self.strength * p1, self.strength * p2 / self.halfrange

    def values(self, ql: Array) -> tuple[Array, Array, Array]:
        r""":math:`(f, f', f'')` at positions ``ql``."""
        if self.banded:
            sig = np.minimum(self.depth(ql), SIGMA_MAX)
            f1, f2 = self.slopes(ql, sig)
            return self.scale * self.band / self.halfrange * band_profile(sig)[0], f1, f2
        p, p1, p2 = self.barrier.derivatives(self._s(ql))
        return self.scale * p, self.strength * p1, self.strength * p2 / self.halfrange

    def _s(self, ql: Array) -> Array:
        return np.clip((ql - self.center) / self.halfrange, -self._smax, self._smax)
