"""Touching pairs of unequal spheres, and satellites fused to a sphere (issue 13, item 2).

Scenes are drawn by ``tests/_truth_fields.py`` (numpy/scipy only, nothing shared with
katimage): textured spheres with a specular highlight, a halo and limb shading, a Gaussian
PSF applied before the pixel binning, shot + read noise, 12 bits. The default pipeline is
told the pixel size only.

- a touching pair (in contact, ``30 + 8``, ``40 + 8`` = 1 : 5, ``40 + 12`` px) is two
  particles, at a PSF of 0.125 (95 % of the pairs cut) and 0.25 (90 %) of the small
  partner's diameter;
- an 8 px satellite sunk by half its diameter into a 40 px sphere is one particle with it
  (a satellite sunk by less is where the two readings meet: at 0.3 of its diameter and a
  sharp PSF the split cuts a fifth to a third of them off).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from _truth_fields import _camera, match_truth, render_units
from katimage.segment import default_pipeline

PITCH = 64  # px between unit centres (no two units touch)


def _pairs_field(d_big, d_small, sink_share, sigma_px, polarity, seed, n_side=8):
    """A grid of units: a sphere ``d_big`` with a partner ``d_small`` at a random angle.

    ``sink_share``: how far the small sphere reaches into the big one, as a share of its
    diameter (0 = in contact). Returns (image, truth dict as render_field's).
    """
    rng = np.random.default_rng(seed)
    sign = 1.0 if polarity == "bright" else -1.0
    c0 = 0.8 if polarity == "bright" else 0.55
    look = {"limb": 0.2, "texture": 0.12, "highlight": 0.6, "halo": (-1.0 if polarity == "bright" else 1.0) * 0.2,
            "light_rad": float(rng.uniform(0, 2 * np.pi))}
    units, ys, xs, ds, partner = [], [], [], [], []
    sep = (d_big + d_small) / 2 - sink_share * d_small
    for iy in range(n_side):
        for ix in range(n_side):
            yb, xb = (iy + 0.5) * PITCH + rng.uniform(-2, 2), (ix + 0.5) * PITCH + rng.uniform(-2, 2)
            th = rng.uniform(0, 2 * np.pi)
            y_s, x_s = yb + sep * math.sin(th), xb + sep * math.cos(th)
            big = (yb, xb, d_big, sign * c0 * rng.uniform(0.9, 1.1), False)
            small = (y_s, x_s, d_small, sign * c0 * rng.uniform(0.9, 1.1), False)
            units.append([big, small] if sink_share > 0 else [big, small][:: 1 if rng.random() < 0.5 else -1])
            k = len(ys)
            ys += [yb, y_s]
            xs += [xb, x_s]
            ds += [d_big, d_small]
            partner += [k + 1, k]
    shape = (n_side * PITCH, n_side * PITCH)
    pert = render_units(shape, units, look, rng, sigma_px)
    image = _camera(rng, 1.0 + pert, 2000.0, 0.005, 12)
    n = len(ys)
    truth = {"y_px": np.array(ys), "x_px": np.array(xs), "d_px": np.array(ds), "is_dust": np.zeros(n, bool),
             "edge": np.zeros(n, bool), "partner": np.array(partner), "overlap_px": np.zeros(n)}
    return image, truth


def _run(image, truth):
    res = default_pipeline().run(image, 1.0, keep_intermediates=False)
    t = res.table
    return match_truth(truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                       edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"])), len(t)


@pytest.mark.parametrize("polarity", ["bright", "dark"])
@pytest.mark.parametrize("sigma_share", [0.125, 0.25])
@pytest.mark.parametrize("d_big, d_small", [(30.0, 8.0), (40.0, 8.0), (40.0, 12.0)])
def test_unequal_touching_pairs_are_cut(d_big, d_small, sigma_share, polarity):
    image, truth = _pairs_field(d_big, d_small, 0.0, sigma_share * d_small, polarity,
                                seed=int(d_big * 100 + d_small * 10 + sigma_share * 8) + (polarity == "dark"))
    m, n_rows = _run(image, truth)
    found = np.zeros(truth["y_px"].size, bool)
    found[m.truth_index] = True
    both = found[0::2] & found[1::2]
    need = 0.95 if sigma_share <= 0.125 else 0.90  # a PSF of d_small / 4 fills much of the contact
    assert both.mean() >= need, f"{d_big:g} + {d_small:g} px: {both.sum()} of {both.size} pairs cut ({n_rows} objects)"
    assert m.precision >= 0.99, f"precision {m.precision:.3f}"


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_satellite_fused_into_a_sphere_stays_with_it(polarity):
    image, truth = _pairs_field(40.0, 8.0, 0.5, 1.0, polarity, seed=41 + (polarity == "dark"))
    m, n_rows = _run(image, truth)
    big = np.zeros(truth["y_px"].size, bool)
    big[0::2] = True
    found = np.zeros(truth["y_px"].size, bool)
    found[m.truth_index] = True
    assert found[big].mean() >= 0.95, f"{found[big].sum()} of {big.sum()} spheres found"
    assert found[~big].mean() <= 0.05, f"{found[~big].sum()} of {big.sum()} fused satellites cut off"
    assert n_rows <= 1.05 * big.sum()
