"""The KAT scene of the d_C tests and benchmark (simulated by ``katimage.synth.kat``).

One scene definition, nothing simulated here: the populations come from
:func:`katimage.synth.kat.kat_populations` and the particle tables from
:func:`katimage.synth.kat.kat_tables`. About 1000 particles before (10 fields of
2048 x 2048 px at 0.93 um/px, 100 per field) over the paper's size range; 316L on
UPVC at 1.4 m/s with a median Gamma of 17.53 J/m2 (d_C ~ 47 um, ~50 px per diameter).
"""

from __future__ import annotations

from dataclasses import replace

from katimage.synth import load_scene
from katimage.synth.kat import kat_tables

GAMMA = 17.53  # median Gamma of every scene [J/m2]
V = 1.4
PX_UM = 0.93
FIELD_PX = 2048


def scene(*, gamma: float = GAMMA, cv: float = 0.0, velocities=(V,), fields: int = 10, per_field: int = 100,
          dust_per_field: int = 0, dust_um=(20.0, 80.0), stuck_fraction: float = 0.0, seed: int = 0):
    """The KatScene: median Gamma ``gamma`` with lognormal scatter ``cv``, impacts A, B, ... at ``velocities``."""
    return load_scene({
        "scene": {"type": "kat", "shape_px": [FIELD_PX, FIELD_PX], "px_um": PX_UM, "seed": seed, "fields": fields},
        "population": {"distribution": "lognormal", "median_um": 42.0, "gsd": 1.35, "min_um": 20.0, "max_um": 80.0,
                       "count": per_field},
        "particle": {"material": "316L"}, "substrate": {"material": "UPVC"},
        "adhesion": {"gamma_J_m2": gamma * (1 + cv * cv) ** 0.5, "gamma_cv": cv},  # mean, for the median `gamma`
        "impact": [{"name": chr(65 + i), "velocity_m_s": v} for i, v in enumerate(velocities)],
        "nuisance": {"dust_per_field": dust_per_field, "dust_min_um": dust_um[0], "dust_max_um": dust_um[1],
                     "stuck_fraction": stuck_fraction},
    })


def kat_case(seed: int, *, same_fields: bool = False, d_rel_sd: float = 0.01, after_fields: int | None = None,
             impact: str = "A", **scene_kw):
    """(before Table, after Table of ``impact``, truth) of one simulated experiment.

    ``same_fields``: the after images show the before fields; otherwise other fields
    (``after_fields`` of them, default as many) of the same powder. ``truth`` holds
    ``d_c_um`` (Eq. 12 at the median Gamma), ``gamma`` (the median), ``cv``, ``spec``,
    ``area_before_mm2``, ``area_after_mm2``.
    """
    spec = scene(seed=seed, **scene_kw)
    other = None if same_fields else 10_000 + seed
    a_spec = replace(spec, fields=after_fields) if after_fields is not None else None
    t = kat_tables(spec, d_rel_sd=d_rel_sd, after_seed=other, after_spec=a_spec)
    imp = next(i for i in spec.impacts if i.name == impact)
    truth = {"d_c_um": spec.pair.dc_from_gamma(spec.gamma_median_J_m2, imp.v_m_s) * 1e6,
             "gamma": spec.gamma_median_J_m2, "cv": spec.gamma_cv, "spec": spec,
             "area_before_mm2": t.area_before_mm2, "area_after_mm2": t.area_after_mm2}
    return t.before, t.after[impact], truth
