"""Simulation of the impact: JKR single-particle dynamics, a DEM-grade check of Eq. 12.

- :mod:`katimage.simulate.jkr_force`: JKR force for a given overlap on the stable branch
  (monotone Newton in ``u = sqrt(a / a*)``), Hertz for Gamma = 0, units and time scales.
- :mod:`katimage.simulate.damping`: restitution coefficient <-> damping coefficient.
- :mod:`katimage.simulate.dynamics`: normalised excursions (velocity Verlet, DOP853),
  detachment decided at the first outward turning point, bisection of the critical speed.
- :mod:`katimage.simulate.impact`: SI front end (:class:`ImpactModel`), simulated d_C,
  sticking velocity, DEM input conventions.
- :mod:`katimage.simulate.figure`: the paper's Fig. 14.

Model (what a DEM code with Hertz-Mindlin + JKR does, for one particle normal to a plane)
----------------------------------------------------------------------------------------
``m delta'' = -F_JKR(delta) - eta delta' (- m g)``. The plane carries the particle at its
equilibrium overlap delta_C with velocity v, then stops as a step; the particle keeps
moving outward at v. The contact breaks at D (minimum overlap: JKR theory, EDEM JKR V2,
the paper's derivation), E (maximum tensile force: LAMMPS), or O (delta = 0); the
undamped barrier from C is computed by :func:`katimage.physics.jkr.barrier` (1.0107,
0.7005, 0.3975 U_bar), so the ratio of critical radii is ``(barrier / 1.0107)^(3/5)``
(0.8025 for E, 0.5715 for O). A contact that forms (approach from far away) forms at
delta = 0 with the force jumping to ``-8/9`` of the pull-off force (point O).

Damping
-------
``eta = alpha sqrt(m k_n)``, ``k_n = 2 E* a`` (the Hertz tangent stiffness at the current
contact radius, as the Hertz-Mindlin damping of DEM codes). ``alpha(e)`` is solved
numerically so that a pure Hertz impact has restitution e exactly (e = 1: alpha = 0);
the solution agrees with the closed form ``alpha = -2 sqrt(5/6) ln e / sqrt(ln^2 e + pi^2)``
of EDEM/LIGGGHTS to the integration tolerance (measured ~1e-11). Damping acts during the
whole contact, including the tensile neck, so damped particles are stickier
(e = 0.99: d_C 0.75 % above Eq. 12).

DEM input conventions
---------------------
Gamma here (and in the paper, Eq. 1) is the Dupre work of adhesion. Codes that ask for a
"surface energy" gamma per surface with an adhesive force ``-4 sqrt(pi gamma E*) a^(3/2)``
(EDEM's documented JKR form) need ``gamma = Gamma / 2``; codes asking for the work of
adhesion w need ``w = Gamma``: :func:`katimage.simulate.impact.dem_gamma_input`.
Restitution coefficients are the Hertz ones defined above. Time steps: DEM codes use a
fraction of the Rayleigh time; here ``dt = min(T_C, t_Hertz) / N`` with T_C the contact
time of the critical excursion (:func:`~katimage.simulate.jkr_force.contact_time_bar`).
"""

from katimage.simulate.damping import damping_coefficient, hertz_restitution
from katimage.simulate.dynamics import Excursion, critical_speed_bar, excursion
from katimage.simulate.impact import ImpactModel, ImpactResult, dem_gamma_input, sticking_velocity_coefficient
from katimage.simulate.jkr_force import jkr_force_N

__all__ = [
    "Excursion",
    "ImpactModel",
    "ImpactResult",
    "critical_speed_bar",
    "damping_coefficient",
    "dem_gamma_input",
    "excursion",
    "hertz_restitution",
    "jkr_force_N",
    "sticking_velocity_coefficient",
]
