"""Particle geometry shared by the measure stage and the synthetic fields.

Miles-Lantuejoul edge weights, the crowding test of bounding boxes, the ImageJ-style
shape descriptors (Feret, hull, perimeter) of pixel outlines, and the holes of a mask
(ImageJ's Fill Holes; the round holes of hollow-looking particles). Core code: no plugin module
is imported here (``katimage.synth`` uses :func:`ml_weights`).

References
----------
.. [1] R. E. Miles (1974), "On the elimination of edge effects in planar sampling";
   C. Lantuejoul (1978). ISO 13322-1:2014, Annex (edge correction of image analysis).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["crowded", "disc", "fill_holes", "hollow_holes", "ml_weights", "outlines", "shapes"]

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


def _flood_outside(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """(M + 2, N + 2) uint8 and the count of its 2s: 2 = background reached from the border, 1 = mask, 0 = hole.

    One 4-connected flood fill from a 1-px frame around the image, in one buffer: OpenCV's
    fill stops at the nonzero pixels of its mask (two pixels larger than the image), so the
    mask is the particles framed by background, the fill writes 2 into it
    (``FLOODFILL_MASK_ONLY``) and the image is a view of the same buffer whose values take no
    part (a range of 255). ``floodFill`` without a mask allocates one of its own: a second
    frame-sized array, the label stage's peak on a crowded field (the same values: test).
    """
    h, w = mask.shape
    buf = np.zeros((h + 4, w + 4), np.uint8)
    buf[2:-2, 2:-2] = mask
    flags = 4 | cv2.FLOODFILL_MASK_ONLY | cv2.FLOODFILL_FIXED_RANGE | (2 << 8)
    outside = cv2.floodFill(buf[1:-1, 1:-1], buf, (0, 0), 0, 255, 255, flags)[0]
    return buf[1:-1, 1:-1], int(outside)


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """(M, N) bool: ``mask`` with every background region not connected to the border filled.

    Background connectivity is 4 (the dual of 8-connected particles), as ImageJ's
    "Fill Holes". One flood fill from a 1-px frame around the image.
    """
    return _flood_outside(mask)[0][1:-1, 1:-1] != 2


HOLLOW_MIN_PX = 10  # holes smaller than this cut no ring (a noise pit)
HOLLOW_ROUND = 0.9  # area over that of the ellipse of the hole's second moments (1: an ellipse)
HOLLOW_RING_SHARE = 0.5  # most mask share in the annulus to twice the hole's radius beyond it
HOLLOW_RING_SHARE_LIT = 0.7  # ... for a centre beyond the background on the side away from the particles
HOLLOW_LIT_SD = 2.0  # that side: the centre's median this many background sd beyond the background's


def _is_hollow(c, region: np.ndarray, mask: np.ndarray, min_px: int, roundness: float, ring_share: float,
               image: np.ndarray | None = None, polarity: str | None = None) -> bool:
    """Whether the background piece outlined by contour ``c`` (its pixels: ``region`` inside ``c``) is a hollow centre."""
    H, W = mask.shape
    x0, y0, w, h = cv2.boundingRect(c)
    if w * h < min_px:
        return False
    own = np.zeros((h, w), np.uint8)
    cv2.drawContours(own, [c], 0, 1, thickness=cv2.FILLED, offset=(-x0, -y0))
    own = own.view(bool) & region[y0:y0 + h, x0:x0 + w]
    yy, xx = np.nonzero(own)
    area = yy.size
    if area < min_px:
        return False
    cy, cx = yy.mean(), xx.mean()
    syy, sxx = ((yy - cy) ** 2).mean() + 1 / 12, ((xx - cx) ** 2).mean() + 1 / 12
    sxy = ((yy - cy) * (xx - cx)).mean()
    if area < roundness * 4.0 * np.pi * np.sqrt(max(syy * sxx - sxy * sxy, 1e-12)):
        return False
    reach = 3.0 * np.sqrt(area / np.pi)
    cy, cx = cy + y0, cx + x0
    # the window: the disc of reach around the centroid, and the piece's own box (a tail may leave the disc)
    a0, a1 = min(max(int(np.floor(cy - reach)), 0), y0), max(min(int(np.ceil(cy + reach)) + 1, H), y0 + h)
    b0, b1 = min(max(int(np.floor(cx - reach)), 0), x0), max(min(int(np.ceil(cx + reach)) + 1, W), x0 + w)
    gy, gx = np.ogrid[a0:a1, b0:b1]
    near = (gy - cy) ** 2 + (gx - cx) ** 2 <= reach * reach
    near[y0 - a0:y0 - a0 + h, x0 - b0:x0 - b0 + w] &= ~own
    m = mask[a0:a1, b0:b1]
    share = np.count_nonzero(near & m) / max(np.count_nonzero(near), 1)
    if share <= ring_share:
        return True
    if image is None or polarity not in ("bright", "dark") or share > HOLLOW_RING_SHARE_LIT:
        return False
    # a thicker ring: hollow when its centre is lit beyond the background, away from the particles'
    # side (a bead's focused light); a pocket of substrate lies at the background's level
    bg = np.asarray(image[a0:a1, b0:b1], np.float64)[near & ~m]
    if bg.size < 20:
        return False
    med = float(np.median(bg))
    sd = 1.4826 * float(np.median(np.abs(bg - med)))
    centre = float(np.median(np.asarray(image[y0:y0 + h, x0:x0 + w], np.float64)[own]))
    away = centre - med if polarity == "dark" else med - centre
    return away > HOLLOW_LIT_SD * sd


def hollow_holes(mask: np.ndarray, *, image: np.ndarray | None = None, polarity: str | None = None,
                 min_px: int = HOLLOW_MIN_PX, roundness: float = HOLLOW_ROUND,
                 ring_share: float = HOLLOW_RING_SHARE) -> np.ndarray:
    """(M, N) bool: the background pieces of ``mask`` that are the hollow centres of single particles.

    A bead seen in bright field (a dark rim around a centre at or above the background), a
    hollow shell or a ring-shaped SEM particle thresholds as a ring. A piece of background is
    taken for such a centre when it is round and the ring around it is thin: its area is at
    least ``min_px``, at least ``roundness`` of the area of the ellipse of its second moments
    (``A / (4 pi sqrt(det S))``, 1 for an ellipse, with the pixel's own 1/12 in each
    variance), and at most ``ring_share`` of the pixels from its outline out to twice its
    equivalent radius ``r_h`` beyond (within ``3 r_h`` of its centroid, the frame's pixels
    only) belong to the mask; or, given the (filtered) ``image`` and the particles' ``polarity``,
    at most ``HOLLOW_RING_SHARE_LIT`` = 0.7 when the piece's median grey lies more than
    ``HOLLOW_LIT_SD`` = 2 robust sd beyond the median of the background pixels of that annulus,
    on the side away from the particles (a bead's centre, lit by the light it focuses; a
    pocket of substrate lies at the background's level). The pieces are the holes (background enclosed by the mask) and
    the pockets that the particles touching the frame cut off from the rest of the background
    (a ring cut open by the frame: its centre reaches the frame).

    Parameters
    ----------
    mask : (M, N) bool ndarray
    image : (M, N) ndarray, optional
        The image the mask was thresholded from.
    polarity : {"bright", "dark"}, optional
        The particles' side of the background.
    min_px : int, optional
    roundness : float, optional
    ring_share : float, optional

    Returns
    -------
    (M, N) bool ndarray
        The hollow centres (False elsewhere; the mask's own pixels are never set).

    Notes
    -----
    Measured (the threshold masks of the default pipeline; pieces of 10 px or more):
    bright-field bead fields (``tests/_bead_fields.py``: dark rims 0.3 of the radius wide,
    12-30 px/d): roundness 0.97-1.00 on nearly every hole; ring share 0.13 for a thin ring
    alone, 0.19 and 0.26 beside one and two touching beads (drawn rings), 0.44-0.72 at 12 px/d,
    where the thresholded rim is as wide as the hole: half the centres have a share over 0.5,
    their median grey lies 1.6-3.9 (1st percentile, median) background sd above the background's;
    the lit rule takes all but 3-6 % of them. A pocket of
    substrate enclosed by touching discs is bounded by their convex outlines (drawn loops of
    n discs): n = 3 roundness 0.65, ring share 1.00; n = 6: 0.93, 0.63; n = 8: 0.97, 0.53;
    n = 12: 0.99, 0.50; n = 20: 1.00, 0.44. The dense islands of ``tests/_truth_fields.py``
    (blurred pockets between packed spheres, roundness up to 0.98) have ring shares of 0.8
    and more; the six AMPIS powder images (gaps among satellites and touching particles), blobs
    and the ``sem_sio2`` images: none passes but one hole of ``2-4_25000``. A loop of a dozen or
    more touching particles around a round gap passes: the split then cuts the disc it
    outlines, as one particle.

    Examples
    --------
    >>> yy, xx = np.mgrid[:40, :40]
    >>> r = np.hypot(yy - 20, xx - 20)
    >>> ring = (r < 12) & (r >= 8)
    >>> int(hollow_holes(ring).sum()) == int((r < 8).sum())
    True
    """
    mask = np.asarray(mask, bool)
    H, W = mask.shape
    holes = fill_holes(mask)
    holes &= ~mask
    out = np.zeros((H, W), np.uint8)
    # the pieces' outlines (no frame-sized label image: the split's peak memory); a piece's
    # pixels are those of its filled outline that are its region's (an island inside stays)
    if holes.any():
        keep = [c for c in cv2.findContours(holes.view(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)[0]
                if _is_hollow(c, holes, mask, min_px, roundness, ring_share, image, polarity)]
        if keep:
            cv2.drawContours(out, keep, -1, 1, thickness=cv2.FILLED)
        out.view(bool)[...] &= holes
    if mask[0].any() or mask[-1].any() or mask[:, 0].any() or mask[:, -1].any():
        # the background reached from the frame, inside a frame of mask: each piece the
        # particles touching the frame cut off is an outer contour of its own (the holes,
        # inside particles, are not); the sea is the one that spans the frame
        sea = np.zeros((H + 2, W + 2), np.uint8)
        np.logical_not(mask, out=sea[1:-1, 1:-1].view(bool))
        sea[1:-1, 1:-1][holes] = 0
        del holes
        region = sea[1:-1, 1:-1].view(bool)
        keep = [c for c in cv2.findContours(sea, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE, offset=(-1, -1))[0]
                if cv2.boundingRect(c)[2] * cv2.boundingRect(c)[3] <= H * W // 4
                and _is_hollow(c, region, mask, min_px, roundness, ring_share, image, polarity)]
        if keep:
            piece = np.zeros((H, W), np.uint8)
            cv2.drawContours(piece, keep, -1, 1, thickness=cv2.FILLED)
            piece.view(bool)[...] &= region
            out |= piece
    return out.view(bool)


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
