"""A second independent renderer of sphere fields (numpy/scipy only; shares no code with
katimage nor with ``tests/_truth_fields.py``).

Where ``_truth_fields`` adds appearance effects to flat discs (a limb term, a Gaussian spot
for the highlight, an exponential halo ring), this one draws the physics of two kinds of
micrograph and lets the appearance follow:

- ``"phong"``: bright, opaque spheres lit from one side (diffuse Lambert term plus a
  Blinn-Phong specular spot, shininess 40, the light 35-60 deg above the field at a random
  azimuth): directional shading and a sharp off-centre highlight, as a reflected-light
  micrograph of metal or glass beads;
- ``"absorb"``: dark spheres seen in transmission (Beer-Lambert absorption along the chord
  ``2 R z``, ``z = sqrt(1 - r^2 / R^2)``, plus a small step of scattering contrast at the
  rim): thickness contrast, as a TEM or bright-field image of latex;
- ``"flat"``: uniform discs (the control).

Any mode may add a Fresnel fringe (``fringe``): a flat ring ``fringe_px`` wide just outside
every sphere, of ``fringe`` in units of the background (positive: brighter), as the bright
fringe around absorbing spheres in a TEM at defocus. Rings of neighbours add up; no ring
covers a sphere.

The field is drawn on a grid of ``ss`` x ``ss`` samples per pixel, blurred by the PSF (a
Gaussian, an Airy pattern, or a Gaussian with a 15 % heavy tail) by FFT, averaged over each
pixel (the pixel box), lit by a 25 % linear gradient, and recorded with shot and read noise.
35 % of the particles sit in touching pairs (partner diameter ratio log-uniform in
[0.2, 1]). Pixel ``k`` spans ``[k, k + 1)``: its centre is at ``k + 0.5``.
"""

from __future__ import annotations

import numpy as np
from scipy import fft as sfft
from scipy.spatial import cKDTree


def _place(rng, shape, d, touching, ratio_min, gap_px):
    """(K, 4) array of ``y, x, d, partner`` [px] (partner -1: single)."""
    H, W = shape
    out: list[tuple[float, float, float, int]] = []
    cell = 2.0 * float(np.max(d)) + gap_px
    grid: dict[tuple[int, int], list[int]] = {}

    def free(y, x, r):
        gy, gx = int(y // cell), int(x // cell)
        for key in ((gy + a, gx + b) for a in (-1, 0, 1) for b in (-1, 0, 1)):
            for k in grid.get(key, ()):
                yy, xx, dd, _ = out[k]
                if np.hypot(y - yy, x - xx) < r + dd / 2 + gap_px:
                    return False
        return True

    def add(y, x, dd, partner):
        grid.setdefault((int(y // cell), int(x // cell)), []).append(len(out))
        out.append((y, x, dd, partner))

    for di in d:
        r = di / 2
        for _ in range(100):
            y, x = rng.uniform(r + 2, H - r - 2), rng.uniform(r + 2, W - r - 2)
            if free(y, x, r):
                break
        else:
            continue
        if rng.random() < touching:
            d2 = di * np.exp(rng.uniform(np.log(ratio_min), 0.0))
            a = rng.uniform(0, 2 * np.pi)
            y2, x2 = y + (r + d2 / 2) * np.sin(a), x + (r + d2 / 2) * np.cos(a)
            if d2 / 2 + 2 < y2 < H - d2 / 2 - 2 and d2 / 2 + 2 < x2 < W - d2 / 2 - 2 and free(y2, x2, d2 / 2):
                k = len(out)
                add(y, x, di, k + 1)
                add(y2, x2, d2, k)
                continue
        add(y, x, di, -1)
    return np.array(out, float).reshape(-1, 4)


def _psf(kind, scale_px, ss):
    """PSF sampled on the fine grid (``ss`` samples per px), normalised; ``scale_px``: the
    Gaussian sd (for ``"airy"``: the sd of the Gaussian that best matches its core)."""
    half = int(np.ceil(6 * scale_px * ss)) + 1
    yy, xx = np.mgrid[-half:half + 1, -half:half + 1] / ss
    r = np.hypot(yy, xx)
    if kind == "gauss":
        k = np.exp(-0.5 * (r / scale_px) ** 2)
    elif kind == "gauss_tail":
        k = 0.85 * np.exp(-0.5 * (r / scale_px) ** 2) / scale_px**2 \
            + 0.15 * (1.0 + (r / (2 * scale_px)) ** 2) ** -1.5 / (4 * scale_px**2)
    elif kind == "airy":
        from scipy.special import j1

        v = np.pi * r / (1.05 * scale_px) + 1e-12
        k = (2 * j1(v) / v) ** 2
    else:
        raise ValueError(f"psf={kind!r}; expected 'gauss', 'gauss_tail' or 'airy'")
    return k / k.sum()


def render(shape=(1024, 1024), *, d_median_px=10.0, gsd=1.15, coverage=0.15, mode="phong", psf="gauss",
           psf_px=1.0, touching=0.35, ratio_min=0.2, gap_px=1.5, photons=1500.0, read_sd=0.006, bits=12, ss=4,
           fringe=0.0, fringe_px=1.5, seed=0):
    """Draw one field.

    Returns
    -------
    image : (M, N) uint16 (``bits > 8``) or uint8 ndarray
    truth : (K, 4) ndarray
        ``y, x`` (pixel-centre convention: a pixel's centre at integer coordinates), ``d``
        (exact diameter) [px] and the row of the touching partner (-1: none).
    """
    if mode not in ("phong", "absorb", "flat"):
        raise ValueError(f"mode={mode!r}; expected 'phong', 'absorb' or 'flat'")
    rng = np.random.default_rng(seed)
    H, W = shape
    n = int(coverage * H * W / (np.pi / 4 * d_median_px**2 * np.exp(2 * np.log(gsd) ** 2)))
    P = _place(rng, shape, d_median_px * np.exp(rng.normal(0, np.log(gsd), n)), touching, ratio_min, gap_px)
    fine = np.zeros((H * ss, W * ss), np.float32)  # signal - 1 (the background is 1)
    az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(35, 60))
    light = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    half = light + np.array([0.0, 0.0, 1.0])
    half /= np.linalg.norm(half)
    c = rng.uniform(0.5, 0.9)
    k_abs = rng.uniform(0.4, 0.8)  # absorption along the diameter (optical depth)
    pad = 1.0 + (fringe_px if fringe else 0.0)
    body = np.zeros(fine.shape, bool) if fringe else None
    rings = []
    for y, x, d, _ in P:
        R = d / 2
        y0, y1 = max(int((y - R - pad) * ss), 0), min(int(np.ceil((y + R + pad) * ss)), H * ss)  # within the frame
        x0, x1 = max(int((x - R - pad) * ss), 0), min(int(np.ceil((x + R + pad) * ss)), W * ss)
        Y, X = np.meshgrid((np.arange(y0, y1) + 0.5) / ss - y, (np.arange(x0, x1) + 0.5) / ss - x, indexing="ij")
        rr2 = (Y**2 + X**2) / R**2
        inside = rr2 < 1
        z = np.sqrt(np.clip(1 - rr2, 0, 1))
        if mode == "flat":
            val = np.full_like(z, c)
        elif mode == "phong":
            nx, ny = X / R, Y / R
            diffuse = np.clip(nx * light[0] + ny * light[1] + z * light[2], 0, None)
            spec = np.clip(nx * half[0] + ny * half[1] + z * half[2], 0, None) ** 40
            val = c * (0.45 + 0.55 * diffuse) + 0.8 * c * spec
        else:
            val = np.exp(-k_abs * z) * (1 - 0.15 * c) - 1.0
        fine[y0:y1, x0:x1][inside] = val[inside]
        if fringe:
            body[y0:y1, x0:x1] |= inside
            rings.append((y0, y1, x0, x1, ~inside & (np.sqrt(rr2) * R - R < fringe_px)))
    for y0, y1, x0, x1, ring in rings:  # outside every sphere
        fine[y0:y1, x0:x1] += np.where(ring & ~body[y0:y1, x0:x1], np.float32(fringe), np.float32(0))
    ker = _psf(psf, psf_px, ss)
    full = (fine.shape[0] + ker.shape[0], fine.shape[1] + ker.shape[1])
    blurred = sfft.irfft2(sfft.rfft2(fine, s=full) * sfft.rfft2(ker, s=full), s=full)
    h0, w0 = ker.shape[0] // 2, ker.shape[1] // 2
    img = 1.0 + blurred[h0:h0 + H * ss, w0:w0 + W * ss].reshape(H, ss, W, ss).mean((1, 3))
    gy, gx = np.mgrid[0:H, 0:W] / max(H, W)
    a = rng.uniform(0, 2 * np.pi)
    img *= 1 + 0.25 * ((gy - 0.5) * np.sin(a) + (gx - 0.5) * np.cos(a))
    top = 2**bits - 1
    e = rng.poisson(np.clip(img, 0, None) * photons).astype(float) + rng.normal(0, read_sd * photons, img.shape)
    out = np.clip(np.rint(e * 0.8 * top / (img.max() * photons)), 0, top).astype(np.uint16 if bits > 8 else np.uint8)
    truth = P.copy()
    truth[:, :2] -= 0.5  # pixel-centre convention
    return out, truth


def match(truth, y, x, d, shape, *, edge_px=3.0):
    """Relative diameter errors of detections matched one to one with interior truth particles.

    A detection matches the nearest truth centre within 0.35 of its diameter; of several, the
    nearest is kept. Returns ``(rel_err, recall, truth_rows, detection_rows)``; recall is over
    the particles at least ``edge_px`` from the border.
    """
    H, W = shape
    r = truth[:, 2] / 2
    interior = ((truth[:, 0] - r > edge_px) & (truth[:, 0] + r < H - edge_px)
                & (truth[:, 1] - r > edge_px) & (truth[:, 1] + r < W - edge_px))
    if not len(y):
        return np.array([]), 0.0, np.array([], int), np.array([], int)
    dist, j = cKDTree(truth[:, :2]).query(np.c_[y, x])
    best: dict[int, int] = {}
    for i in np.flatnonzero(dist < 0.35 * truth[j, 2]):
        if j[i] not in best or dist[i] < dist[best[j[i]]]:
            best[int(j[i])] = int(i)
    ti = np.array(sorted(k for k in best if interior[k]), int)
    di = np.array([best[k] for k in ti], int)
    rel = np.asarray(d)[di] / truth[ti, 2] - 1 if ti.size else np.array([])
    return rel, len(ti) / max(int(interior.sum()), 1), ti, di
