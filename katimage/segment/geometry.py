"""Particle geometry shared by the measure stage and the synthetic fields.

Miles-Lantuejoul edge weights, the crowding test of bounding boxes, and the ImageJ-style
shape descriptors (Feret, hull, perimeter) of pixel outlines. Core code: no plugin module
is imported here (``katimage.synth`` uses :func:`ml_weights`).

References
----------
.. [1] R. E. Miles (1974), "On the elimination of edge effects in planar sampling";
   C. Lantuejoul (1978). ISO 13322-1:2014, Annex (edge correction of image analysis).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["crowded", "disc", "ml_weights", "outlines", "shapes"]

_CORNERS2 = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.int32)  # pixel corners, doubled


def ml_weights(bbox_w_px, bbox_h_px, image_w_px, image_h_px, edge) -> np.ndarray:
    """Miles-Lantuejoul weights ``W H / ((W - Fx - 1)(H - Fy - 1))``, 0 for edge particles.

    Parameters
    ----------
    bbox_w_px, bbox_h_px : (n,) array-like
        Particle extents Fx, Fy [px] (pixel counts of the bounding box, or the continuous
        extent of a drawn particle: both cover about ``d`` pixel centres).
    image_w_px, image_h_px : float or (n,) array-like
        Field size W, H [px].
    edge : (n,) bool array-like
        Particles touching the border (weight 0).

    Returns
    -------
    (n,) ndarray of float64

    Notes
    -----
    A particle is kept when it touches neither pixel 0 nor pixel ``W - 1`` of a row: its
    first column lies in ``1 .. W - Fx - 1``, so ``W - Fx - 1`` of the ``W`` positions per
    unit of field width keep it (likewise in y) [1]_. The weight is the inverse of that
    share, so that the weighted count of the kept particles estimates the number of
    particles per field without bias (Monte Carlo test in ``tests/test_measure_kernel.py``).
    Particles too large to be kept anywhere (``W - Fx - 1 <= 0``) get 0.

    Examples
    --------
    >>> ml_weights([10], [10], 100, 100, [False])
    array([1.26246686])
    """
    fx, fy, W, H, edge = np.broadcast_arrays(
        np.asarray(bbox_w_px, float), np.asarray(bbox_h_px, float),
        np.asarray(image_w_px, float), np.asarray(image_h_px, float), np.asarray(edge, bool))
    ax, ay = W - fx - 1.0, H - fy - 1.0
    ok = ~edge & (ax > 0) & (ay > 0)
    out = np.zeros(fx.shape)
    out[ok] = W[ok] * H[ok] / (ax[ok] * ay[ok])
    return out


def shapes(outlines, bbox_w_px, bbox_h_px) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Feret max, Feret min, hull area and perimeter [px] of particles from their outlines.

    Parameters
    ----------
    outlines : list of list of (k, 1, 2) int32 ndarray
        The external contours (pixel centres, ``cv2.CHAIN_APPROX_SIMPLE``: it keeps the ends of
        every straight run, so hull and perimeter equal those of the full chain) of each particle.
    bbox_w_px, bbox_h_px : (n,) array-like
        Bounding-box extents of the particles [px].

    Returns
    -------
    feret_max, feret_min, hull_area, perimeter : (n,) ndarray
        Over the pixel corners (ImageJ): the corner hull is the hull ``P`` of the pixel
        centres plus the unit square, so its Feret max is ``max sqrt((|dx| + 1)^2 +
        (|dy| + 1)^2)`` over pairs of vertices of ``P`` (computed for all particles with
        the same vertex count at once) and its area ``area(P) + w + h - 1``; the
        perimeter is that of the pixel-centre contour.
    """
    n = len(outlines)
    fmax, fmin, area, perim = (np.zeros(n) for _ in range(4))
    hulls = []
    for i, cs in enumerate(outlines):
        pts = cs[0] if len(cs) == 1 else np.concatenate(cs)
        perim[i] = sum(cv2.arcLength(c, True) for c in cs)
        h = cv2.convexHull(pts)
        area[i] = cv2.contourArea(h)
        fmin[i] = min(cv2.minAreaRect((2 * h + _CORNERS2).reshape(-1, 2))[1]) / 2
        hulls.append(h)
    area += np.asarray(bbox_w_px, float) + np.asarray(bbox_h_px, float) - 1.0
    size = np.array([len(h) for h in hulls], np.int64)
    for k in np.unique(size):
        sel = np.flatnonzero(size == k)
        pts = np.stack([hulls[i] for i in sel.tolist()]).reshape(sel.size, k, 2).astype(np.int32)
        x, y = pts[..., 0], pts[..., 1]
        dx = np.abs(x[:, :, None] - x[:, None, :])  # exact integer arithmetic, in place
        dy = np.abs(y[:, :, None] - y[:, None, :])
        dx += 1
        dy += 1
        dx *= dx
        dy *= dy
        dx += dy
        fmax[sel] = np.sqrt(dx.max(axis=(1, 2)).astype(np.float64))
    return fmax, fmin, area, perim


def outlines(own_u8: np.ndarray) -> list:
    """External contours of one (h, w) uint8 particle mask (``cv2.CHAIN_APPROX_SIMPLE``)."""
    return list(cv2.findContours(own_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0])


def disc(radius_px: float, strict: bool = False) -> np.ndarray:
    """uint8 structuring element of the integer offsets at distance <= radius (< radius if strict)."""
    k = int(np.floor(radius_px))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    r2 = yy * yy + xx * xx
    return ((r2 < radius_px**2) if strict else (r2 <= radius_px**2)).astype(np.uint8)


def crowded(y0, y1, x0, x1, reach_px: int, *, cell_px: int = 32) -> np.ndarray:
    """(n,) bool: particles whose bounding box grown by ``reach_px`` meets another grown box.

    A particle that is not crowded has no other particle within ``reach_px`` (Chebyshev) of
    any pixel of its grown box, so every background pixel in that box is nearest to it.
    The grown boxes are binned into ``cell_px`` square cells; two boxes that overlap share
    a cell, so only the pairs within a cell are tested: O(n log n + pairs sharing a cell),
    linear in the number of particles at a given density (a sweep along one axis tests
    every pair of boxes in the same rows: 6e7 pairs for 1e5 particles on 16.8 MP).
    """
    ey0, ey1, ex0, ex1 = (np.asarray(v, np.int64) + s * reach_px for v, s in ((y0, -1), (y1, 1), (x0, -1), (x1, 1)))
    n = ey0.size
    out = np.zeros(n, bool)
    if n < 2:
        return out
    c = int(cell_px)
    cy0, cy1 = ey0 // c, (ey1 - 1) // c
    cx0, cx1 = ex0 // c, (ex1 - 1) // c
    nx = cx1 - cx0 + 1
    per = (cy1 - cy0 + 1) * nx
    box = np.repeat(np.arange(n), per)
    k = np.arange(box.size) - np.repeat(np.cumsum(per) - per, per)
    cyy = cy0[box] + k // nx[box]
    cxx = cx0[box] + k % nx[box]
    del k
    key = (cyy - cyy.min()) * (int(cxx.max() - cxx.min()) + 1) + (cxx - cxx.min())
    del cyy, cxx
    order = np.argsort(key, kind="stable")
    key, box = key[order], box[order]
    end = np.searchsorted(key, key, side="right")  # end of each entry's cell
    cnt = end - np.arange(key.size) - 1  # later entries of the same cell
    i = np.repeat(np.arange(key.size), cnt)
    j = i + 1 + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    a, b = box[i], box[j]
    hit = (ex0[a] < ex1[b]) & (ex0[b] < ex1[a]) & (ey0[a] < ey1[b]) & (ey0[b] < ey1[a])
    out[a[hit]] = True
    out[b[hit]] = True
    return out
