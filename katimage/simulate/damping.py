"""Viscous contact damping tied to a coefficient of restitution (Tsuji form, exact for Hertz).

The damping force is ``F_d = -alpha sqrt(m k_n) d delta/dt`` with ``k_n = 2 E* a`` the
Hertz tangent stiffness at the current contact radius ``a`` (Tsuji et al. 1992; the
Hertz-Mindlin damping of EDEM, LIGGGHTS, MFiX writes ``alpha = 2 sqrt(5/6) beta``,
``beta = ln e / sqrt(ln^2 e + pi^2)``, an approximation of the same relation).

For a pure Hertz impact, ``m x'' = -k x^(3/2) - alpha sqrt(m (3/2) k x^(1/2)) x'``, the
scaling ``x = L y``, ``t = T s`` with ``T^2 = m / (k L^(1/2))`` removes every parameter but
``alpha``: the restitution coefficient depends on ``alpha`` only (not on velocity, size or
material). :func:`hertz_restitution` integrates that dimensionless impact (DOP853, tight
tolerances, event at separation) and :func:`damping_coefficient` inverts it by a bracketed
root search, so a pure Hertz impact reproduces ``e`` exactly; ``e = 1`` gives exactly 0.

References
----------
.. [1] Y. Tsuji, T. Tanaka, T. Ishida, Powder Technol. 71 (1992) 239-250.
"""

from __future__ import annotations

import math
from functools import lru_cache

from scipy import integrate, optimize

from katimage.errors import InputError

__all__ = ["hertz_restitution", "damping_coefficient", "edem_damping_coefficient"]

_RTOL = 1e-12
_ATOL = 1e-14
#: integration horizon in units of sqrt(m / (k v^(1/2))) (the elastic contact lasts 3.2)
_T_MAX = 1000.0


def hertz_restitution(alpha: float) -> float:
    """Coefficient of restitution of a damped Hertz impact with damping coefficient ``alpha``.

    Parameters
    ----------
    alpha : float
        ``>= 0``; ``F_d = -alpha sqrt(m dF/d delta) d delta/dt``.

    Returns
    -------
    float
        ``e = |v_out| / v_in`` in [0, 1]; exactly 1 for ``alpha = 0``; 0 when the impact is
        overdamped (the sphere creeps back to ``x = 0`` as ``t^-4`` and never separates).
    """
    alpha = float(alpha)
    if not (alpha >= 0.0 and math.isfinite(alpha)):
        raise InputError(f"damping coefficient alpha = {alpha!r} must be finite and >= 0")
    if alpha == 0.0:
        return 1.0
    c = alpha * math.sqrt(1.5)

    def rhs(t, y):
        x = max(y[0], 0.0)
        return (y[1], -(x**1.5) - c * x**0.25 * y[1])

    def separated(t, y):
        return y[0]

    separated.terminal = True
    separated.direction = -1
    sol = integrate.solve_ivp(rhs, (0.0, _T_MAX), (0.0, 1.0), method="DOP853", rtol=_RTOL, atol=_ATOL, events=separated)
    if not sol.t_events[0].size:
        return 0.0  # overdamped: creeps towards x = 0 as t^-4, never separates
    return float(-sol.y_events[0][0][1])


@lru_cache(maxsize=256)
def damping_coefficient(restitution: float) -> float:
    """The damping coefficient ``alpha`` for which a Hertz impact has restitution ``e``.

    Parameters
    ----------
    restitution : float
        ``e`` in (0, 1]; 1 returns exactly 0 (no damping).

    Returns
    -------
    float
        ``alpha`` with ``hertz_restitution(alpha) = e`` (to ~1e-12; cached).

    Examples
    --------
    >>> round(hertz_restitution(damping_coefficient(0.5)), 9)
    0.5
    """
    e = float(restitution)
    if not (0.0 < e <= 1.0):
        raise InputError(f"restitution = {restitution!r} must be in (0, 1] (1 = no damping)")
    if e == 1.0:
        return 0.0
    hi = edem_damping_coefficient(e)
    while hertz_restitution(hi) > e:
        hi *= 1.25
        if hi > 1e3:
            raise InputError(f"restitution = {e!r} is too small to reach with viscous damping")
    return optimize.brentq(lambda a: hertz_restitution(a) - e, 0.0, hi, xtol=1e-14, rtol=1e-15)


def edem_damping_coefficient(restitution: float) -> float:
    """The approximate ``alpha = -2 sqrt(5/6) ln e / sqrt(ln^2 e + pi^2)`` of DEM codes.

    Provided to compare with codes that use it (EDEM Hertz-Mindlin and JKR V2, LIGGGHTS);
    it gives a Hertz restitution slightly different from ``e``.
    """
    e = float(restitution)
    if not (0.0 < e <= 1.0):
        raise InputError(f"restitution = {restitution!r} must be in (0, 1]")
    le = math.log(e)
    return -2.0 * math.sqrt(5.0 / 6.0) * le / math.sqrt(le * le + math.pi**2)
