"""Input validation shared by every module: each check raises a typed
:class:`~jointshield.errors.JointShieldError` that names the offending input and its value.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ConfigurationError, InvalidInputError, JointShieldError

Array = NDArray[np.float64]

__all__ = ["flag", "real_array", "real_number", "torque_rates", "vector", "whole_number"]


def real_number(value: object, what: str) -> float:
    """``value`` as a float, or a :class:`ConfigurationError` naming ``what``."""
    if isinstance(value, (str, bytes, bool, complex)) or value is None:
        raise ConfigurationError(f"{what} must be a real number; got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{what} must be a real number; got {value!r}") from exc


def real_array(x: object, what: str, error: type[JointShieldError]) -> Array:
    """A float copy of ``x``; ``error`` (naming ``what``) for strings, complex or object arrays."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        raise error(f"{what} must be a real numeric array; got dtype {arr.dtype} ({type(x).__name__})")
    return np.array(arr, dtype=float)


def vector(x: ArrayLike, n: int, what: str, error: type[JointShieldError] = InvalidInputError) -> Array:
    """A finite float copy of ``x`` of shape ``(n,)``, or ``error`` naming ``what`` (its shape,
    or the indices of its non-finite entries).
    """
    arr = real_array(x, what, error)
    if arr.shape != (n,):
        raise error(f"{what} must have shape ({n},); got {arr.shape}")
    if not math.isfinite(float(arr.sum())):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        if bad:  # a finite vector can still overflow its sum
            raise error(f"{what} has non-finite entries at indices {bad}")
    return arr


def torque_rates(value: ArrayLike, nv: int) -> Array:
    """A torque-rate limit as ``(nv,)`` [N·m/s]: a scalar or ``(nv,)``, each entry ``> 0``
    (``inf`` for none), or a :class:`ConfigurationError`.
    """
    r = real_array(value, "torque_rate", ConfigurationError)
    r = np.full(nv, float(r)) if r.ndim == 0 else r
    if r.shape != (nv,) or np.any(np.isnan(r)) or np.any(r <= 0.0):
        raise ConfigurationError(
            f"torque_rate must be > 0 [N·m/s] (inf for none), a scalar or shape ({nv},); got {r.tolist()}"
        )
    return r


def flag(value: object, what: str) -> bool:
    """``value`` as a bool, or a :class:`ConfigurationError` unless it is ``True`` or ``False``."""
    if not isinstance(value, (bool, np.bool_)):
        raise ConfigurationError(f"{what} must be True or False; got {value!r}")
    return bool(value)


def whole_number(value: object, what: str, minimum: int | None = None, unit: str = "") -> int:
    """``value`` as an int (not a bool), at least ``minimum`` when given, or a
    :class:`ConfigurationError` naming ``what`` (and ``unit``, e.g. "of control periods").
    """
    words = f"a whole number{' ' + unit if unit else ''}{f' >= {minimum}' if minimum is not None else ''}"
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigurationError(f"{what} must be {words}; got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigurationError(f"{what} must be {words}; got {value!r}")
    return int(value)
