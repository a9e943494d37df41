"""Johnson-Pollock normalised JKR sphere-on-flat model (Eq. 2-3, 6-8 of the KAT paper).

All quantities here are dimensionless unless a function says otherwise. The
normalisation (Eq. 2-3) uses the adhesive energy ``Gamma`` [J/m2], the sphere radius
``R`` [m] and the elastic constant ``K`` [Pa] of Eq. 4::

    delta_bar = delta / (pi^2 Gamma^2 R / (3 K^2))^(1/3)
    P_bar     = P / (3 pi Gamma R)
    U_bar     = U / (9 pi^5 Gamma^5 R^4 / K^2)^(1/3)

The special points of the loading curve (C: equilibrium at zero load, D: minimum
overlap, E: maximum tensile force, O: zero overlap on the stable branch) are *computed*
here by root finding / minimisation of Eq. 6-8 and cached, never typed in.

References
----------
.. [1] K. L. Johnson, H. M. Pollock, "The role of adhesion in the impact of elastic
   spheres", J. Adhesion Sci. Technol. 8 (1994) 1323-1332.
.. [2] Pedrolli et al., "Estimation of mesoscale surface energy in the kinetic adhesion
   test", Powder Technology (2024), Eq. 2-10.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import optimize

from katimage._validate import finite_exp, positive

__all__ = [
    "SpecialPoint",
    "apparent_load_from_radius",
    "delta_unit_m",
    "energy_unit_J",
    "force_unit_N",
    "internal_energy",
    "load",
    "overlap",
    "special_point",
    "barrier",
]


def internal_energy(p1):
    """Normalised internal energy U_I(P1), Eq. 6.

    Parameters
    ----------
    p1 : float or ndarray
        Normalised apparent Hertz load P1 = (K/R) a^3 / (3 pi Gamma R), >= 0.

    Returns
    -------
    float or ndarray
        U_I = (6/5 P1^2 + P1 - (2 P1)^(3/2)) / P1^(1/3), in units of U_bar (Eq. 3).
        U_I(0) = 0 (limit).
    """
    p1 = np.asarray(positive("p1", p1, allow_zero=True))
    # P1^(2/3) (6/5 P1 + 1) - 2^(3/2) P1^(7/6): the same as Eq. 6, finite at P1 = 0.
    u = np.cbrt(p1) ** 2 * (1.2 * p1 + 1.0) - 2.0 ** 1.5 * p1 ** (7.0 / 6.0)
    return u[()] if u.ndim == 0 else u


def overlap(p1):
    """Normalised overlap delta(P1), Eq. 7: (3 P1 - sqrt(8 P1)) / P1^(1/3).

    Parameters
    ----------
    p1 : float or ndarray
        Normalised apparent Hertz load, >= 0.

    Returns
    -------
    float or ndarray
        Normalised overlap (positive = indentation), 0 at P1 = 0 (limit).
    """
    p1 = np.asarray(positive("p1", p1, allow_zero=True))
    d = 3.0 * p1 ** (2.0 / 3.0) - math.sqrt(8.0) * p1 ** (1.0 / 6.0)
    return d[()] if d.ndim == 0 else d


def load(p1):
    """Normalised external load P(P1) = P1 - sqrt(2 P1), Eq. 8 (tension negative)."""
    p1 = np.asarray(positive("p1", p1, allow_zero=True))
    p = p1 - np.sqrt(2.0 * p1)
    return p[()] if p.ndim == 0 else p


def apparent_load_from_radius(a_m, gamma_J_m2, R_m, K_Pa):
    """Normalised apparent Hertz load P1 for a contact radius ``a_m``: (K/R) a^3 / (3 pi Gamma R)."""
    a_m = positive("a_m", a_m, allow_zero=True)
    gamma_J_m2, R_m, K_Pa = positive("gamma_J_m2", gamma_J_m2), positive("R_m", R_m), positive("K_Pa", K_Pa)
    return (K_Pa / R_m) * a_m**3 / (3.0 * math.pi * gamma_J_m2 * R_m)


def delta_unit_m(gamma_J_m2, R_m, K_Pa):
    """Overlap unit of Eq. 2: (pi^2 Gamma^2 R / (3 K^2))^(1/3) [m]."""
    gamma_J_m2, R_m, K_Pa = positive("gamma_J_m2", gamma_J_m2), positive("R_m", R_m), positive("K_Pa", K_Pa)
    return np.cbrt(math.pi**2 * gamma_J_m2**2 * R_m / (3.0 * K_Pa**2))


def force_unit_N(gamma_J_m2, R_m):
    """Force unit of Eq. 2: 3 pi Gamma R [N]."""
    gamma_J_m2, R_m = positive("gamma_J_m2", gamma_J_m2), positive("R_m", R_m)
    return 3.0 * math.pi * gamma_J_m2 * R_m


def energy_unit_J(gamma_J_m2, R_m, K_Pa):
    """Energy unit U_bar of Eq. 3: (9 pi^5 Gamma^5 R^4 / K^2)^(1/3) [J].

    Evaluated in logarithms so that extreme magnitudes neither overflow nor underflow.
    """
    g = positive("gamma_J_m2", gamma_J_m2)
    r = positive("R_m", R_m)
    k = positive("K_Pa", K_Pa)
    log_u = (math.log(9.0) + 5 * math.log(math.pi) + 5 * np.log(g) + 4 * np.log(r) - 2 * np.log(k)) / 3.0
    return finite_exp("U_bar [J]", log_u)


@dataclass(frozen=True)
class SpecialPoint:
    """A special point of the normalised JKR curve.

    Attributes
    ----------
    label : str
        "C", "D", "E" or "O".
    p1 : float
        Normalised apparent Hertz load there.
    delta : float
        Normalised overlap, Eq. 7.
    u : float
        Normalised internal energy, Eq. 6.
    p : float
        Normalised external load, Eq. 8.
    """

    label: str
    p1: float
    delta: float
    u: float
    p: float


def _point(label: str, p1: float) -> SpecialPoint:
    return SpecialPoint(label, float(p1), float(overlap(p1)), float(internal_energy(p1)), float(load(p1)))


@lru_cache(maxsize=None)
def special_point(label: str) -> SpecialPoint:
    """A special point of the JKR curve, computed from Eq. 6-8 (cached).

    Parameters
    ----------
    label : {"C", "D", "E", "O"}
        C: minimum of U_I (equilibrium at zero load, P1 = 2).
        D: minimum of delta (last contact before snap-off, P1 = 1/18).
        E: minimum of P (maximum tensile force, P1 = 1/2).
        O: delta = 0 on the stable branch (P1 = 8/9).

    Returns
    -------
    SpecialPoint

    Notes
    -----
    Each point is found numerically (bounded minimisation refined by a root of the
    derivative, or a bracketed root), so the tests can compare against the closed forms
    (U_C = -1.2 2^(-1/3), delta_D = -(9/4)^(1/3), ...).
    """
    xtol = 4 * np.finfo(float).eps
    if label == "C":
        # dU_I/dP1 = 0; bracket the minimum away from the P1 = 0 branch point.
        dU = lambda x: (2 / 3) * x ** (-1 / 3) * (1.2 * x + 1.0) + 1.2 * x ** (2 / 3) - (7 / 6) * 2**1.5 * x ** (1 / 6)
        p1 = optimize.brentq(dU, 0.5, 10.0, xtol=xtol, rtol=xtol)
    elif label == "D":
        dd = lambda x: 2.0 * x ** (-1 / 3) - (math.sqrt(8.0) / 6.0) * x ** (-5 / 6)
        p1 = optimize.brentq(dd, 1e-4, 1.0, xtol=xtol, rtol=xtol)
    elif label == "E":
        dp = lambda x: 1.0 - 1.0 / math.sqrt(2.0 * x)
        p1 = optimize.brentq(dp, 1e-3, 10.0, xtol=xtol, rtol=xtol)
    elif label == "O":
        # stable branch: P1 above the overlap minimum D
        p1 = optimize.brentq(lambda x: float(overlap(x)), special_point("D").p1, 10.0, xtol=xtol, rtol=xtol)
    else:
        raise ValueError(f"special point {label!r}: choose C, D, E or O")
    return _point(label, p1)


def barrier(break_at: str = "D") -> float:
    """Normalised energy barrier U_I(break) - U_I(C) (Eq. 9-10; 1.0107 for break at D).

    Parameters
    ----------
    break_at : {"D", "E", "O"}
        Where the contact breaks: D (JKR theory and the paper), E (maximum tensile
        force, as in LAMMPS), O (zero overlap).

    Returns
    -------
    float
        T_crit / U_bar.
    """
    if break_at not in ("D", "E", "O"):
        raise ValueError(f"break_at = {break_at!r}: choose D, E or O")
    return special_point(break_at).u - special_point("C").u
