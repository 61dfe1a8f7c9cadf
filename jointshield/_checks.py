"""Shared input checks: real numbers and real numeric arrays, with typed errors."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .errors import ConfigurationError, JointShieldError


def real_number(value: object, what: str) -> float:
    """``value`` as a float, or a :class:`ConfigurationError` naming ``what``."""
    if isinstance(value, (str, bytes, bool, complex)) or value is None:
        raise ConfigurationError(f"{what} must be a real number; got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise ConfigurationError(f"{what} must be a real number; got {value!r}") from exc


def real_array(x: object, what: str, error: type[JointShieldError]) -> NDArray[np.float64]:
    """A float copy of ``x``; ``error`` (naming ``what``) for strings, complex or object arrays."""
    arr = np.asarray(x)
    if arr.dtype.kind not in "biuf":
        raise error(f"{what} must be a real numeric array; got dtype {arr.dtype} ({type(x).__name__})")
    return np.array(arr, dtype=float)
