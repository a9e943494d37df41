"""Bead fields drawn without katimage: bright-field rings and fluorescent spheres.

A third renderer, sharing nothing with the estimators nor with the other test renderers
(numpy and scipy only). Beads are placed at random (a share of them in touching pairs),
supersampled, blurred by a Gaussian PSF, lit by a gradient and counted by a Poisson
detector at 12 bits.

- ``"brightfield"``: a transparent bead in transmitted light, slightly out of focus: a dark
  rim ``rim`` of the radius wide at ``-0.5`` of the background, inside it a centre that the
  bead focuses (``+centre`` of the background at the middle, falling as ``1 - (r / r_in)^2``
  to the rim). The centre is at or above the background: a threshold for the dark rim leaves
  it a hole.
- ``"fluorescent"``: the bead's emission goes with its thickness ``sqrt(1 - r^2 / R^2)``
  above a dim background.

The truth is ``(k, 3)`` rows ``(y, x, d)`` [px], pixel-centre convention (pixel ``(i, j)``
has its centre at ``(i, j)``).
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage as ndi


def place(rng, shape, n, d_median_px, cv=0.1, touching=0.0, gap_px=1.0):
    """(k, 3) ``(y, x, d)`` of up to ``n`` beads at random, a share ``touching`` of them in touching pairs."""
    H, W = shape
    out: list[tuple[float, float, float]] = []

    def free(y, x, d, skip=-1):
        return all((y - a) ** 2 + (x - b) ** 2 >= ((d + c) / 2 + gap_px) ** 2
                   for i, (a, b, c) in enumerate(out) if i != skip)

    for _ in range(200 * n):
        if len(out) >= n:
            break
        d = d_median_px * float(np.exp(rng.normal(0.0, cv)))
        y, x = rng.uniform(0, H), rng.uniform(0, W)
        if not free(y, x, d):
            continue
        out.append((y, x, d))
        if len(out) < n and rng.random() < touching / (2.0 - touching):  # beads in pairs: share ``touching``
            d2 = d_median_px * float(np.exp(rng.normal(0.0, cv)))
            th = rng.uniform(0.0, 2.0 * np.pi)
            s = (d + d2) / 2.0 * rng.uniform(0.9, 1.0)  # in contact, slightly flattened
            y2, x2 = y + s * np.sin(th), x + s * np.cos(th)
            if free(y2, x2, d2, skip=len(out) - 1):
                out.append((y2, x2, d2))
    return np.array(out, dtype=np.float64).reshape(-1, 3)


def render(shape, beads, kind="brightfield", *, seed=0, psf_px=1.0, photons=2000.0, rim=0.3, centre=0.25,
           gradient=0.15, ss=4):
    """(M, N) uint16 image of ``beads`` (module notes)."""
    if kind not in ("brightfield", "fluorescent"):
        raise ValueError(f"kind={kind!r}; expected 'brightfield' or 'fluorescent'")
    rng = np.random.default_rng(seed)
    H, W = shape
    acc = np.zeros((H * ss, W * ss), np.float64)
    yy = (np.arange(H * ss) + 0.5) / ss - 0.5
    xx = (np.arange(W * ss) + 0.5) / ss - 0.5
    for y, x, d in beads:
        R = d / 2.0
        i0, i1 = max(int((y - R - 2) * ss), 0), min(int((y + R + 3) * ss), H * ss)
        j0, j1 = max(int((x - R - 2) * ss), 0), min(int((x + R + 3) * ss), W * ss)
        if i0 >= i1 or j0 >= j1:
            continue
        r = np.hypot(yy[i0:i1, None] - y, xx[None, j0:j1] - x)
        if kind == "fluorescent":
            v = np.sqrt(np.clip(1.0 - (r / R) ** 2, 0.0, 1.0))
        else:
            r_in = (1.0 - rim) * R
            v = np.where(r < R, np.where(r >= r_in, -0.5, centre * (1.0 - (r / r_in) ** 2)), 0.0)
        inside = r < R
        acc[i0:i1, j0:j1][inside] = v[inside]  # beads do not overlap: the pixel is the bead's
    img = acc.reshape(H, ss, W, ss).mean(axis=(1, 3))
    img = ndi.gaussian_filter(img, psf_px, mode="nearest")
    light = 1.0 + gradient * (np.arange(W)[None, :] / W - 0.5)
    sig = (0.2 + img) * light if kind == "fluorescent" else (1.0 + img) * light
    counts = rng.poisson(np.clip(sig, 0.0, None) * photons).astype(np.float64)
    return np.clip(np.round(counts / counts.max() * 4000.0), 0, 4095).astype(np.uint16)


def match(truth, y_px, x_px, tol=0.5):
    """(recall, extra objects per bead): one detection within ``tol`` x the radius of each bead's centre."""
    from scipy.spatial import cKDTree

    if len(truth) == 0:
        return float("nan"), float("nan")
    if len(y_px) == 0:
        return 0.0, 0.0
    dist, idx = cKDTree(np.c_[y_px, x_px]).query(truth[:, :2])
    hit = dist < tol * truth[:, 2] / 2.0
    found = np.unique(idx[hit]).size
    return found / len(truth), (len(y_px) - found) / len(truth)
