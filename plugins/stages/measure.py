"""Built-in measure stage: pixel-count and sub-pixel (partial-area) diameters, shape, trust flags.

Sub-pixel area (partial-area / grey-level integral)
---------------------------------------------------
A blurred, sampled particle of true area A on a background of level ``bg`` with
foreground level ``fg`` satisfies ``sum_p (I_p - bg) = A (fg - bg)`` over any window
that contains the whole blur spread, for any symmetric PSF (the PSF integrates to 1)
and whatever the threshold. Per particle:

1. *zone*: the particle's pixels plus the background pixels within ``margin_px`` of it
   that are nearer to it than to any other particle (a distance-based watershed
   partition of the window by the labels, so a touching neighbour's light is excluded);
2. *background*: median grey of the annulus ``margin_px < distance <= margin_px +
   bg_width_px`` that is also farther than ``margin_px`` from every other particle
   (local, so uneven illumination cancels);
3. *foreground*: median grey of the core, the particle pixels at least ``core_depth_px``
   inside its label boundary; particles too small to have a core use the median
   foreground of the image's other particles (reported in ``fg_local``);
4. ``area = sum_zone (I - bg) / (fg - bg)``, ``d = 2 sqrt(area / pi)``.

The pixel-count ECD (``d_count_um``) is reported beside it. ``margin_px`` must cover the
blur (>= 3 sigma of the PSF, plus the threshold offset of the label boundary).

Trust rules: ``px_per_d = d / px``; ``resolved = px_per_d >= min_px_per_d`` (the paper's
10 px per diameter); edge-touching particles are flagged, get ``ml_weight = 0``; the
others carry the Miles-Lantuejoul weight ``W H / ((W - Fx)(H - Fy))`` (Fx, Fy the
bounding-box extents [px]) that makes edge exclusion unbiased [1]_.

Shape (ImageJ conventions, from the outline through pixel corners): Feret max = largest
caliper of the convex hull of pixel corners, Feret min = its smallest caliper width,
solidity = pixel area / hull area, circularity = 4 pi area / perimeter^2 with the
perimeter of the pixel-centre contour (capped at 1).

References
----------
.. [1] R. E. Miles (1974), "On the elimination of edge effects in planar sampling";
   C. Lantuejoul (1978). ISO 13322-1:2014, Annex (edge correction of image analysis).
"""

from __future__ import annotations

import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.segment.stages import MeasureStage
from katimage.table import Table

__all__ = ["Measure", "ml_weights"]

_CORNERS2 = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.int32)  # pixel corners, doubled
_ROWS_PER_STRIP = 512  # the whole-image pass works in row strips (bounded temporaries)
_OWNERS_PER_HIST = 4095  # particles per (owner, grey) histogram of a strip: <= 4 MB of bins


def ml_weights(bbox_w_px, bbox_h_px, image_w_px, image_h_px, edge) -> np.ndarray:
    """Miles-Lantuejoul weights ``W H / ((W - Fx)(H - Fy))``, 0 for edge particles.

    Parameters
    ----------
    bbox_w_px, bbox_h_px : (n,) array-like
        Particle extents Fx, Fy [px].
    image_w_px, image_h_px : float or (n,) array-like
        Field size W, H [px].
    edge : (n,) bool array-like
        Particles touching the border (weight 0).

    Returns
    -------
    (n,) ndarray of float64

    Examples
    --------
    >>> ml_weights([10], [10], 100, 100, [False])
    array([1.2345679])
    """
    fx, fy, W, H, edge = np.broadcast_arrays(
        np.asarray(bbox_w_px, float), np.asarray(bbox_h_px, float),
        np.asarray(image_w_px, float), np.asarray(image_h_px, float), np.asarray(edge, bool))
    ok = ~edge & (W - fx > 0) & (H - fy > 0)
    out = np.zeros(fx.shape)
    out[ok] = W[ok] * H[ok] / ((W[ok] - fx[ok]) * (H[ok] - fy[ok]))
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


def _outlines(own_u8: np.ndarray) -> list:
    """External contours of one (h, w) uint8 particle mask."""
    return list(cv2.findContours(own_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)[0])


def _disc(radius_px: float, strict: bool = False) -> np.ndarray:
    """uint8 structuring element of the offsets at distance <= radius (< radius if strict)."""
    k = int(np.floor(radius_px))
    yy, xx = np.mgrid[-k : k + 1, -k : k + 1]
    r2 = yy * yy + xx * xx
    return ((r2 < radius_px**2) if strict else (r2 <= radius_px**2)).astype(np.uint8)


def crowded(y0, y1, x0, x1, reach_px: int) -> np.ndarray:
    """(n,) bool: particles whose bounding box grown by ``reach_px`` meets another grown box.

    A particle that is not crowded has no other particle within ``reach_px`` (Chebyshev) of
    any pixel of its grown box, so every background pixel in that box is nearest to it.
    Sort-and-sweep on the top edges: O(n log n + pairs overlapping in y).
    """
    ey0, ey1, ex0, ex1 = (np.asarray(v, np.int64) + s * reach_px for v, s in ((y0, -1), (y1, 1), (x0, -1), (x1, 1)))
    n = ey0.size
    out = np.zeros(n, bool)
    if n < 2:
        return out
    order = np.argsort(ey0, kind="stable")
    top = ey0[order]
    end = np.searchsorted(top, ey1[order], side="left")  # boxes starting above my bottom
    cnt = np.maximum(end - np.arange(n) - 1, 0)
    i = np.repeat(np.arange(n), cnt)
    j = i + 1 + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    a, b = order[i], order[j]
    hit = (ex0[a] < ex1[b]) & (ex0[b] < ex1[a])
    out[a[hit]] = True
    out[b[hit]] = True
    return out


def grouped_median(group: np.ndarray, values: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """Median of ``values`` per group id 0..n_groups-1 (as :func:`numpy.median`), and counts.

    One sort by (group, value) for all groups; groups without values get NaN.
    """
    order = np.lexsort((values, group))
    v = values[order].astype(np.float64)
    cnt = np.bincount(group, minlength=n_groups)
    start = np.cumsum(cnt) - cnt
    med = np.full(n_groups, np.nan)
    ok = cnt > 0
    lo = start[ok] + (cnt[ok] - 1) // 2
    hi = start[ok] + cnt[ok] // 2
    med[ok] = 0.5 * (v[lo] + v[hi])
    return med, cnt


def _hist_median(hist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-row median of grey values 0..255 from (n, 256) counts (as :func:`numpy.median`), and counts."""
    cnt = hist.sum(1)
    cum = np.cumsum(hist, axis=1)
    lo = np.argmax(cum >= ((cnt + 1) // 2)[:, None], axis=1)
    hi = np.argmax(cum >= (cnt // 2 + 1)[:, None], axis=1)
    med = np.where(cnt > 0, 0.5 * (lo + hi), np.nan)
    return med, cnt


def _levels(parts: list, u8: bool, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-label median and count of grey samples: summed (n * 256) histograms (uint8) or (label, grey) lists."""
    if u8:
        return _hist_median(sum(parts).reshape(n, 256))
    lab = np.concatenate([p[0] for p in parts])
    return grouped_median(lab, np.concatenate([p[1] for p in parts]), n)


def _box_moments(integral: np.ndarray, by0, by1, bx0, bx1) -> list[np.ndarray]:
    """Count and first moments (sums of row and column indices) of a 0/1 mask over boxes.

    ``integral`` is the mask's (h + 1, w + 1) integral image; the boxes are ``[by0, by1) x
    [bx0, bx1)``. The moments are ``sum_t t * (count of line t)`` over the box's rows
    (columns), each line count a difference of the integral: exact integers.
    """
    I = integral
    out = [(I[by1, bx1] - I[by0, bx1] - I[by1, bx0] + I[by0, bx0]).astype(np.float64)]
    for lo, hi, a, b, along_rows in ((by0, by1, bx0, bx1, True), (bx0, bx1, by0, by1, False)):
        size = hi - lo
        k = np.repeat(np.arange(size.size), size)
        t = np.arange(k.size) - np.repeat(np.cumsum(size) - size, size) + lo[k]  # row (column) index
        if along_rows:  # pixels of row t inside the box
            line = I[t + 1, b[k]] - I[t, b[k]] - I[t + 1, a[k]] + I[t, a[k]]
        else:
            line = I[b[k], t + 1] - I[b[k], t] - I[a[k], t + 1] + I[a[k], t]
        out.append(np.bincount(k, weights=(t * line).astype(np.float64), minlength=size.size))
    return out


def _owned_samples(grey, cls, ey0, ey1, ex0, ex1, r0):
    """Grey samples of the pixel classes ``cls`` (1..3, 0 = none) of a strip in each owner's box.

    ``grey`` and ``cls`` are (h, w) strips whose first row is image row ``r0``; the owner
    boxes ``[ey0, ey1) x [ex0, ex1)`` (image rows) are disjoint.

    Returns
    -------
    (k, 4, 256) int32 ndarray (uint8 ``grey``)
        Grey histograms per owner and class (cv2.calcHist over (owner * 4 + class, grey),
        the index split in bytes).
    (owner, class, grey) tuple of 1-D arrays (other dtypes)
        The samples of class > 0, ``owner`` 0..k-1.
    """
    h, w = grey.shape
    oy0, oy1 = (np.clip(v - r0, 0, h).tolist() for v in (ey0, ey1))
    k = len(oy0)
    if grey.dtype != np.uint8:
        owner = np.zeros((h, w), np.int32)
        for i, (a, b, c, d) in enumerate(zip(oy0, oy1, ex0.tolist(), ex1.tolist()), 1):
            owner[a:b, c:d] = i
        px = np.flatnonzero(cls.view(bool) & (owner > 0))
        return owner.ravel()[px] - 1, cls.ravel()[px], grey.ravel()[px]
    out = np.zeros((k, 4, 256), np.int32)
    owner = np.zeros((h, w), np.uint16)
    byte = (1, 0) if sys.byteorder == "little" else (0, 1)  # (high, low) byte of the index
    for c0 in range(0, k, _OWNERS_PER_HIST):
        c1 = min(c0 + _OWNERS_PER_HIST, k)
        if c0:
            owner[:] = 0
        for i, (a, b, c, d) in enumerate(zip(oy0[c0:c1], oy1[c0:c1], ex0[c0:c1].tolist(), ex1[c0:c1].tolist()), 1):
            owner[a:b, c:d] = i
        owner <<= 2
        owner |= cls
        nhi = 4 * (c1 - c0 + 1) + 255 >> 8
        hist = cv2.calcHist([owner.view(np.uint8).reshape(h, w, 2), grey], [*byte, 2], cls,
                            [nhi, 256, 256], [0, nhi, 0, 256, 0, 256])
        out[c0:c1] = hist.reshape(nhi * 64, 4, 256)[1 : c1 - c0 + 1]  # float32 counts < 2^24: exact
    return out


@register
@dataclass(frozen=True)
class Measure(MeasureStage):
    """Particle table: sub-pixel and pixel-count ECD, Feret, circularity, solidity, trust flags."""

    name = "measure"
    min_px_per_d: float = param(10.0, unit="px", min=0.0, help="particles with fewer px per diameter are unresolved")
    margin_px: float = param(4.0, unit="px", min=0.0, max=100.0, help="blur margin around each particle (>= 3 PSF sigma)")
    bg_width_px: float = param(3.0, unit="px", min=1.0, max=100.0, help="width of the local background annulus")
    core_depth_px: float = param(3.0, unit="px", min=1.0, max=100.0, help="depth inside the label of the foreground core")
    diameter: str = param("subpixel", choices=("subpixel", "count"), help="which ECD is d_um")
    shape: bool = param(True, help="compute Feret, circularity, solidity")
    accepts_slices = True

    def apply(self, image: np.ndarray, labels: np.ndarray, px_um: float, image_name: str = "", *,
              slices: list | None = None) -> Table:
        """Measure every label.

        Parameters
        ----------
        image : (M, N) ndarray
            Grey image the partial areas are integrated on (the unfiltered micrograph).
        labels : (M, N) int ndarray
            Labels 1..n (0 = background).
        px_um : float
            Pixel size [um/px].
        image_name : str
            Value of the ``image`` column.
        slices : list of (slice, slice) or None, optional
            ``scipy.ndimage.find_objects(labels)`` when the caller has it (the label
            stage's :meth:`~katimage.segment.stages.LabelStage.apply_with_slices`);
            None computes it.

        Returns
        -------
        Table
            The particle table of :mod:`katimage.table`, plus ``feret_max_um,
            feret_min_um, circularity, solidity, bbox_w_px, bbox_h_px, bg_grey, fg_grey,
            fg_local``.

        Notes
        -----
        Particles with no other particle within ``margin_px + bg_width_px`` of their
        bounding box (the usual case) are measured together in whole-image passes over
        row strips (one erosion and two disc dilations of the particle mask give the
        core, zone and annulus exactly; their zone and annulus need no nearest-label
        partition). In a strip, counts and centroid sums come from box sums of the
        particle mask's integral image, and zone sums and core/annulus medians from one
        (particle, pixel class, grey) histogram (``cv2.calcHist``; uint8 images) or
        from the gathered samples (other dtypes).
        Crowded particles (touching or close neighbours) are measured one by one in
        their window with the nearest-label partition of the module notes. Both paths
        compute the same quantities.
        """
        from katimage._validate import positive

        px_um = positive("px_um", px_um, fix="give the pixel size [um/px]")
        labels = np.ascontiguousarray(labels, dtype=np.int32)
        H, W = labels.shape
        if slices is None:
            slices = ndimage.find_objects(labels)
        ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=np.int64)
        n = ids.size
        box = np.array([(s[0].start, s[0].stop, s[1].start, s[1].stop) for s in slices if s is not None],
                       dtype=np.int64).reshape(n, 4)
        y0, y1, x0, x1 = box.T
        reach = int(np.ceil(max(self.margin_px + self.bg_width_px, self.core_depth_px))) + 1
        crowd = crowded(y0, y1, x0, x1, reach)
        cols = {k: np.zeros(n) for k in (
            "cy", "cx", "count", "zsum", "znum", "bg", "fg", "fmax", "fmin", "hull", "perim")}
        cols["bh"], cols["bw"] = (y1 - y0).astype(float), (x1 - x0).astype(float)
        fg_ok = np.zeros(n, bool)
        bg_ok = np.zeros(n, bool)
        edge = (y0 == 0) | (x0 == 0) | (y1 == H) | (x1 == W)
        outlines: list = [None] * n
        if n:
            self._isolated(image, labels, ids, box, ~crowd, reach, cols, fg_ok, bg_ok, outlines)
        for j in np.flatnonzero(crowd).tolist():
            self._crowded_one(image, labels, int(ids[j]), slices[ids[j] - 1], reach, cols, j, fg_ok, bg_ok, outlines)
        if self.shape and crowd.any():
            j = np.flatnonzero(crowd)
            shaped = shapes([outlines[i] for i in j.tolist()], cols["bw"][j], cols["bh"][j])
            for key, v in zip(("fmax", "fmin", "hull", "perim"), shaped):
                cols[key][j] = v
        return self._table(cols, ids, fg_ok, bg_ok, edge, px_um, image_name, H, W)

    def _isolated(self, image, labels, ids, box, iso, reach, cols, fg_ok, bg_ok, outlines) -> None:
        """Whole-image pass (row strips) for the particles ``iso``; fills their rows of ``cols``."""
        H, W = labels.shape
        top = int(ids[-1])
        is_iso = np.zeros(top + 1, bool)
        is_iso[ids[iso]] = True
        row = np.zeros(top + 1, np.int64)
        row[ids] = np.arange(ids.size)
        m, R = self.margin_px, self.margin_px + self.bg_width_px
        kernel = _disc(self.core_depth_px, strict=True)  # distance >= depth <=> erosion by the open disc
        near_k, far_k = _disc(m), _disc(R)  # distance <= m, <= R <=> dilation by the closed disc
        y0, y1, x0, x1 = box.T
        ey0, ey1 = np.maximum(y0 - reach, 0), np.minimum(y1 + reach, H)
        ex0, ex1 = np.maximum(x0 - reach, 0), np.minimum(x1 + reach, W)
        pad = reach + 1
        u8 = image.dtype == np.uint8
        if u8:
            image = np.ascontiguousarray(image)

        def strip(r0: int):
            r1 = min(r0 + _ROWS_PER_STRIP, H)
            sel = np.flatnonzero(iso & (ey0 < r1) & (ey1 > r0))
            if not sel.size:
                return None
            a, b = max(r0 - pad, 0), min(r1 + pad, H)
            fg = cv2.bitwise_and(cv2.compare(labels[a:b], 0, cv2.CMP_NE), 1)  # 1 = particle
            inner = slice(r0 - a, r1 - a)
            near = cv2.dilate(fg, near_k)[inner]  # within m of a particle (zone)
            ann = cv2.subtract(cv2.dilate(fg, far_k)[inner], near)  # m < distance <= R
            cls = cv2.add(near, cv2.erode(fg, kernel)[inner])  # 1 zone, 2 core, 3 annulus
            cls = cv2.scaleAdd(ann, 3.0, cls)
            # A grown box holds no pixel within R of another particle: box sums of the
            # particle mask's integral image give count and centroid sums exactly.
            by0, by1 = np.maximum(ey0[sel], r0) - r0, np.minimum(ey1[sel], r1) - r0
            count, sy, sx = _box_moments(cv2.integral(fg[inner], sdepth=cv2.CV_32S), by0, by1, ex0[sel], ex1[sel])
            del fg, near, ann
            sy += r0 * count
            got = _owned_samples(image[r0:r1], cls, ey0[sel], ey1[sel], ex0[sel], ex1[sel], r0)
            if u8:
                zone = got[:, 1] + got[:, 2]
                zsum, znum = zone @ np.arange(256.0), zone.sum(1).astype(np.float64)
                levels = [got[:, 2], got[:, 3]]
            else:
                i, c, g = got
                z = c <= 2
                zsum = np.bincount(i[z], weights=g[z], minlength=sel.size)
                znum = np.bincount(i[z], minlength=sel.size).astype(np.float64)
                levels = [(sel[i[c == v]], g[c == v]) for v in (2, 3)]
            return sel, (count, sy, sx, zsum, znum), levels

        shape_job = None
        if self.shape:
            fgmask = cv2.compare(labels, 0, cv2.CMP_NE)
            contours, hier = cv2.findContours(fgmask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
            del fgmask
            if contours:
                start = np.array([c[0, 0] for c in contours]).reshape(-1, 2)
                k = labels[start[:, 1], start[:, 0]]
                take = np.flatnonzero((hier[0][:, 3] == -1) & is_iso[k])  # outer outlines of isolated particles
                for i, jj in zip(take.tolist(), row[k[take]].tolist()):
                    outlines[jj] = [contours[i]]
            for jj in np.flatnonzero(iso).tolist():
                if outlines[jj] is None:  # pragma: no cover - every particle has an outer outline
                    sy, sx = slice(*box[jj, :2]), slice(*box[jj, 2:])
                    outlines[jj] = _outlines((labels[sy, sx] == ids[jj]).view(np.uint8).copy())

        n = ids.size
        sums = [np.zeros(n) for _ in range(5)]  # count, sum y, sum x, zone grey sum, zone count
        levels: list[list] = [[(np.zeros(0, np.int64), np.zeros(0))] for _ in range(2)]
        if u8:
            levels = [[np.zeros((n, 256), np.int32)], [np.zeros((n, 256), np.int32)]]
        # Feret/hull in one worker thread (cv2 releases the GIL) while the strips run in this
        # thread: their temporaries reuse this thread's freed heap (a worker thread's malloc
        # arena would add to the peak RSS); cv2's morphology is itself multi-threaded.
        with ThreadPoolExecutor(max_workers=1) as pool:
            if self.shape:
                jobs = np.flatnonzero(iso)
                shape_job = pool.submit(shapes, [outlines[i] for i in jobs.tolist()], cols["bw"][jobs], cols["bh"][jobs])
            for out in map(strip, range(0, H, _ROWS_PER_STRIP)):
                if out is None:
                    continue
                sel, part, lv = out
                for acc, v in zip(sums, part):
                    acc[sel] += v
                for acc, v in zip(levels, lv):
                    if u8:
                        acc[0][sel] += v  # counts < 2^31
                    else:
                        acc.append(v)
            if shape_job is not None:
                for key, v in zip(("fmax", "fmin", "hull", "perim"), shape_job.result()):
                    cols[key][jobs] = v
        core, ann = (_levels(acc, u8, n) for acc in levels)
        j = np.flatnonzero(iso)
        cnt = sums[0][j]
        cols["count"][j] = cnt
        cols["cy"][j] = sums[1][j] / cnt
        cols["cx"][j] = sums[2][j] / cnt
        cols["zsum"][j] = sums[3][j]
        cols["znum"][j] = sums[4][j]
        for (med, num), key, ok in ((ann, "bg", bg_ok), (core, "fg", fg_ok)):
            ok[j] = num[j] > 0
            cols[key][j] = np.where(ok[j], med[j], 0.0)

    def _crowded_one(self, image, labels, lab, sl, reach, cols, j, fg_ok, bg_ok, outlines) -> None:
        """One crowded particle in its window, with the nearest-label partition (module notes)."""
        H, W = labels.shape
        m, bw_px, depth = self.margin_px, self.margin_px + self.bg_width_px, self.core_depth_px
        sy, sx = sl
        y0, y1, x0, x1 = max(sy.start - reach, 0), min(sy.stop + reach, H), max(sx.start - reach, 0), min(sx.stop + reach, W)
        L = labels[y0:y1, x0:x1]
        own = L == lab
        own_u8 = own.view(np.uint8)
        grey = image[y0:y1, x0:x1]
        d_own = cv2.distanceTransform(1 - own_u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        bgpix = L == 0
        other = ~bgpix & ~own
        d_other = cv2.distanceTransform((~other).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        zone = own | (bgpix & (d_own <= m) & (d_own <= d_other))
        ann = bgpix & (d_own > m) & (d_own <= bw_px) & (d_other > m)
        core = cv2.distanceTransform(own_u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) >= depth
        ys, xs = np.nonzero(own)
        cols["count"][j] = ys.size
        cols["cy"][j] = ys.sum() / ys.size + y0
        cols["cx"][j] = xs.sum() / xs.size + x0
        zvals = grey[zone]
        cols["zsum"][j] = zvals.sum(dtype=np.float64)
        cols["znum"][j] = zvals.size
        if ann.any():
            cols["bg"][j] = np.median(grey[ann])
            bg_ok[j] = True
        if core.any():
            cols["fg"][j] = np.median(grey[core])
            fg_ok[j] = True
        if self.shape:
            outlines[j] = _outlines(own_u8[sy.start - y0 : sy.stop - y0, sx.start - x0 : sx.stop - x0].copy())

    def _table(self, c, ids, fg_ok, bg_ok, edge, px_um, image_name, H, W) -> Table:
        n = ids.size
        bg, fg = c["bg"], c["fg"]
        if n and not bg_ok.all():
            bg[~bg_ok] = np.median(bg[bg_ok]) if bg_ok.any() else np.nan
        if n and not fg_ok.all():
            fg[~fg_ok] = np.median(fg[fg_ok]) if fg_ok.any() else np.nan
        count = c["count"]
        contrast = fg - bg
        usable = np.isfinite(contrast) & (np.abs(contrast) > 0)
        area_sub = count.copy()
        with np.errstate(invalid="ignore", divide="ignore"):
            est = (c["zsum"] - c["znum"] * bg) / np.where(usable, contrast, 1.0)
        area_sub[usable] = np.clip(est[usable], 0.0, None)
        d_sub_px = 2.0 * np.sqrt(area_sub / np.pi)
        d_count_px = 2.0 * np.sqrt(count / np.pi)
        d_px = d_sub_px if self.diameter == "subpixel" else d_count_px
        ml = ml_weights(c["bw"], c["bh"], W, H, edge)
        out = {
            "image": np.full(n, image_name, dtype=object),
            "label": ids,
            "y_um": (c["cy"] + 0.5) * px_um,
            "x_um": (c["cx"] + 0.5) * px_um,
            "d_um": d_px * px_um,
            "d_count_um": d_count_px * px_um,
            "area_um2": count * px_um**2,
            "px_per_d": d_px,
            "edge": edge,
            "resolved": d_px >= self.min_px_per_d,
            "ml_weight": ml,
            "px_um": np.full(n, px_um),
            "image_h_px": np.full(n, H, dtype=np.int64),
            "image_w_px": np.full(n, W, dtype=np.int64),
            "area_subpx_um2": area_sub * px_um**2,
            "bbox_w_px": c["bw"].astype(np.int64),
            "bbox_h_px": c["bh"].astype(np.int64),
            "bg_grey": np.nan_to_num(bg),
            "fg_grey": np.nan_to_num(fg),
            "fg_local": fg_ok,
        }
        if self.shape:
            out["feret_max_um"] = c["fmax"] * px_um
            out["feret_min_um"] = c["fmin"] * px_um
            with np.errstate(invalid="ignore", divide="ignore"):
                circ = np.where(c["perim"] > 0, 4 * np.pi * count / np.maximum(c["perim"], 1e-12) ** 2, 1.0)
                out["circularity"] = np.minimum(circ, 1.0)
                out["solidity"] = np.where(c["hull"] > 0, count / np.maximum(c["hull"], 1e-12), 1.0)
        return Table(out)


def contour_area_px(grey: np.ndarray, level: float) -> float:
    """Area [px^2] enclosed by the largest closed iso-line of ``grey`` at ``level``.

    The iso-line is traced by marching squares (:func:`skimage.measure.find_contours`,
    linear interpolation between pixel centres); the area is the shoelace area of
    the polygon. ``grey`` must be padded so that the particle's iso-line closes.
    """
    from skimage.measure import find_contours

    best = 0.0
    for c in find_contours(grey, level):
        if len(c) < 3:
            continue
        y, x = c[:, 0], c[:, 1]
        best = max(best, 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))))
    return best


@register
@dataclass(frozen=True)
class ContourMeasure(Measure):
    """Measure stage whose d_um is the contour-based ECD (mid-level iso-line polygon area).

    Per particle, the grey image around the label (other particles' pixels replaced by
    the local background) is traced at the level ``(bg + fg) / 2`` halfway between the
    particle's local background and foreground (the ``bg_grey`` and ``fg_grey`` of
    :class:`Measure`), and ``d = 2 sqrt(A / pi)`` of the enclosed polygon area ``A``
    (column ``d_contour_um``). Sub-pixel like the grey-level integral, but it follows
    the half-intensity line, so PSF blur biases it low by about ``sigma^2 / (2 r)``
    on a disc of radius ``r``. A particle without a closed contour keeps its
    pixel-count diameter (``contour_ok = False``).
    """

    name = "measure_contour"
    accepts_slices = True

    def apply(self, image: np.ndarray, labels: np.ndarray, px_um: float, image_name: str = "", *,
              slices: list | None = None) -> Table:
        """The :class:`Measure` table with ``d_um``/``px_per_d``/``resolved`` from the contour ECD."""
        if slices is None:
            slices = ndimage.find_objects(labels)
        table = super().apply(image, labels, px_um, image_name, slices=slices)
        n = len(table)
        d_px = np.asarray(table["d_count_um"], dtype=np.float64) / px_um
        ok = np.zeros(n, bool)
        reach = int(np.ceil(self.margin_px)) + 2
        H, W = labels.shape
        for j, (lab, bg, fg) in enumerate(zip(table["label"], table["bg_grey"], table["fg_grey"])):
            if not (np.isfinite(bg) and np.isfinite(fg)) or fg == bg:
                continue
            sy, sx = slices[lab - 1]
            y0, y1 = max(sy.start - reach, 0), min(sy.stop + reach, H)
            x0, x1 = max(sx.start - reach, 0), min(sx.stop + reach, W)
            L = labels[y0:y1, x0:x1]
            grey = np.where((L != 0) & (L != lab), bg, image[y0:y1, x0:x1].astype(np.float64))
            area = contour_area_px(np.pad(grey, 1, constant_values=bg), 0.5 * (bg + fg))
            if area > 0:
                d_px[j] = 2.0 * np.sqrt(area / np.pi)
                ok[j] = True
        return (table.with_column("d_contour_um", d_px * px_um).with_column("contour_ok", ok)
                .with_column("d_um", d_px * px_um).with_column("px_per_d", d_px)
                .with_column("resolved", d_px >= self.min_px_per_d))
