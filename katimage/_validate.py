"""Input validation shared by the public functions (one place, one wording)."""

from __future__ import annotations

import math

import numpy as np

from katimage.errors import ConfigError, InputError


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


def finite_exp(name: str, log_value):
    """``exp(log_value)``, refusing results outside the float64 range.

    The physics evaluates power laws in logarithms; a result that would overflow to inf
    or underflow to 0 means inputs far outside any physical range (usually a unit
    mistake). Raises :class:`InputError` naming the quantity.
    """
    log_value = np.asarray(log_value, dtype=np.float64)
    # float64: exp overflows above ~709.78, and results below the smallest normal
    # (~2.2e-308, log ~ -708.4) lose precision.
    bad = ~np.isfinite(log_value) | (log_value > 709.0) | (log_value < -708.0)
    if np.any(bad):
        first = log_value[bad].flat[0] if log_value.ndim else float(log_value)
        raise InputError(
            f"{name} = exp({first:.4g}) is outside the floating-point range; "
            "check the inputs' units (SI: m, m/s, Pa, kg/m3, J/m2)"
        )
    out = np.exp(log_value)
    return float(out) if out.ndim == 0 else out


def check_number(name: str, value, *, lo=None, hi=None, lo_open=False, integer=False):
    """Check a configuration number (finite; optional bounds; whole) -> float or int.

    Raises :class:`ConfigError` naming the key and the value (for TOML tables).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{name} = {value!r}: expected a finite number")
    if integer and not float(value).is_integer():
        raise ConfigError(f"{name} = {value!r}: expected a whole number")
    if lo is not None and (value <= lo if lo_open else value < lo):
        raise ConfigError(f"{name} = {value!r} must be {'>' if lo_open else '>='} {lo}")
    if hi is not None and value > hi:
        raise ConfigError(f"{name} = {value!r} must be <= {hi}")
    return int(value) if integer else float(value)


#: Physical range of every calibrated quantity katimage accepts: name -> (low, high, unit, what).
#: Outside it a value is a unit mistake or a typo (1e300), never a measurement, and it is
#: refused before it can overflow in the physics (R and v: the tested envelope of the README).
PHYSICAL_RANGES = {
    "px_um": (1e-5, 1e4, "um/px", "pixel size (0.01 nm to 1 cm per pixel)"),
    "d_um": (2e-2, 2e4, "um", "particle diameter (R from 1e-8 to 1e-2 m)"),
    "a0_um": (1e-3, 1e4, "um", "contact radius"),
    "v_m_s": (1e-3, 1e3, "m/s", "impact velocity"),
    "wavelength_nm": (100.0, 2000.0, "nm", "illumination wavelength (UV to near infrared)"),
    "area_mm2": (1e-12, 1e8, "mm2", "imaged area"),
}


def physical_range_text(quantity: str) -> str:
    """``"[1e-05, 10000] um/px"``: the accepted range of a quantity, for messages and help."""
    lo, hi, unit, _ = PHYSICAL_RANGES[quantity]
    return f"[{lo:g}, {hi:g}] {unit}"


def in_physical_range(name: str, value, quantity: str, *, error=ConfigError, fix: str = "") -> float:
    """Check a calibrated number against :data:`PHYSICAL_RANGES` -> float.

    Parameters
    ----------
    name : str
        What the user wrote (``--px-um``, ``kat.toml [calibration] px_um``, ``file.tif: OME PhysicalSizeX``).
    value : float
    quantity : str
        Key of :data:`PHYSICAL_RANGES`.
    error : exception class
        Raised with one line naming ``name``, the value, the range and ``fix``.
    """
    lo, hi, unit, what = PHYSICAL_RANGES[quantity]
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise error(f"{name} = {value!r}: expected a number in {physical_range_text(quantity)} ({what})") from None
    if isinstance(value, bool) or not math.isfinite(v) or not (lo <= v <= hi):
        tail = f"; {fix}" if fix else ""
        raise error(f"{name} = {value!r} is outside the physical range {physical_range_text(quantity)} of the {what}"
                    f" (a unit mistake?){tail}")
    return v
