"""The Kinetic Adhesion Test equations (Eq. 11-17), in SI units.

One function per equation. Inputs are validated (finite, > 0) and may be scalars or
arrays. Power laws are evaluated in logarithms, so magnitudes far outside the lab range
(R from 1e-8 m, E up to 1e12 Pa, v up to 1e3 m/s) neither overflow nor underflow.

References
----------
.. [1] Pedrolli, Nadimi, Achiaga, Lopez, "Estimation of mesoscale surface energy in the
   kinetic adhesion test", Powder Technology (2024), doi:10.1016/j.powtec.2024.119426.
.. [2] C. Thornton, Granular Dynamics, Contact Mechanics and Particle System Simulations,
   Springer (2015) (Hertz impact duration, Eq. 15).

Examples
--------
Table 2 of the paper, first column (silanised glass beads on glass):

>>> from katimage.physics import material, contact_modulus_K, gamma_from_dc
>>> glass = material("borosilicate")
>>> K = contact_modulus_K(glass, glass)
>>> round(gamma_from_dc(66.4e-6, 1.8, K, glass.rho_kg_m3), 1)
44.8
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from katimage._validate import finite_exp, positive
from katimage.errors import InputError
from katimage.physics.jkr import barrier, energy_unit_J
from katimage.physics.materials import Material, contact_modulus_K, effective_modulus_Pa

__all__ = [
    "G_M_S2",
    "ContactPair",
    "kinetic_energy_J",
    "critical_energy_J",
    "gamma_from_dc",
    "dc_from_gamma",
    "velocity_from_drop_height",
    "gamma_from_a0",
    "a0_from_gamma",
    "hertz_contact_time_s",
    "gamma_td",
    "gamma_dc_rel_uncertainty",
    "gamma_a0_rel_uncertainty",
]

#: Standard gravity [m/s2] (used for v = sqrt(2 g h)).
G_M_S2 = 9.80665


def _scalar(x):
    x = np.asarray(x, dtype=np.float64)
    return float(x) if x.ndim == 0 else x


def kinetic_energy_J(R_m, rho_kg_m3, v_m_s):
    """Kinetic energy of a sphere, Eq. 11: T = 1/2 m v^2 = 2/3 rho pi R^3 v^2 [J]."""
    R = positive("R_m", R_m)
    rho = positive("rho_kg_m3", rho_kg_m3)
    v = positive("v_m_s", v_m_s, allow_zero=True)
    with np.errstate(over="ignore", under="ignore"):
        T = 2.0 / 3.0 * rho * math.pi * np.asarray(R) ** 3 * np.asarray(v) ** 2
    if not np.all(np.isfinite(T)):
        raise InputError("T_J overflows the floating-point range; check the inputs' units (SI)")
    return _scalar(T)


def critical_energy_J(gamma_J_m2, R_m, K_Pa, break_at: str = "D"):
    """Energy barrier to detach from equilibrium, Eq. 9-10: T_crit = c U_bar [J].

    ``c`` = U_I(break) - U_I(C) = 1.0107 for break at D, computed by
    :func:`katimage.physics.jkr.barrier`.
    """
    return _scalar(barrier(break_at) * energy_unit_J(gamma_J_m2, R_m, K_Pa))


def _eq12_log_coeff(K_Pa, rho_kg_m3, break_at: str):
    """log of (2^3 K^2 rho^3 / (3^5 pi^2 c^3))^(1/5), the constant of Eq. 12."""
    c = barrier(break_at)
    return (
        3 * math.log(2.0) + 2 * np.log(K_Pa) + 3 * np.log(rho_kg_m3) - 5 * math.log(3.0) - 2 * math.log(math.pi) - 3 * math.log(c)
    ) / 5.0


def gamma_from_dc(d_c_m, v_m_s, K_Pa, rho_kg_m3, break_at: str = "D"):
    """Adhesive energy from the critical diameter, Eq. 12.

    Gamma = v^(6/5) R_c (2^3 K^2 rho^3 / (3^5 pi^2 c^3))^(1/5), R_c = d_C / 2.

    Parameters
    ----------
    d_c_m : float or ndarray
        Critical diameter d_C [m] (largest particle that stays attached).
    v_m_s : float or ndarray
        Impact velocity [m/s].
    K_Pa : float
        Elastic constant K of Eq. 4 [Pa].
    rho_kg_m3 : float
        Particle density [kg/m3].
    break_at : {"D", "E", "O"}, optional
        Contact-breaking point; "D" (default) is the paper's, c = 1.0107.

    Returns
    -------
    float or ndarray
        Gamma [J/m2].

    Notes
    -----
    The paper's Sec. 4.1 inputs (1.40 m/s, 46 um, 316L on UPVC) give 17.18 J/m2; the
    paper prints 17.53, which corresponds to d_C = 46.95 um (d_C was read off a plot).
    """
    d = positive("d_c_m", d_c_m)
    v = positive("v_m_s", v_m_s)
    K = positive("K_Pa", K_Pa)
    rho = positive("rho_kg_m3", rho_kg_m3)
    log_g = 1.2 * np.log(v) + np.log(np.asarray(d) / 2.0) + _eq12_log_coeff(K, rho, break_at)
    return finite_exp("gamma_J_m2", log_g)


def dc_from_gamma(gamma_J_m2, v_m_s, K_Pa, rho_kg_m3, break_at: str = "D"):
    """Critical diameter from the adhesive energy: Eq. 12 solved for d_C = 2 R_c [m].

    Particles with d < d_C stay attached after an impact at ``v_m_s``; larger ones detach.
    """
    g = positive("gamma_J_m2", gamma_J_m2)
    v = positive("v_m_s", v_m_s)
    K = positive("K_Pa", K_Pa)
    rho = positive("rho_kg_m3", rho_kg_m3)
    log_rc = np.log(g) - 1.2 * np.log(v) - _eq12_log_coeff(K, rho, break_at)
    return finite_exp("d_c_m", log_rc + math.log(2.0))


def velocity_from_drop_height(h_m):
    """Impact velocity of a drop from rest: v = sqrt(2 g h) [m/s]."""
    h = positive("h_m", h_m)
    return _scalar(np.sqrt(2.0 * G_M_S2 * np.asarray(h)))


def gamma_from_a0(a0_m, R_m, K_Pa):
    """Adhesive energy from the zero-load contact radius, Eq. 14: Gamma = a0^3 K / (6 pi R^2)."""
    a0 = positive("a0_m", a0_m)
    R = positive("R_m", R_m)
    K = positive("K_Pa", K_Pa)
    log_g = 3 * np.log(a0) + np.log(K) - math.log(6 * math.pi) - 2 * np.log(R)
    return finite_exp("gamma_J_m2", log_g)


def a0_from_gamma(gamma_J_m2, R_m, K_Pa):
    """Zero-load JKR contact radius, Eq. 13: a0 = (6 pi Gamma R^2 / K)^(1/3) [m]."""
    g = positive("gamma_J_m2", gamma_J_m2)
    R = positive("R_m", R_m)
    K = positive("K_Pa", K_Pa)
    log_a = (math.log(6 * math.pi) + np.log(g) + 2 * np.log(R) - np.log(K)) / 3.0
    return finite_exp("a0_m", log_a)


def hertz_contact_time_s(R_m, rho_kg_m3, E_star_Pa, v_m_s):
    """Duration of a Hertzian elastic impact, Eq. 15: t_c = 2.865 (m^2 / (R E*^2 v))^(1/5) [s].

    ``m = 4/3 pi R^3 rho``. The paper's Table 2 prints this in "ps"; the values are
    nanoseconds (201.3 ns for d = 66.4 um glass at 1.8 m/s).
    """
    R = positive("R_m", R_m)
    rho = positive("rho_kg_m3", rho_kg_m3)
    E = positive("E_star_Pa", E_star_Pa)
    v = positive("v_m_s", v_m_s)
    log_m = math.log(4.0 / 3.0 * math.pi) + 3 * np.log(R) + np.log(rho)
    log_t = math.log(2.865) + (2 * log_m - np.log(R) - 2 * np.log(E) - np.log(v)) / 5.0
    return finite_exp("t_c_s", log_t)


def gamma_td(R_c_m, rho_kg_m3, v_m_s, t_d_s):
    """Adhesive energy from the detachment time, Eq. 17: Gamma_td = 8/9 rho R_c^2 v / t_d."""
    R = positive("R_c_m", R_c_m)
    rho = positive("rho_kg_m3", rho_kg_m3)
    v = positive("v_m_s", v_m_s)
    t = positive("t_d_s", t_d_s)
    log_g = math.log(8.0 / 9.0) + np.log(rho) + 2 * np.log(R) + np.log(v) - np.log(t)
    return finite_exp("gamma_td_J_m2", log_g)


def gamma_dc_rel_uncertainty(v_m_s, sigma_v_m_s, d_c_m, sigma_d_c_m):
    """First-order relative uncertainty of Eq. 12: sqrt((6/5 sv/v)^2 + (sd/d)^2)."""
    v = positive("v_m_s", v_m_s)
    d = positive("d_c_m", d_c_m)
    sv = positive("sigma_v_m_s", sigma_v_m_s, allow_zero=True)
    sd = positive("sigma_d_c_m", sigma_d_c_m, allow_zero=True)
    return _scalar(np.hypot(1.2 * np.asarray(sv) / v, np.asarray(sd) / d))


def gamma_a0_rel_uncertainty(a0_m, sigma_a0_m, R_m, sigma_R_m):
    """First-order relative uncertainty of Eq. 14: sqrt((3 sa0/a0)^2 + (2 sR/R)^2)."""
    a0 = positive("a0_m", a0_m)
    R = positive("R_m", R_m)
    sa = positive("sigma_a0_m", sigma_a0_m, allow_zero=True)
    sr = positive("sigma_R_m", sigma_R_m, allow_zero=True)
    return _scalar(np.hypot(3.0 * np.asarray(sa) / a0, 2.0 * np.asarray(sr) / R))


@dataclass(frozen=True)
class ContactPair:
    """A particle material on a substrate material: the inputs every route needs.

    Parameters
    ----------
    particle, substrate : Material

    Examples
    --------
    >>> from katimage.physics import ContactPair, material
    >>> pair = ContactPair(material("316L"), material("UPVC"))
    >>> round(pair.gamma_from_dc(46e-6, 1.40), 2)
    17.18
    """

    particle: Material
    substrate: Material

    @property
    def K_Pa(self) -> float:
        """Elastic constant K of Eq. 4 [Pa]."""
        return contact_modulus_K(self.particle, self.substrate)

    @property
    def E_star_Pa(self) -> float:
        """Effective modulus E* [Pa]."""
        return effective_modulus_Pa(self.particle, self.substrate)

    @property
    def rho_kg_m3(self) -> float:
        return self.particle.rho_kg_m3

    def gamma_from_dc(self, d_c_m, v_m_s, break_at: str = "D"):
        """Eq. 12 for this pair."""
        return gamma_from_dc(d_c_m, v_m_s, self.K_Pa, self.rho_kg_m3, break_at)

    def dc_from_gamma(self, gamma_J_m2, v_m_s, break_at: str = "D"):
        """Eq. 12 inverted for this pair [m]."""
        return dc_from_gamma(gamma_J_m2, v_m_s, self.K_Pa, self.rho_kg_m3, break_at)

    def gamma_from_a0(self, a0_m, R_m):
        """Eq. 14 for this pair."""
        return gamma_from_a0(a0_m, R_m, self.K_Pa)

    def a0_from_gamma(self, gamma_J_m2, R_m):
        """Eq. 13 for this pair [m]."""
        return a0_from_gamma(gamma_J_m2, R_m, self.K_Pa)

    def contact_time_s(self, d_m, v_m_s):
        """Eq. 15 for a particle of diameter ``d_m`` [s]."""
        return hertz_contact_time_s(np.asarray(d_m) / 2.0, self.rho_kg_m3, self.E_star_Pa, v_m_s)

    def gamma_td(self, d_c_m, v_m_s):
        """Eq. 16-17 with t_d = t_c / 2 (the paper's cross-check)."""
        t_d = 0.5 * self.contact_time_s(d_c_m, v_m_s)
        return gamma_td(np.asarray(d_c_m) / 2.0, self.rho_kg_m3, v_m_s, t_d)

    def to_dict(self) -> dict:
        return {"particle": self.particle.to_dict(), "substrate": self.substrate.to_dict(), "K_Pa": self.K_Pa}
