"""Figures of the measure stage's module notes: |ECD error| per appearance effect.

Run ``python tests/_measure_figures.py [kinds] [px_per_d,...]`` (slow: about a minute per
row on one core). Scenes: :mod:`_truth_fields` (independent of katimage), two seeds of
768^2 per row; labels from the default pipeline; edge fit (``measure``), sub-pixel
(``measure`` with ``diameter = "subpixel"``), contour
(``measure_contour``) and pixel-count diameters of the same labels, matched to the truth
one to one (recall of the segmentation beside them). ``edge fit``: the default ``d_um``
(edge-profile fit, the integral where ``edge_ok`` is False).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from _truth_fields import match_truth, render_field  # noqa: E402

_PLAIN = dict(highlight=0.0, halo="none", texture=0.0, limb=0.0, gradient=0.0, vignetting=0.0)
KINDS = {
    "flat": dict(_PLAIN),
    "highlight": {**_PLAIN, "highlight": 0.6},
    "halo_bright": {**_PLAIN, "halo": "bright"},
    "halo_dark": {**_PLAIN, "halo": "dark"},
    "texture": {**_PLAIN, "texture": 0.12},
    "limb": {k: v for k, v in _PLAIN.items() if k != "limb"},
    "gradient": {**_PLAIN, "gradient": 0.3, "vignetting": 0.25},
    "psf25": {**_PLAIN, "psf": 0.25},
    "dense": {**_PLAIN, "coverage": 0.35},
    "real": {},
}


def scene(kind: str, d_px: float, seed: int, shape=(768, 768)):
    kw = dict(KINDS[kind])
    psf = kw.pop("psf", 0.1 if kind != "real" else None)
    if psf is not None:
        kw["psf_sigma_px"] = psf * d_px
    return render_field(shape, d_median_px=d_px, gsd=1.1, seed=seed, **kw)


def row(kind: str, d_px: float, seeds=(0, 1)) -> dict:
    from katimage.registry import create
    from katimage.segment import default_pipeline

    errs: dict[str, list] = {"edge fit": [], "sub-pixel": [], "contour": [], "pixel count": []}
    recall = []
    for seed in seeds:
        f = scene(kind, d_px, seed)
        labels = default_pipeline().run(f.image, 1.0).labels
        edge = create("stage", {"use": "measure"}).apply(f.image, labels, 1.0)
        sub = create("stage", {"use": "measure", "diameter": "subpixel"}).apply(f.image, labels, 1.0)
        con = create("stage", {"use": "measure_contour"}).apply(f.image, labels, 1.0)
        y, x = sub["y_um"] - 0.5, sub["x_um"] - 0.5
        for name, d in (("edge fit", edge["d_um"]), ("sub-pixel", sub["d_um"]), ("contour", con["d_um"]),
                        ("pixel count", sub["d_count_um"])):
            m = match_truth(f.truth, y, x, d, edge=sub["edge"], resolved=d >= 0.6 * d_px)
            errs[name].append(m.rel_err)
            if name == "sub-pixel":
                recall.append(m.recall)
    out = {"recall": float(np.mean(recall))}
    for name, e in errs.items():
        a = np.abs(np.concatenate(e))
        out[name] = (100 * float(np.median(a)), 100 * float(np.percentile(a, 95)))
    return out


if __name__ == "__main__":
    kinds = sys.argv[1].split(",") if len(sys.argv) > 1 else list(KINDS)
    sizes = [float(v) for v in sys.argv[2].split(",")] if len(sys.argv) > 2 else [10.0, 20.0]
    for d_px in sizes:
        for kind in kinds:
            r = row(kind, d_px)
            cells = "  ".join(f"{k} {v[0]:.2f} / {v[1]:.1f}" for k, v in r.items() if k != "recall")
            print(f"{d_px:4.0f} px/d  {kind:12s} recall {r['recall']:.2f}  {cells}", flush=True)
