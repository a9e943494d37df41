"""The simulated test in SI units: which particles detach, their residual velocity, d_C.

:class:`ImpactModel` converts each particle (diameter ``d``) to the normalised problem of
:mod:`katimage.simulate.dynamics` — initial speed ``v_bar = v / sqrt(U_bar / m)``, body
force ``g_bar = m g / (3 pi Gamma R)`` — integrates it, and converts back. Without gravity
the normalised problem depends on ``v_bar`` only, and ``v_bar`` grows monotonically with
``d`` (``T / U_bar ~ d^(5/3)``): the simulated d_C follows from one cached bisection on the
normalised speed, for every material, Gamma and velocity. With gravity, d_C is bisected
on the diameter directly.

Examples
--------
>>> from katimage.physics import ContactPair, material
>>> pair = ContactPair(material("316L"), material("UPVC"))
>>> model = ImpactModel(pair, gamma_J_m2=17.53, v_m_s=1.40, method="adaptive")
>>> round(model.critical_diameter_m() / model.d_c_eq12_m(), 6)
1.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from katimage._validate import positive
from katimage.errors import InputError
from katimage.physics.jkr import barrier, force_unit_N
from katimage.physics.kat import ContactPair
from katimage.simulate.damping import damping_coefficient
from katimage.simulate.dynamics import METHODS, _multisect, critical_speed_bar, excursion
from katimage.simulate.jkr_force import contact_time_bar, mass_kg, time_unit_s, velocity_unit_m_s
from katimage.table import Table

__all__ = ["ImpactModel", "ImpactResult", "sticking_velocity_coefficient", "dem_gamma_input"]

#: DEM input conventions for the adhesion parameter (see :func:`dem_gamma_input`).
DEM_CONVENTIONS = {
    "work_of_adhesion": 1.0,  # Gamma itself (Dupre work of adhesion; the paper, JKR 1971 'w')
    "surface_energy_per_surface": 0.5,  # gamma = Gamma / 2, e.g. an adhesive term -4 sqrt(pi gamma E*) a^(3/2)
}


def dem_gamma_input(gamma_J_m2: float, convention: str = "work_of_adhesion") -> float:
    """The number to type into a DEM code for an adhesive energy ``Gamma``.

    Parameters
    ----------
    gamma_J_m2 : float
        Adhesive energy (Dupre work of adhesion) Gamma [J/m2], as measured by the KAT.
    convention : {"work_of_adhesion", "surface_energy_per_surface"}
        ``work_of_adhesion``: the code's JKR force is
        ``4 E* a^3 / (3 R) - sqrt(8 pi Gamma E* a^3)`` (JKR 1971 with ``w = Gamma``).
        ``surface_energy_per_surface``: the code writes the adhesive term as
        ``-4 sqrt(pi gamma E*) a^(3/2)``, i.e. ``gamma`` is the surface energy of one
        surface of two identical solids (``Gamma = 2 gamma``, Eq. 1 of the paper); this is
        how EDEM's "Hertz-Mindlin with JKR" documents its surface energy. Check the
        force expression in your code's manual: a factor 2 in Gamma is a factor 2 in d_C.

    Returns
    -------
    float
        The value [J/m2].
    """
    g = positive("gamma_J_m2", gamma_J_m2)
    try:
        return g * DEM_CONVENTIONS[convention]
    except KeyError:
        raise InputError(f"convention = {convention!r}: choose {', '.join(DEM_CONVENTIONS)}") from None


@dataclass(frozen=True)
class ImpactResult:
    """Per-particle outcome of a simulated test, plus the critical diameters.

    Attributes
    ----------
    table : Table
        Columns ``d_um``, ``detached`` (bool), ``v_res_m_s`` (0 if captured),
        ``kinetic_energy_bar`` (T / U_bar at the start), ``t_decision_s`` (time from the
        step to the break or to the outward turning point), ``energy_change_bar`` (largest
        |E(t) - E(0)| in U_bar: the integration error when undamped, plus the dissipation
        when damped).
    d_c_um : float
        Simulated critical diameter (bisection).
    d_c_eq12_um : float
        Eq. 12 with the paper's barrier (break at D, undamped).
    d_c_energy_um : float
        Eq. 12 with the barrier of the chosen break point (the undamped energy balance).
    settings : dict
        The model's inputs (JSON-ready).
    """

    table: Table
    d_c_um: float
    d_c_eq12_um: float
    d_c_energy_um: float
    settings: dict

    def to_dict(self) -> dict:
        """JSON-ready dict (``particles``: one object per diameter)."""
        particles = list(self.table.rows())
        return {
            **self.settings,
            "d_c_um": self.d_c_um,
            "d_c_eq12_um": self.d_c_eq12_um,
            "d_c_energy_um": self.d_c_energy_um,
            "d_c_ratio_to_eq12": self.d_c_um / self.d_c_eq12_um,
            "particles": particles,
        }


@dataclass(frozen=True)
class ImpactModel:
    """Single-particle JKR simulation of the Kinetic Adhesion Test (one normal DOF).

    Parameters
    ----------
    pair : ContactPair
        Particle and substrate materials.
    gamma_J_m2 : float
        Adhesive energy Gamma (work of adhesion) [J/m2].
    v_m_s : float
        Impact velocity [m/s] (the substrate stops as a step).
    break_at : {"D", "E", "O"}
        Contact-breaking point: D (JKR, EDEM V2, the paper), E (max tensile force,
        LAMMPS), O (zero overlap).
    restitution : float
        Coefficient of restitution e in (0, 1] of the Hertz-Mindlin damping (1 = none).
    gravity_m_s2 : float
        Outward body acceleration (the particle hangs under the substrate); 0 = off.
    method : {"verlet", "adaptive"}
        Fixed-step velocity Verlet or the DOP853 reference.
    steps_per_period : int
        Verlet step ``dt = min(T_C, t_Hertz) / steps_per_period`` (>= 200).
    dt_over_T_C : float or None
        Fixed Verlet step as a fraction of ``T_C`` (overrides ``steps_per_period``).
    """

    pair: ContactPair
    gamma_J_m2: float
    v_m_s: float
    break_at: str = "D"
    restitution: float = 1.0
    gravity_m_s2: float = 0.0
    method: str = "verlet"
    steps_per_period: int = 200
    dt_over_T_C: float | None = None

    def __post_init__(self) -> None:
        positive("gamma_J_m2", self.gamma_J_m2, fix="the simulation needs an adhesive energy > 0")
        positive("v_m_s", self.v_m_s)
        positive("gravity_m_s2", self.gravity_m_s2, allow_zero=True)
        if self.method not in METHODS:
            raise InputError(f"method = {self.method!r}: choose {', '.join(METHODS)}")
        if self.break_at not in ("D", "E", "O"):
            raise InputError(f"break_at = {self.break_at!r}: choose D, E or O")
        if self.dt_over_T_C is not None:
            positive("dt_over_T_C", self.dt_over_T_C)
        damping_coefficient(self.restitution)  # validates e

    # -- conversions -------------------------------------------------------------------
    def _kwargs(self) -> dict:
        dt_bar = None if self.dt_over_T_C is None else self.dt_over_T_C * contact_time_bar()
        return dict(break_at=self.break_at, alpha=damping_coefficient(self.restitution), method=self.method,
                    dt_bar=dt_bar, steps_per_period=self.steps_per_period)

    def _units(self, d_m):
        R = np.asarray(d_m, dtype=np.float64) / 2.0
        vu = velocity_unit_m_s(self.gamma_J_m2, R, self.pair.K_Pa, self.pair.rho_kg_m3)
        g_bar = mass_kg(R, self.pair.rho_kg_m3) * self.gravity_m_s2 / force_unit_N(self.gamma_J_m2, R)
        return R, vu, g_bar

    def d_c_eq12_m(self) -> float:
        """Eq. 12 (break at D, the paper's 1.0107) inverted for d_C [m]."""
        return float(self.pair.dc_from_gamma(self.gamma_J_m2, self.v_m_s))

    def _d_from_speed_bar(self, v_bar: float) -> float:
        # T/U_bar = v_bar^2 / 2 ~ d^(5/3): Eq. 12 with the barrier replaced by v_bar^2 / 2
        return float(self.d_c_eq12_m() * (0.5 * v_bar * v_bar / barrier("D")) ** 0.6)

    # -- simulation --------------------------------------------------------------------
    def simulate(self, d_m) -> Table:
        """Simulate particles of diameters ``d_m`` [m], shape (N,); one row per particle."""
        d = np.atleast_1d(positive("d_m", d_m))
        R, vu, g_bar = self._units(d)
        v_bar = self.v_m_s / vu
        kw = self._kwargs()
        if self.gravity_m_s2 == 0.0:
            ex = [excursion(v_bar, **kw)]
        else:
            if np.any(g_bar >= 0.5):
                raise InputError("gravity exceeds the pull-off force for some diameters: reduce gravity_m_s2 or d")
            ex = [excursion(v_bar[i], g_bar=float(g_bar[i]), **kw) for i in range(d.size)]
        cat = {f: np.concatenate([getattr(e, f) for e in ex]) for f in ("detached", "v_res_bar", "t_bar", "energy_drift_bar")}
        tau = time_unit_s(self.gamma_J_m2, R, self.pair.K_Pa, self.pair.rho_kg_m3)
        return Table(
            {
                "d_um": d * 1e6,
                "detached": cat["detached"],
                "v_res_m_s": cat["v_res_bar"] * vu,
                "kinetic_energy_bar": 0.5 * v_bar**2,
                "t_decision_s": cat["t_bar"] * tau,
                "energy_change_bar": cat["energy_drift_bar"],
            }
        )

    def critical_diameter_m(self, rtol: float = 1e-9) -> float:
        """Simulated d_C [m]: the smallest diameter that detaches (bisection).

        Without gravity: cached bisection on the normalised speed (one for all materials),
        mapped to d exactly. With gravity: bisection on the diameter.
        """
        if self.gravity_m_s2 == 0.0:
            v_c = critical_speed_bar(rtol=rtol, **self._kwargs())
            return self._d_from_speed_bar(v_c)
        guess = self.d_c_eq12_m()
        lo, hi = _multisect(lambda d: self.simulate(d)["detached"], 0.7 * guess, 1.3 * guess,
                            1 if self.method == "adaptive" else 15, rtol)
        return float(0.5 * (lo + hi))

    def run(self, d_m) -> ImpactResult:
        """Simulate ``d_m`` and the critical diameters; see :class:`ImpactResult`."""
        table = self.simulate(d_m)
        d_c_energy = self.d_c_eq12_m() * (barrier(self.break_at) / barrier("D")) ** 0.6
        settings = {
            "particle": self.pair.particle.name,
            "substrate": self.pair.substrate.name,
            "K_Pa": self.pair.K_Pa,
            "gamma_J_m2": self.gamma_J_m2,
            "v_m_s": self.v_m_s,
            "break_at": self.break_at,
            "restitution": self.restitution,
            "damping_alpha": damping_coefficient(self.restitution),
            "gravity_m_s2": self.gravity_m_s2,
            "method": self.method,
            "steps_per_period": self.steps_per_period,
            "dt_over_T_C": self.dt_over_T_C,
            "gamma_dem_surface_energy_per_surface_J_m2": dem_gamma_input(self.gamma_J_m2, "surface_energy_per_surface"),
        }
        return ImpactResult(table, self.critical_diameter_m() * 1e6, self.d_c_eq12_m() * 1e6, d_c_energy * 1e6, settings)

    def sticking_velocity_m_s(self, d_m) -> np.ndarray:
        """Capture velocity of a sphere approaching from far away (contact forms at delta = 0)."""
        d = np.asarray(positive("d_m", d_m))
        kw = self._kwargs()
        _, vu, _ = self._units(d)
        return critical_speed_bar(start="O", **kw) * vu


def sticking_velocity_coefficient(method: str = "adaptive", restitution: float = 1.0, break_at: str = "D") -> float:
    """``c`` in ``v_s = c (Gamma^5 / (rho^3 E*^2 R^5))^(1/6)`` from the simulated capture.

    The normalised capture speed (start ``"O"``) times the velocity unit
    ``sqrt(U_bar / m)`` evaluated for unit Gamma, R, rho and E* (``K = 4/3``), where the
    bracket is 1. Undamped with break at D the energy balance gives
    ``v_bar_s^2 / 2 = U_I(D) - U_I(O)`` (the snap-on energy ``-U_I(O)`` is lost at
    contact formation), and ``c = 1.8402``.
    """
    v_bar = critical_speed_bar(break_at, damping_coefficient(restitution), 0.0, "O", method)
    return float(v_bar * velocity_unit_m_s(1.0, 1.0, 4.0 / 3.0, 1.0))

