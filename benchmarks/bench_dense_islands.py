"""Dense monolayer islands: hexagonally packed, nearly equal spheres (a latex-like TEM field).

A known limit of the default pipeline, measured: islands of touching spheres whose blurred,
thresholded mask is one solid blob (the gaps between three spheres fill in) have no
distance-transform maximum per sphere, and their outline is nearly convex, so the
shape-driven split (``plugins/stages/split.py``) leaves most islands in pieces of several
spheres. The scene is drawn here with numpy/scipy only (shares nothing with katimage):
spheres of 20 px (CV 3 %), islands of 2-7 diameters' radius placed at random, 4 x 4
area sampling, thickness shading (transmission: darker at the centre), Gaussian PSF 1.5 px,
an illumination gradient and vignetting, shot and read noise, 8 bits. Nothing is told to
the pipeline but the pixel size.

Reported per seed: the interior spheres, the detections counted (resolved, not on the
edge), their number-weighted median diameter against the truth's, and the detections
larger than 1.5 diameters (pieces of several spheres).

Usage: ``python benchmarks/bench_dense_islands.py [--seeds 0 1] [--size 1536]``
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import ndimage


def dense_islands(seed: int, d_px: float = 20.0, cv: float = 0.03, size: int = 1536, n_islands: int = 40,
                  fill: float = 0.9, sigma_px: float = 1.5, gradient: float = 0.3):
    """(image uint8, centres (k, 2) [px], diameters (k,) [px], interior (k,) bool)."""
    rng = np.random.default_rng(seed)
    cand = []
    for _ in range(n_islands):
        cy, cx = rng.uniform(0, size, 2)
        R, ang = rng.uniform(2, 7) * d_px, rng.uniform(0, np.pi)
        i, j = np.mgrid[-12:13, -12:13]
        y, x = (i + 0.5 * (j % 2)) * d_px, j * d_px * np.sqrt(3) / 2  # a hexagonal lattice, touching
        inside = (y * y + x * x < R * R) & (rng.uniform(size=y.shape) < fill)
        y, x = y[inside], x[inside]
        cand.append(np.c_[cy + y * np.cos(ang) - x * np.sin(ang), cx + y * np.sin(ang) + x * np.cos(ang)])
    cand = np.concatenate(cand)
    d_all = d_px * np.exp(rng.normal(0, cv, len(cand)))
    from scipy.spatial import cKDTree

    tree, keep = cKDTree(cand), np.ones(len(cand), bool)
    for a, b in sorted(tree.query_pairs(1.2 * d_px)):  # overlapping spheres (islands that meet): first kept
        if keep[a] and keep[b] and np.hypot(*(cand[a] - cand[b])) < 0.5 * (d_all[a] + d_all[b]) - 0.3:
            keep[b] = False
    c, d = cand[keep], d_all[keep]
    inb = (c[:, 0] > -d) & (c[:, 0] < size + d) & (c[:, 1] > -d) & (c[:, 1] < size + d)
    c, d = c[inb], d[inb]
    s = 4
    sub = (np.arange(size * s) + 0.5) / s - 0.5
    thick = np.zeros((size, size))
    for (cy, cx), dd in zip(c, d):
        r = dd / 2
        y0, y1 = max(int(cy - r - 2), 0), min(int(cy + r + 3), size)
        x0, x1 = max(int(cx - r - 2), 0), min(int(cx + r + 3), size)
        if y1 <= y0 or x1 <= x0:
            continue
        yy, xx = sub[y0 * s:y1 * s, None] - cy, sub[None, x0 * s:x1 * s] - cx
        t = np.sqrt(np.clip(1 - (yy**2 + xx**2) / r**2, 0, 1))
        a = ((yy**2 + xx**2 <= r * r) * (0.6 + 0.4 * t)).reshape(y1 - y0, s, x1 - x0, s).mean((1, 3))
        thick[y0:y1, x0:x1] = np.maximum(thick[y0:y1, x0:x1], a)
    yy, xx = np.mgrid[:size, :size] / size
    illum = 1.0 + gradient * (xx - 0.5) + 0.15 * ((yy - 0.5) ** 2 + (xx - 0.5) ** 2)
    img = illum * (0.85 - 0.5 * ndimage.gaussian_filter(thick, sigma_px))
    img = rng.poisson(img * 800) / 800 + rng.normal(0, 0.01, img.shape)
    img = np.clip(img / img.max() * 255, 0, 255).astype(np.uint8)
    interior = (c[:, 0] > d) & (c[:, 0] < size - d) & (c[:, 1] > d) & (c[:, 1] < size - d)
    return img, c, d, interior


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--size", type=int, default=1536)
    args = ap.parse_args(argv)
    from katimage.segment import default_pipeline

    print("| seed | interior spheres | detections counted | x50 found / true [px] | x50 error | detections > 1.5 d |")
    print("|---|---|---|---|---|---|")
    for seed in args.seeds:
        img, c, d, interior = dense_islands(seed, size=args.size)
        t = default_pipeline().run(img, 1.0, keep_intermediates=False).table
        ok = np.asarray(t["resolved"]) & ~np.asarray(t["edge"])
        dd = np.asarray(t["d_um"])[ok]
        x50, x50_true = float(np.median(dd)), float(np.median(d[interior]))
        print(f"| {seed} | {int(interior.sum())} | {int(ok.sum())} | {x50:.2f} / {x50_true:.2f} | "
              f"{100 * (x50 / x50_true - 1):+.1f} % | {int(np.sum(dd > 1.5 * x50_true))} |")


if __name__ == "__main__":
    main()
