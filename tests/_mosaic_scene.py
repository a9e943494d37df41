"""Mosaic scenes drawn with plain numpy (nothing shared with katimage's estimator or katimage.synth).

Discs of random diameter at random non-overlapping places (1 px apart at least), an
area-coverage edge, an illumination gradient and Gaussian pixel noise; drawn window by
window (``render(..., y0, x0)``) so a mosaic larger than memory can be written chunk by chunk.
"""

from __future__ import annotations

import numpy as np


def place_discs(shape, n, rng, d_min_px=10.0, d_max_px=26.0, gap_px=1.0, cell_px=64):
    """``(y, x, d)`` arrays [px] of up to ``n`` discs that do not overlap (grid-bucketed rejection)."""
    H, W = shape
    buckets: dict = {}
    ys, xs, ds = [], [], []
    reach = int(np.ceil((d_max_px + gap_px) / cell_px))
    for _ in range(20 * n):
        if len(ds) >= n:
            break
        d = rng.uniform(d_min_px, d_max_px)
        y, x = rng.uniform(0, H), rng.uniform(0, W)
        cy, cx = int(y // cell_px), int(x // cell_px)
        ok = True
        for by in range(cy - reach, cy + reach + 1):
            for bx in range(cx - reach, cx + reach + 1):
                for j in buckets.get((by, bx), ()):
                    if np.hypot(ys[j] - y, xs[j] - x) < (ds[j] + d) / 2 + gap_px:
                        ok = False
                        break
                if not ok:
                    break
            if not ok:
                break
        if ok:
            buckets.setdefault((cy, cx), []).append(len(ds))
            ys.append(y), xs.append(x), ds.append(d)
    return np.array(ys), np.array(xs), np.array(ds)


def render(shape, ys, xs, ds, seed, y0=0, x0=0, full_w=None):
    """uint8 window ``[y0:y0+h, x0:x0+w]`` of the scene (noise seeded by the window origin)."""
    h, w = shape
    full_w = full_w or w
    img = np.full((h, w), 40.0)
    img += 10.0 * (np.arange(x0, x0 + w) / full_w)[None, :]
    sel = np.flatnonzero((ys + ds / 2 + 2 > y0) & (ys - ds / 2 - 2 < y0 + h) & (xs + ds / 2 + 2 > x0) & (xs - ds / 2 - 2 < x0 + w))
    for k in sel:
        y, x, r = ys[k], xs[k], ds[k] / 2
        a, b = int(max(y - r - 2, y0)), int(min(y + r + 3, y0 + h))
        c, e = int(max(x - r - 2, x0)), int(min(x + r + 3, x0 + w))
        yy, xx = np.mgrid[a:b, c:e] + 0.5
        img[a - y0 : b - y0, c - x0 : e - x0] += 150.0 * np.clip(r - np.hypot(yy - y, xx - x) + 0.5, 0.0, 1.0)
    img += np.random.default_rng([seed, y0, x0]).normal(0.0, 3.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)
