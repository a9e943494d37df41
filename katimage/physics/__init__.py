"""Contact mechanics of the Kinetic Adhesion Test (SI units throughout).

- :mod:`katimage.physics.jkr`: the normalised JKR model of Johnson and Pollock (Eq. 2-8)
  and its special points (computed).
- :mod:`katimage.physics.materials`: Table 1 materials and Eq. 4.
- :mod:`katimage.physics.kat`: Eq. 11-17 (Gamma from d_C, a0; contact time; Gamma_td).
- :mod:`katimage.physics.uncertainty`: GUM budgets of Eq. 12 and Eq. 14 (imported on use).
"""

from katimage.physics.jkr import barrier, special_point
from katimage.physics.kat import (
    G_M_S2,
    ContactPair,
    a0_from_gamma,
    critical_energy_J,
    dc_from_gamma,
    gamma_a0_rel_uncertainty,
    gamma_dc_rel_uncertainty,
    gamma_from_a0,
    gamma_from_dc,
    gamma_td,
    hertz_contact_time_s,
    kinetic_energy_J,
    velocity_from_drop_height,
)
from katimage.physics.materials import (
    BUILTIN,
    Material,
    contact_modulus_K,
    effective_modulus_Pa,
    material,
    material_from_table,
)

__all__ = [
    "BUILTIN",
    "G_M_S2",
    "ContactPair",
    "Material",
    "a0_from_gamma",
    "barrier",
    "contact_modulus_K",
    "critical_energy_J",
    "dc_from_gamma",
    "effective_modulus_Pa",
    "gamma_a0_rel_uncertainty",
    "gamma_dc_rel_uncertainty",
    "gamma_from_a0",
    "gamma_from_dc",
    "gamma_td",
    "hertz_contact_time_s",
    "kinetic_energy_J",
    "material",
    "material_from_table",
    "special_point",
    "velocity_from_drop_height",
]
