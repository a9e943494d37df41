"""Table-level KAT populations with truth, for the d_C tests and benchmark.

Temporary test helper until ``katimage.synth`` provides a table-level KAT function:
lognormal sizes over the paper's range, each particle's own Gamma (lognormal scatter,
CV ``cv``), stays decided per particle by Eq. 12 (d < d_C(Gamma_i, v)), ~1 % noise on the
measured diameter, fields of known size (Miles-Lantuejoul weights, edge particles).
"""

from __future__ import annotations

import math

import numpy as np

from katimage.physics import ContactPair, material
from katimage.table import Table

PAIR = ContactPair(material("316L"), material("UPVC"))
GAMMA = 17.53
V = 1.4
PX_UM = 0.93
FIELD_PX = 2048


def _field_table(d_true, rng, n_fields, noise_rel, name, px_um=PX_UM, positions=None):
    side = FIELD_PX * px_um
    n = len(d_true)
    if positions is None:
        img = rng.integers(0, n_fields, n)
        y, x = rng.uniform(0, side, n), rng.uniform(0, side, n)
    else:
        img, y, x = positions
    d = d_true * (1 + noise_rel * rng.standard_normal(n))
    edge = (y < d / 2) | (x < d / 2) | (y > side - d / 2) | (x > side - d / 2)
    ml = np.where(edge, 0.0, side * side / ((side - d) * (side - d)))
    return Table({
        "image": np.array([f"{name}_{i:02d}.tif" for i in img], dtype=object),
        "label": np.arange(1, n + 1),
        "y_um": y, "x_um": x, "d_um": d,
        "px_per_d": d / px_um,
        "edge": edge, "resolved": d / px_um >= 10, "ml_weight": ml,
        "px_um": np.full(n, px_um), "image_h_px": np.full(n, FIELD_PX), "image_w_px": np.full(n, FIELD_PX),
    }), (img, y, x)


def field_area_mm2(n_fields: int, px_um: float = PX_UM) -> float:
    return n_fields * (FIELD_PX * px_um) ** 2 * 1e-6


def _sizes(rng, n, d_med_um, gsd, d_range_um):
    out = np.empty(0)
    while len(out) < n:
        d = rng.lognormal(math.log(d_med_um), math.log(gsd), 2 * n)
        out = np.concatenate([out, d[(d >= d_range_um[0]) & (d <= d_range_um[1])]])
    return out[:n]


def kat_population(
    seed: int,
    *,
    n_before: int = 1000,
    gamma: float = GAMMA,
    cv: float = 0.0,
    v_m_s: float = V,
    d_med_um: float = 42.0,
    gsd: float = 1.35,
    d_range_um=(20.0, 80.0),
    noise_rel: float = 0.01,
    n_fields: int = 10,
    same_fields: bool = False,
    after_density: float = 1.0,
    dust: int = 0,
    stuck_frac: float = 0.0,
    after_scale: float = 1.0,
):
    """Before and after particle tables of one impact, and the truth.

    Parameters
    ----------
    cv : float
        Coefficient of variation of the particles' Gamma (lognormal); median ``gamma``.
    same_fields : bool
        The after table is the same fields (positions kept, re-measured); else other
        fields with ``after_density`` times the deposit density.
    dust : int
        Dust specks added to the after table (uniform sizes in the range).
    stuck_frac : float
        Fraction of the particles above their critical size that stay anyway.
    after_scale : float
        Multiply the measured after diameters (a calibration mismatch).

    Returns
    -------
    before, after : Table
    truth : dict
        ``d_c_um`` (of the median Gamma), ``gamma``, ``cv``, ``s``.
    """
    rng = np.random.default_rng(seed)
    s = math.sqrt(math.log1p(cv * cv))
    d_c_um = PAIR.dc_from_gamma(gamma, v_m_s) * 1e6

    def stays(d):
        g_i = gamma * np.exp(s * rng.standard_normal(len(d))) if s > 0 else np.full(len(d), gamma)
        keep = d < PAIR.dc_from_gamma(g_i, v_m_s) * 1e6
        return keep | (rng.random(len(d)) < stuck_frac)

    d_b = _sizes(rng, n_before, d_med_um, gsd, d_range_um)
    before, pos = _field_table(d_b, rng, n_fields, noise_rel, "before")
    if same_fields:
        keep = stays(d_b)
        img, y, x = pos
        d_a = d_b[keep]
        after_pos = (img[keep], y[keep] + rng.normal(0, 0.3, keep.sum()), x[keep] + rng.normal(0, 0.3, keep.sum()))
        names = "before"
    else:
        d_o = _sizes(rng, rng.poisson(n_before * after_density), d_med_um, gsd, d_range_um)
        d_a = d_o[stays(d_o)]
        after_pos = None
        names = "after"
    if dust:
        d_a = np.concatenate([d_a, rng.uniform(*d_range_um, dust)])
        if after_pos is not None:
            side = FIELD_PX * PX_UM
            after_pos = tuple(np.concatenate([p, q]) for p, q in zip(after_pos, (
                rng.integers(0, n_fields, dust), rng.uniform(0, side, dust), rng.uniform(0, side, dust))))
    after, _ = _field_table(d_a * after_scale, rng, n_fields, noise_rel, names, positions=after_pos)
    return before, after, {"d_c_um": d_c_um, "gamma": gamma, "cv": cv, "s": s}
