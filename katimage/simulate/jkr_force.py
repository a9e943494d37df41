"""JKR contact force for a given overlap, solved robustly on the stable branch.

Normalised units are those of :mod:`katimage.physics.jkr` (Eq. 2-3 of the KAT paper):
overlap ``delta_bar``, force ``P_bar`` (compression positive), energy ``U_bar``. With
``u = sqrt(a / a*)``, ``a* = (3 pi Gamma R^2 / K)^(1/3)`` (so that P1 = u^6), the
parametric relations Eq. 7-8 read::

    delta(u) = 3 u^4 - sqrt(8) u          P(u) = u^6 - sqrt(2) u^3

The stable (displacement-controlled) branch is ``u >= u_D``, ``u_D = (sqrt(8)/12)^(1/3)``,
where ``d delta / du = 12 u^3 - sqrt(8) >= 0``. On it, ``f(u) = delta(u) - delta`` is
increasing and convex (``f'' = 36 u^2 > 0``, ``f''' > 0``, ``f'''' > 0``), so

* ``u_q = u_D + sqrt(2 (delta - delta_D) / f''(u_D))`` is an upper bound of the root
  (the Taylor series of ``f`` about ``u_D`` has only non-negative terms beyond the
  quadratic one), and so is ``max(1, (delta / (3 - sqrt 8))^(1/4))``;
* Newton's method started above the root of an increasing convex function decreases
  monotonically to it: it can never jump to the unstable branch ``u < u_D``.

Iterations stop on the residual ``|f(u)|`` (the root is ill-conditioned next to the
snap-off point D, where ``f'(u_D) = 0``; the force, not ``u``, is what must be
accurate there) and are capped.

Time is normalised by ``tau = sqrt(m delta_unit / force_unit)``, so that the equation of
motion of a sphere of mass ``m`` is ``delta_bar'' = -P_bar(delta_bar)`` and the kinetic
energy is ``v_bar^2 / 2`` in units of ``U_bar``: one normalised simulation serves every
material, size, Gamma and velocity (only ``T / U_bar`` matters, plus the damping and the
break point).

References
----------
.. [1] K. L. Johnson, K. Kendall, A. D. Roberts, Proc. R. Soc. Lond. A 324 (1971) 301.
.. [2] K. L. Johnson, H. M. Pollock, J. Adhesion Sci. Technol. 8 (1994) 1323.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import integrate, special

from katimage._validate import positive
from katimage.physics.jkr import delta_unit_m, energy_unit_J, force_unit_N, special_point

__all__ = [
    "U_D",
    "stable_u",
    "jkr_force_bar",
    "jkr_energy_bar",
    "damping_stiffness_bar",
    "jkr_force_N",
    "equilibrium_delta_bar",
    "contact_time_bar",
    "hertz_contact_time_bar",
    "time_unit_s",
    "velocity_unit_m_s",
    "mass_kg",
]

_S8 = math.sqrt(8.0)
_S2 = math.sqrt(2.0)
#: u at the snap-off point D (minimum overlap), from d delta / du = 0.
U_D = (_S8 / 12.0) ** (1.0 / 3.0)
_DELTA_D = 3.0 * U_D**4 - _S8 * U_D
_F2_D = 36.0 * U_D**2  # f''(u_D)
_MAX_ITER = 60
_EPS = float(np.finfo(float).eps)


def stable_u(delta_bar, *, max_iter: int = _MAX_ITER):
    """``u = sqrt(a / a*)`` on the stable JKR branch for normalised overlaps.

    Parameters
    ----------
    delta_bar : float or (N,) ndarray
        Normalised overlap. Values below ``delta_D`` (no stable contact) return ``u_D``.
    max_iter : int, optional
        Cap on Newton iterations (the monotone iteration converges in < 10 in practice).

    Returns
    -------
    float or (N,) ndarray
        The root ``u >= u_D`` of ``3 u^4 - sqrt(8) u = delta_bar``.

    Examples
    --------
    >>> round(float(stable_u(0.0)) ** 6, 12)  # point O: P1 = 8/9
    0.888888888889
    """
    if np.ndim(delta_bar) == 0:  # the adaptive integrator's right-hand side: plain floats
        return _stable_u_scalar(float(delta_bar), max_iter)
    d = np.asarray(delta_bar, dtype=np.float64)
    dd = np.maximum(d - _DELTA_D, 0.0)
    u = np.minimum(U_D + np.sqrt(2.0 * dd / _F2_D), np.maximum(1.0, (np.maximum(d, 0.0) / (3.0 - _S8)) ** 0.25))
    tol = 8.0 * _EPS * (np.abs(d) + 3.0 * u**4 + _S8 * u)
    for _ in range(max_iter):
        f = 3.0 * u**4 - _S8 * u - d
        active = f > tol  # from above: f >= 0 up to round-off
        if not np.any(active):
            break
        fp = 12.0 * u**3 - _S8
        with np.errstate(divide="ignore", invalid="ignore"):
            step = np.where(active & (fp > 0), f / fp, 0.0)
        u = np.maximum(u - step, U_D)
    return u[()] if u.ndim == 0 else u


def _stable_u_scalar(d: float, max_iter: int) -> float:
    """:func:`stable_u` for one float (same bound, iteration and stop; ~20x faster)."""
    u = min(U_D + math.sqrt(2.0 * max(d - _DELTA_D, 0.0) / _F2_D), max(1.0, (max(d, 0.0) / (3.0 - _S8)) ** 0.25))
    tol = 8.0 * _EPS * (abs(d) + 3.0 * u**4 + _S8 * u)
    for _ in range(max_iter):
        f = 3.0 * u**4 - _S8 * u - d
        fp = 12.0 * u**3 - _S8
        if f <= tol or fp <= 0.0:
            break
        u = max(u - f / fp, U_D)
    return u


def jkr_force_bar(delta_bar):
    """Normalised JKR force ``P_bar = u^6 - sqrt(2) u^3`` (compression positive) and ``u``.

    Returns
    -------
    (P, u) : tuple of float or (N,) ndarray
    """
    u = stable_u(delta_bar)
    u3 = u**3
    return u3 * u3 - _S2 * u3, u


def jkr_energy_bar(u):
    """Normalised internal energy U_I (Eq. 6) as a function of ``u``: 1.2 u^10 + u^4 - 2 sqrt(2) u^7."""
    u = np.asarray(u, dtype=np.float64)
    return 1.2 * u**10 + u**4 - 2.0 * _S2 * u**7


def damping_stiffness_bar(u):
    """Normalised contact stiffness used by the damping, ``k_n = 2 E* a`` -> ``u^2 / 2``.

    ``2 E* a`` is the Hertz tangent stiffness ``dF/d delta`` at contact radius ``a``
    (``K a delta_unit / force_unit = a / (3 a*)`` and ``2 E* = 3 K / 2``); for JKR it is
    the stiffness the Hertz-Mindlin damping of DEM codes (EDEM JKR V2) evaluates with the
    actual contact radius.
    """
    return 0.5 * u * u


def jkr_force_N(delta_m, R_m, K_Pa, gamma_J_m2):
    """Contact force [N] (compression positive) for an overlap ``delta_m`` [m].

    Parameters
    ----------
    delta_m : float or (N,) ndarray
        Overlap [m] (negative = separation inside the JKR neck).
    R_m, K_Pa : float
        Sphere radius [m] and the elastic constant K of Eq. 4 [Pa].
    gamma_J_m2 : float
        Adhesive energy [J/m2]; 0 gives the pure Hertz force ``K sqrt(R) delta^(3/2)``
        (0 for ``delta <= 0``).

    Returns
    -------
    float or (N,) ndarray
        Force on the stable JKR branch; below the snap-off overlap ``delta_D`` the contact
        does not exist and the force is 0.

    Examples
    --------
    >>> from katimage.physics.jkr import delta_unit_m, force_unit_N
    >>> g, R, K = 17.53, 23e-6, 4.334e9
    >>> round(float(jkr_force_N(0.0, R, K, g) / force_unit_N(g, R)), 12)  # -8/9 of pull-off
    -0.444444444444
    """
    R = positive("R_m", R_m)
    K = positive("K_Pa", K_Pa)
    g = positive("gamma_J_m2", gamma_J_m2, allow_zero=True)
    d = np.asarray(delta_m, dtype=np.float64)
    if g == 0.0:
        f = K * math.sqrt(R) * np.maximum(d, 0.0) ** 1.5
    else:
        db = d / delta_unit_m(g, R, K)
        p, _ = jkr_force_bar(db)
        f = np.where(db >= _DELTA_D, p * force_unit_N(g, R), 0.0)
    return f[()] if f.ndim == 0 else f


def equilibrium_delta_bar(g_bar=0.0):
    """Equilibrium overlap on the stable branch under an outward load ``g_bar`` (P = -g_bar).

    ``u^6 - sqrt(2) u^3 = -g_bar`` is a quadratic in ``s = u^3``; the stable root is the
    larger one. ``g_bar = 0`` gives point C (``delta_C = 2^(2/3)``). Requires
    ``g_bar < 1/2`` (the pull-off force).
    """
    g = np.asarray(g_bar, dtype=np.float64)
    if np.any(g >= 0.5) or np.any(g < 0):
        raise ValueError(f"outward load g_bar = {g_bar!r} must be in [0, 1/2) (pull-off force)")
    s = (_S2 + np.sqrt(2.0 - 4.0 * g)) / 2.0
    u = np.cbrt(s)
    d = 3.0 * u**4 - _S8 * u
    return d[()] if d.ndim == 0 else d


@lru_cache(maxsize=None)
def contact_time_bar(break_at: str = "D") -> float:
    """``T_C``: contact (detachment) time of the critical KAT excursion, C -> break point.

    The undamped sphere leaving C with exactly the barrier energy reaches the break point
    with zero speed after ``T_C = int dx / sqrt(2 (U_break - U_I(x)))``; in ``u`` (``dx =
    (12 u^3 - sqrt 8) du``) the integrand is finite at D and integrable at E, O, so adaptive quadrature (after
    ``u = u_b + s^2``) is accurate to round-off. This is the detachment time ``t_d`` of a particle of critical size
    (the paper's Eq. 16-17 estimate it as half the Hertz impact duration, Eq. 15), the
    time scale of the whole excursion, and the base of the default Verlet step.

    Parameters
    ----------
    break_at : {"D", "E", "O"}, optional

    Returns
    -------
    float
        Normalised time (3.74 for D).
    """
    if break_at not in ("D", "E", "O"):
        raise ValueError(f"break_at = {break_at!r}: choose D, E or O")
    ub = special_point(break_at)
    u_b, u_c = ub.p1 ** (1.0 / 6.0), special_point("C").p1 ** (1.0 / 6.0)

    def integrand(u):
        gap = max(ub.u - float(jkr_energy_bar(u)), 0.0)
        return (12.0 * u**3 - _S8) / math.sqrt(2.0 * gap) if gap > 0 else 0.0

    # u = u_b + s^2 removes the inverse-square-root singularity of E and O (finite force
    # there); at D the integrand is finite either way.
    value, _ = integrate.quad(
        lambda s: 2.0 * s * integrand(u_b + s * s), 0.0, math.sqrt(u_c - u_b), epsabs=0.0, epsrel=1e-10, limit=200
    )
    return float(value)


def hertz_contact_time_bar(v_bar):
    """``t_Hertz``: duration of an elastic Hertz impact at normalised speed ``v_bar``.

    In the normalised units the Hertz force is ``(delta/3)^(3/2)`` (``k = 3^(-3/2)``); the
    duration is ``2 (delta_max / v) I`` with ``delta_max = (5 v^2 / (4 k))^(2/5)`` and
    ``I = int_0^1 (1 - x^(5/2))^(-1/2) dx = (2/5) B(2/5, 1/2)``. (This is Eq. 15 with its
    constant computed exactly, 2.868 instead of the rounded 2.865.)
    """
    v = np.asarray(v_bar, dtype=np.float64)
    k = 3.0**-1.5
    integral = 0.4 * special.beta(0.4, 0.5)
    t = 2.0 * integral * (5.0 * v * v / (4.0 * k)) ** 0.4 / v
    return t[()] if t.ndim == 0 else t


def mass_kg(R_m, rho_kg_m3):
    """Mass of a sphere, 4/3 pi R^3 rho [kg]."""
    return 4.0 / 3.0 * math.pi * np.asarray(R_m, dtype=np.float64) ** 3 * rho_kg_m3


def velocity_unit_m_s(gamma_J_m2, R_m, K_Pa, rho_kg_m3):
    """Velocity unit ``sqrt(U_bar / m)`` [m/s]: a normalised speed ``v_bar`` is ``v / unit``."""
    return np.sqrt(energy_unit_J(gamma_J_m2, R_m, K_Pa) / mass_kg(R_m, rho_kg_m3))


def time_unit_s(gamma_J_m2, R_m, K_Pa, rho_kg_m3):
    """Time unit ``tau = delta_unit / velocity_unit`` [s]."""
    return delta_unit_m(gamma_J_m2, R_m, K_Pa) / velocity_unit_m_s(gamma_J_m2, R_m, K_Pa, rho_kg_m3)
