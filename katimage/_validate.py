"""Input validation shared by the public functions (one place, one wording)."""

from __future__ import annotations

import numpy as np

from katimage.errors import InputError


def positive(name: str, value, *, allow_zero: bool = False, fix: str = "") -> np.ndarray | float:
    """Check that ``value`` (scalar or array) is finite and > 0 (>= 0 with allow_zero).

    Returns the value as float (scalar) or float64 array. Raises :class:`InputError`
    naming the parameter, the value and, when given, the fix.
    """
    arr = np.asarray(value, dtype=np.float64)
    bad = ~np.isfinite(arr) | ((arr < 0) if allow_zero else (arr <= 0))
    if np.any(bad):
        first = arr[bad].flat[0] if arr.ndim else float(arr)
        need = "finite and >= 0" if allow_zero else "finite and > 0"
        tail = f"; {fix}" if fix else ""
        raise InputError(f"{name} = {first!r} must be {need}{tail}")
    return float(arr) if arr.ndim == 0 else arr


def poisson_ratio(name: str, value) -> float:
    """Check a Poisson ratio is finite and in the open interval (-1, 0.5)."""
    v = float(value)
    if not np.isfinite(v) or not (-1.0 < v < 0.5):
        raise InputError(f"{name} = {value!r} must lie in (-1, 0.5) (isotropic elastic solid)")
    return v
