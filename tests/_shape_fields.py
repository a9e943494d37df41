"""Fields of flat, non-round particles drawn without katimage: ellipses and lobed outlines.

A fourth renderer (numpy and scipy only). Each particle is an ellipse of aspect ratio
``a / b`` drawn in a range, or a lobed outline (the ellipse's radius times
``1 + 0.12 cos(k phi + phase)``, ``k`` = 5-8 lobes), at random orientation and place (no
contact), supersampled 4 x, blurred by a Gaussian PSF and counted by a Poisson detector at
8 bits. The truth is the drawn area's equivalent circle diameter.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi


def render(seed, shape=(1024, 1024), *, d_median_px=20.0, coverage=0.12, outline="ellipse", aspect=(1.2, 2.0),
           psf_px=1.0, photons=500.0, ss=4):
    """(image (M, N) uint8, truth (k, 3) rows ``(y, x, ECD)`` [px], pixel-centre convention)."""
    if outline not in ("ellipse", "lobed"):
        raise ValueError(f"outline={outline!r}; expected 'ellipse' or 'lobed'")
    rng = np.random.default_rng(seed)
    H, W = shape
    n = int(coverage * H * W / (np.pi * d_median_px**2 / 4))
    acc = np.zeros((H * ss, W * ss), np.float32)
    yy = (np.arange(H * ss) + 0.5) / ss - 0.5
    xx = (np.arange(W * ss) + 0.5) / ss - 0.5
    truth, placed = [], []
    for _ in range(30 * n):
        if len(truth) >= n:
            break
        d = d_median_px * float(np.exp(rng.normal(0.0, 0.15)))
        ar = rng.uniform(*aspect)
        a, b = d / 2 * np.sqrt(ar), d / 2 / np.sqrt(ar)
        ext = a * (1.13 if outline == "lobed" else 1.0)
        th = rng.uniform(0.0, np.pi)
        y, x = rng.uniform(ext + 2, H - ext - 2), rng.uniform(ext + 2, W - ext - 2)
        if any((y - p) ** 2 + (x - q) ** 2 < (ext + e + 2) ** 2 for p, q, e in placed):
            continue
        placed.append((y, x, ext))
        i0, i1 = int((y - ext - 2) * ss), int((y + ext + 3) * ss)
        j0, j1 = int((x - ext - 2) * ss), int((x + ext + 3) * ss)
        dy, dx = yy[i0:i1, None] - y, xx[None, j0:j1] - x
        u, v = dx * np.cos(th) + dy * np.sin(th), -dx * np.sin(th) + dy * np.cos(th)
        rad = np.hypot(u / a, v / b)
        if outline == "lobed":
            k = rng.integers(5, 9)
            inside = rad <= 1.0 + 0.12 * np.cos(k * np.arctan2(v / b, u / a) + rng.uniform(0, 2 * np.pi))
        else:
            inside = rad <= 1.0
        acc[i0:i1, j0:j1][inside] = 1.0
        truth.append((y, x, 2.0 * np.sqrt(inside.sum() / ss**2 / np.pi)))
    img = ndi.gaussian_filter(acc.reshape(H, ss, W, ss).mean(axis=(1, 3)), psf_px)
    counts = rng.poisson((0.3 + 0.5 * img) * photons) / photons
    return np.clip(counts * 200.0, 0, 255).astype(np.uint8), np.array(truth).reshape(-1, 3)
