"""Verdicts on spheres drawn by a second independent renderer (tests/_lit_spheres.py).

Lit spheres (diffuse + specular Phong) and absorbing spheres (Beer-Lambert thickness
contrast) are not the flat or dome-shaped interiors of the edge model. Where their
diameters come out biased, the image must say so (a warning: ``shading`` or ``blurred``),
not report a plausible number as "ok". The default pipeline is told the pixel size only.

Measured (1024^2 fields, 10 and 20 px/d, Gaussian PSF; median error of ``d_um``):

==============  =========  =========  =========  =========
field           PSF 0.05 d PSF 0.1 d  0.15 d     0.2 d
==============  =========  =========  =========  =========
phong 10 px/d   +3.0 %     +4.0 %     -11.1 %    -11.3 %
phong 20 px/d   +2.4 %     +5.4 %     -7.2 %     -10.3 %
absorb 10 px/d             -1.2 %     -7.6 %     -9.9 %
absorb 20 px/d  0.0 %      -2.4 %     -7.8 %     -8.4 %
flat 10 px/d               +0.1 %     +0.0 %     +0.3 %
==============  =========  =========  =========  =========

Every field above 2 % carries a warning (``shading`` for the Phong fields at 0.05-0.1 d
whose fitted limb is pinned at -1; ``blurred`` at 0.15 d and more) but two (:data:`MISSES`):
the absorbing spheres at 20 px/d and 0.1 d, and the lit spheres at 20 px/d and 0.05 d, whose
limb stops at -0.88. The flat fields at 0.1 d carry none. The lit spheres' error does not
shrink with the blur: the radial profile averages a lit and a dark side and a specular spot
that no image-wide shading term describes.

At higher resolution the absorbing spheres are sized with a bias within 0.1 % (the edge model's
concave curvature term; ``tests/test_measure_kernel.py`` and the edge module's notes).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from _lit_spheres import match, render
from katimage.segment import default_pipeline

#: fields whose bias the image does not tell today (strict: the test says when that changes)
MISSES = {(20, "absorb", 0.1): "absorbing spheres at R/sigma 5: d_um -2.4 % (limb -0.56 fitted, no curvature), no verdict",
          (20, "phong", 0.05): "lit spheres at R/sigma 14: d_um +2.4 % (limb -0.88, a halo of +0.18 where none is drawn), "
                               "no verdict"}
CASES = [pytest.param(ppd, mode, share, marks=[pytest.mark.xfail(strict=True, reason=MISSES[(ppd, mode, share)])]
                      if (ppd, mode, share) in MISSES else [])
         for ppd in (10, 20) for mode in ("phong", "absorb") for share in ((0.05, 0.1, 0.15) if mode == "phong" else (0.1, 0.15))] \
    + [(10, "flat", 0.1), (20, "flat", 0.1)]


@lru_cache(maxsize=None)
def _field(ppd: int, mode: str, share: float):
    img, truth = render(d_median_px=ppd, mode=mode, psf="gauss", psf_px=share * ppd, seed=ppd + int(100 * share))
    res = default_pipeline().run(img, 1.0, keep_intermediates=False)
    t = res.table
    rel, _, _, _ = match(truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                         img.shape)
    return float(np.median(rel)), float(np.median(np.abs(rel))), [f.code for f in res.findings]


@pytest.mark.slow
@pytest.mark.parametrize("ppd, mode, share", CASES)
def test_biased_diameters_carry_a_warning(ppd, mode, share):
    bias, med, codes = _field(ppd, mode, share)
    if med > 0.02:
        assert {"shading", "blurred"} & set(codes), f"median |error| {100 * med:.1f} % (bias {100 * bias:+.1f} %), verdicts {codes}"
    if mode == "flat":  # no verdict on the diameters; at 10 px/d more than half the spheres lie under the
        # resolution limit, which the PSD's own verdict states (``mostly_unresolved``)
        assert med < 0.01 and not set(codes) - {"mostly_unresolved"}, (med, codes)


@pytest.mark.slow
def test_dense_absorbing_spheres_give_x50():
    """A dense field of nearly equal absorbing spheres (as latex in TEM: 20 px/d, GSD 1.05, about
    40 % covered, half of them in touching pairs, PSF 0.05 d, a gradient): recall 1 and x50 within
    0.5 % of the truth's median (measured: -0.06 %)."""
    img, truth = render(d_median_px=20, gsd=1.05, coverage=0.35, mode="absorb", psf="gauss", psf_px=1.0,
                        touching=0.5, ratio_min=0.9, gap_px=0.5, seed=20)
    t = default_pipeline().run(img, 1.0, keep_intermediates=False).table
    recall, err, x50, x50_true = _x50(img, truth, t)
    assert recall > 0.99 and abs(err) < 0.005, (recall, x50, x50_true)


def _x50(img, truth, t):
    """(recall, relative error of x50, x50, the truth's median diameter of the spheres inside the frame)."""
    from katimage.psd import psd

    _, recall, _, _ = match(truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                            img.shape)
    H, W = img.shape
    r = truth[:, 2] / 2
    inside = (truth[:, 0] - r > 3) & (truth[:, 0] + r < H - 3) & (truth[:, 1] - r > 3) & (truth[:, 1] + r < W - 3)
    x50, x50_true = psd(t).stats["x50_0"], float(np.median(truth[inside, 2]))
    return recall, x50 / x50_true - 1, x50, x50_true


@pytest.mark.slow
@pytest.mark.parametrize("ppd, seed", [(20, 20), (30, 20), (16, 22)])
def test_fringed_absorbing_spheres_give_x50_or_a_warning(ppd, seed):
    """Dense absorbing spheres with a bright Fresnel fringe (a flat ring 1.5 px wide, +0.15 of the
    background: about -0.3 x the spheres' contrast, as latex in a TEM at defocus), PSF 0.05 d.

    The edge model's halo takes the fringe where it can (measured: x50 +0.98 % at 20 px/d,
    -0.29 % at 30 px/d; both were -2.8 % with no verdict while a halo above 0.6 of the contrast
    was refused). At 16 px/d the fringe needs a halo beyond the model's bound: x50
    -2.8 %, and the image warns (``shading``: the refused halo would remove 86 % of the misfit)."""
    img, truth = render(d_median_px=ppd, gsd=1.05, coverage=0.35, mode="absorb", psf="gauss", psf_px=0.05 * ppd,
                        touching=0.5, ratio_min=0.9, gap_px=0.5, fringe=0.15, seed=seed)
    res = default_pipeline().run(img, 1.0, keep_intermediates=False)
    recall, err, _, _ = _x50(img, truth, res.table)
    codes = [f.code for f in res.findings]
    assert recall > 0.99, recall
    assert abs(err) < 0.015 or "shading" in codes, (err, codes, float(res.table["optics_misfit"][0]))
