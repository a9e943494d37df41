"""Synthetic disk fields for the segmentation tests (rendered by katimage.synth.shapes).

Only placement, blur and noise live here; the exact-coverage rasteriser is the synth
package's (one renderer in the project).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from katimage.synth.shapes import ParticleSet, rasterize


def grid_disks(rng, n_side: int, d_px, pitch_px: float, jitter_px: float = 0.0, pad_px: float = 0.0):
    """Disks on a jittered square grid: (y, x, d) arrays and the field shape."""
    d = np.broadcast_to(np.asarray(d_px, float), (n_side * n_side,)).copy()
    g = (np.arange(n_side) + 0.5) * pitch_px + pad_px
    y, x = np.meshgrid(g, g, indexing="ij")
    y = y.ravel() + rng.uniform(-jitter_px, jitter_px, d.size)
    x = x.ravel() + rng.uniform(-jitter_px, jitter_px, d.size)
    size = int(np.ceil(n_side * pitch_px + 2 * pad_px))
    return y, x, d, (size, size)


def render(y, x, d, shape, rng, *, bg=200.0, fg=60.0, blur_px=1.0, noise=2.0, tilt=0.0):
    """Blurred noisy grey image of disks (dark on bright by default), float64."""
    cov, _, edge = rasterize(ParticleSet(np.asarray(y, float), np.asarray(x, float), np.asarray(d, float)), shape)
    if blur_px > 0:
        cov = ndimage.gaussian_filter(cov, blur_px, mode="nearest", truncate=5.0)
    yy, xx = np.mgrid[0 : shape[0], 0 : shape[1]]
    background = bg * (1.0 + tilt * (xx / shape[1] - 0.5))  # uneven illumination
    img = background + (fg - bg) * cov * (1.0 + tilt * (xx / shape[1] - 0.5))
    if noise > 0:
        img = img + rng.normal(0.0, noise, shape)
    return img, edge


def match(table_y_px, table_x_px, y, x, tol_px):
    """Index of the truth particle nearest to each measured one (-1 beyond tol_px)."""
    from scipy.spatial import cKDTree

    dist, idx = cKDTree(np.c_[y, x]).query(np.c_[table_y_px, table_x_px])
    idx[dist > tol_px] = -1
    return idx
