"""Small Pinocchio helpers used across the package: the full mass matrix and its inverse
(Pinocchio fills only the upper triangle), and a model with scaled link inertias.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigurationError

Array = NDArray[np.float64]

__all__ = ["inverse_mass_matrix", "mass_matrix", "scale_inertias", "symmetric"]


def symmetric(upper: ArrayLike) -> Array:
    """The symmetric matrix whose upper triangle is that of ``upper`` (a new array)."""
    m = np.asarray(upper)
    return np.where(_upper_triangle(m.shape[-1]), m, m.T)


@cache
def _upper_triangle(n: int) -> NDArray[np.bool_]:
    """The mask of the upper triangle, diagonal included, of an ``(n, n)`` matrix."""
    mask = np.triu(np.ones((n, n), dtype=bool))
    mask.setflags(write=False)
    return mask


def mass_matrix(model: pin.Model, data: pin.Data, q: Array) -> Array:
    """:math:`M(q)`, ``(nv, nv)`` [kg·m²], by :func:`pinocchio.crba` (``data.M`` is left filled)."""
    pin.crba(model, data, q)
    return symmetric(data.M)


def inverse_mass_matrix(model: pin.Model, data: pin.Data, q: Array) -> Array:
    """:math:`M(q)^{-1}`, ``(nv, nv)``, by :func:`pinocchio.computeMinverse`."""
    return symmetric(pin.computeMinverse(model, data, q))


def scale_inertias(model: pin.Model, factors: ArrayLike) -> pin.Model:
    """A copy of ``model`` whose link masses and rotational inertias are multiplied by
    ``factors``: one number for every link, or one per joint ``(njoints - 1,)``.
    """
    f = np.asarray(factors, dtype=float)
    if f.ndim > 1 or (f.ndim == 1 and f.shape != (model.njoints - 1,)) or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ConfigurationError(
            f"inertia factors must be one positive number or {model.njoints - 1} (one per joint); got {f.tolist()}"
        )
    f = np.broadcast_to(f, (model.njoints - 1,))
    out = pin.Model(model)
    for i in range(1, out.njoints):
        inert = out.inertias[i]
        out.inertias[i] = pin.Inertia(inert.mass * float(f[i - 1]), inert.lever.copy(), inert.inertia * float(f[i - 1]))
    return out
