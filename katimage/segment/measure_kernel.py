"""The measure kernel: grey sums, moments and local levels of all particles in one pass.

Every pixel near a particle gets a *class* from its Euclidean distance to the particle
mask (``d1``, background pixels) or its depth inside the mask (distance to the nearest
background pixel, particle pixels), and an *owner*: its own label (particle pixels) or the
nearest label (background pixels). Classes:

==  ======================================================================================
1   outer zone: background, ``d1 <= margin_px``
2   inner band: particle, depth ``< core_depth_px``
3   foreground ring: particle, ``core_depth_px <= depth < core_depth_px + ring_px``
4   deep core: particle, depth ``>= core_depth_px + ring_px``
5   background annulus: background, ``margin_px < d1 <= margin_px + bg_width_px``
==  ======================================================================================

Per owner, the kernel returns the grey sum and pixel count of each class, the pixel
count and centroid of the particle, and the medians of the ring, the deep core, the
whole core (ring and deep) and the annulus. All particles are reduced at once
(``np.bincount`` over (owner, class) and grey histograms), in row strips that bound the
temporaries; a strip is padded by the reach of the classes, so its classes are those of
the whole image.

Owners: where no two particles lie within ``reach`` of each other's bounding box, a grey
dilation of the label image gives the owner; elsewhere (any crowded particle in the
strip), the nearest label of ``cv2.distanceTransformWithLabels`` (L2, 5 x 5 mask; ties
and the few pixels where its approximate metric and the exact one disagree are at equal
distance from two particles within a fraction of a pixel). Both rules give the same owner
to every classed pixel of a particle without neighbours (test
``tests/test_measure_kernel.py``), so a particle's sums do not depend on which rule its
strip used, nor on the strip boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from katimage.segment.geometry import crowded, disc

__all__ = ["N_CLASSES", "ParticleSums", "grouped_median", "hist_median", "label_moments", "nearest_owner", "nonzero_index",
           "particle_sums", "reach_px", "blur_sigma_px", "midlevel_area", "subpixel_area"]

N_CLASSES = 6  # 0 (unused) + the five classes of the module notes
_ROWS_PER_STRIP = 256  # strips bound the temporaries (about 30 bytes per strip pixel; 512 rows: peak 9.85x one
# 4096^2 image on the crowded memory test, 256: 9.11x, the same time)
_PX_PER_CHUNK = 1 << 17  # a strip's classed pixels are reduced in chunks of this many (bounded temporaries)
_MEDIANS = ("ring", "deep", "core", "annulus")
_PROFILES = ("prof_n", "prof_grey", "prof_r", "mirror_n", "mirror_grey", "mirror_r")  # sums, then means


@dataclass
class ParticleSums:
    """What the kernel measured per particle (rows in the order of ``ids``).

    Attributes
    ----------
    ids : (n,) int64 ndarray
        Label ids.
    box : (n, 4) int64 ndarray
        Bounding boxes ``y0, y1, x0, x1`` (end exclusive) [px].
    count : (n,) float64 ndarray
        Particle pixels.
    cy, cx : (n,) float64 ndarray
        Centroid (row, column of pixel centres at integers) [px].
    grey_sum, n_px : (n, N_CLASSES) float64 ndarray
        Sum of grey values and number of pixels of each class (column = class).
    median : dict of str to (n,) float64 ndarray
        Median grey of ``ring``, ``deep``, ``core`` (ring and deep) and ``annulus``
        (NaN where the class has no pixel).
    crowded : (n,) bool ndarray
        Another particle within ``reach`` of the bounding box.
    blur_sigma_px : float
        The image blur the class limits were set for (NaN: not measured).
    prof_n, prof_grey, prof_r : (n, bins) float64 ndarray or None
        Radial profiles (when asked for): pixels, mean grey and mean distance from the
        given centre of the classed pixels each particle owns, in bins of ``bin_px`` of
        ``r - r0`` over ``[-half_px, half_px)`` (NaN in empty bins).
    mirror_n, mirror_grey, mirror_r : (k, bins) float32 ndarray or None
        The same of the pixels left out of ``prof_*`` only as mirror images of pixels near
        two labels (:func:`particle_sums`, ``profile``), for the ``k`` crowded particles
        (rows in the order of ``np.flatnonzero(crowded)``): ``prof_*`` and ``mirror_*``
        together are the profile with only the pixels near two labels left out.
    """

    ids: np.ndarray
    box: np.ndarray
    count: np.ndarray
    cy: np.ndarray
    cx: np.ndarray
    grey_sum: np.ndarray
    n_px: np.ndarray
    median: dict
    crowded: np.ndarray
    blur_sigma_px: float = float("nan")
    prof_n: np.ndarray | None = None
    prof_grey: np.ndarray | None = None
    prof_r: np.ndarray | None = None
    mirror_n: np.ndarray | None = None
    mirror_grey: np.ndarray | None = None
    mirror_r: np.ndarray | None = None


def reach_px(margin_px: float, bg_width_px: float, core_depth_px: float, ring_px: float) -> int:
    """Rows/columns of padding that contain every classed pixel of a particle (plus one)."""
    return int(np.ceil(max(margin_px + bg_width_px, core_depth_px + ring_px))) + 1


def hist_median(hist: np.ndarray) -> np.ndarray:
    """Per-row median of grey values 0..255 from (n, 256) counts (as :func:`numpy.median`); NaN if empty."""
    cnt = hist.sum(1)
    cum = np.cumsum(hist, axis=1)
    lo = np.argmax(cum >= ((cnt + 1) // 2)[:, None], axis=1)
    hi = np.argmax(cum >= (cnt // 2 + 1)[:, None], axis=1)
    return np.where(cnt > 0, 0.5 * (lo + hi), np.nan)


def grouped_median(group: np.ndarray, values: np.ndarray, n_groups: int) -> np.ndarray:
    """Median of ``values`` per group id 0..n_groups-1 (as :func:`numpy.median`); NaN if empty.

    One sort for all groups: of the packed key ``group << bits | value`` for non-negative
    integer values (a plain integer sort, several times faster than a two-key lexsort),
    else a lexsort by (group, value).
    """
    values = np.asarray(values)
    group = np.asarray(group, np.int64)
    vmax = int(values.max()) if values.size else 0
    bits = max(vmax, 1).bit_length()
    if values.dtype.kind in "ui" and (not values.size or values.min() >= 0) and \
            bits + max(int(n_groups), 1).bit_length() <= 62:
        key = (group << bits) | values.astype(np.int64)
        key.sort()
        v = (key & ((1 << bits) - 1)).astype(np.float64)
    else:
        order = np.lexsort((values, group))
        v = values[order].astype(np.float64)
    cnt = np.bincount(group, minlength=n_groups)
    start = np.cumsum(cnt) - cnt
    med = np.full(n_groups, np.nan)
    ok = cnt > 0
    lo = start[ok] + (cnt[ok] - 1) // 2
    hi = start[ok] + cnt[ok] // 2
    med[ok] = 0.5 * (v[lo] + v[hi])
    return med


def _boxes(labels: np.ndarray, slices) -> tuple[np.ndarray, np.ndarray]:
    from scipy import ndimage

    if slices is None:
        slices = ndimage.find_objects(labels)
    ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=np.int64)
    box = np.array([(s[0].start, s[0].stop, s[1].start, s[1].stop) for s in slices if s is not None],
                   dtype=np.int64).reshape(ids.size, 4)
    return ids, box


def nonzero_index(labels: np.ndarray) -> np.ndarray:
    """Flat indices of the nonzero pixels of ``labels`` (raster order): ``np.flatnonzero``, but int32
    below 2**31 pixels, filled in row strips (no int64 or image-sized temporary)."""
    H, W = labels.shape
    dt = np.int32 if labels.size < 2**31 else np.int64
    fg = np.empty(cv2.countNonZero(labels), dt)
    k, rows = 0, max(1, (1 << 20) // max(W, 1))
    for r in range(0, H, rows):
        f = np.flatnonzero(labels[r:r + rows])
        fg[k:k + f.size] = f
        fg[k:k + f.size] += dt(r * W)
        k += f.size
    return fg


def nearest_owner(lab: np.ndarray, at: np.ndarray | None = None) -> np.ndarray:
    """Each pixel's own label, or the label of its nearest particle pixel.

    ``cv2.distanceTransformWithLabels`` (L2, 5 x 5 mask, one label per particle pixel,
    numbered in raster order), mapped back to the particle labels.

    Parameters
    ----------
    lab : (h, w) int32 ndarray
        Labels (0 = background).
    at : (k,) int ndarray, optional
        Flat pixel indices to return (all pixels when None).

    Returns
    -------
    (h, w) or (k,) int32 ndarray
        All zeros when ``lab`` has no particle.
    """
    flat = lab.ravel()
    if not cv2.countNonZero(lab):
        return np.zeros(lab.shape if at is None else at.shape, np.int32)
    bg = cv2.bitwise_and(cv2.compare(lab, 0, cv2.CMP_EQ), 1)
    _, idx = cv2.distanceTransformWithLabels(bg, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    del _
    lut = np.concatenate([np.zeros(1, np.int32), flat[bg.ravel() == 0]])  # particle pixel k (raster order) -> label
    return lut[idx] if at is None else lut[idx.ravel()[at]]


def _dilated_owner(lab: np.ndarray, half: int) -> np.ndarray:
    """(h, w) int32: the largest label within Chebyshev distance ``half`` (exact in float32 below 2^24)."""
    k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * half + 1, 2 * half + 1))
    return cv2.dilate(lab.astype(np.float32), k).astype(np.int32)


def label_moments(labels: np.ndarray, ids: np.ndarray, *, second: bool = False) -> tuple[np.ndarray, ...]:
    """Pixel count and centroid (row, column) of the labels ``ids`` (NaN centroid where empty).

    Row strips of ``np.bincount`` over the particle pixels only (the same sums as
    :func:`particle_sums`' classes 2-4: whole numbers, exact in any order). With ``second``,
    also the central second moments ``syy, sxx, sxy`` [px^2] of the pixel centres, each
    variance with a pixel's own 1/12 (whole-number raw sums below 2^53, centred once).
    """
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    H, W = labels.shape
    m = int(ids[-1]) + 1 if ids.size else 1
    sums = np.zeros((6 if second else 3, m))
    for r0 in range(0, H, _ROWS_PER_STRIP):
        r1 = min(r0 + _ROWS_PER_STRIP, H)
        flat = labels[r0:r1].ravel()
        px = np.flatnonzero(flat)
        lab = flat[px]
        x = (px % W).astype(np.float64)
        y = (px // W + r0).astype(np.float64)
        sums[0] += np.bincount(lab, minlength=m)[:m]
        sums[1] += np.bincount(lab, weights=y, minlength=m)[:m]
        sums[2] += np.bincount(lab, weights=x, minlength=m)[:m]
        if second:
            sums[3] += np.bincount(lab, weights=y * y, minlength=m)[:m]
            sums[4] += np.bincount(lab, weights=x * x, minlength=m)[:m]
            sums[5] += np.bincount(lab, weights=x * y, minlength=m)[:m]
    c = sums[0][ids]
    with np.errstate(invalid="ignore", divide="ignore"):
        cy, cx = sums[1][ids] / c, sums[2][ids] / c
        if not second:
            return c, cy, cx
        return (c, cy, cx, sums[3][ids] / c - cy * cy + 1 / 12, sums[4][ids] / c - cx * cx + 1 / 12,
                sums[5][ids] / c - cx * cy)


def particle_sums(image: np.ndarray, labels: np.ndarray, *, margin_px: float, bg_width_px: float,
                  core_depth_px: float, ring_px: float = 2.0, slices=None,
                  owner_rule: str = "auto", profile: tuple | None = None) -> ParticleSums:
    """Sums, moments and local levels of every particle (module notes).

    Parameters
    ----------
    image : (M, N) ndarray
        Grey image (any real dtype; uint8 uses grey histograms for the medians).
    labels : (M, N) int ndarray
        Labels (0 = background).
    margin_px, bg_width_px, core_depth_px, ring_px : float
        Class limits [px] (module notes).
    slices : list or None, optional
        ``scipy.ndimage.find_objects(labels)`` when known.
    owner_rule : {"auto", "nearest"}, optional
        ``"nearest"`` takes the nearest-label owner in every strip (for tests; the result
        is the same).
    profile : (cy, cx, r0, half_px, bin_px, apart_px) or None, optional
        Also accumulate each particle's radial profile (``prof_*`` of
        :class:`ParticleSums`) around the centres ``cy, cx`` (n,) [px], in bins of
        ``r - r0`` (``r0`` (n,) [px]); the rows follow ``ids``. Pixels with two different
        labels within ``apart_px`` (Chebyshev) are left out of every profile: there the
        grey is a mix of two particles' light; so are their mirror images through the
        particle's centre, so that the angles kept stay symmetric and a centroid pulled
        toward the neighbour moves no edge (a particle without neighbours keeps all). The
        mirror images are summed apart (``mirror_*``), for particles whose symmetric
        profile lost its interior.

    Returns
    -------
    ParticleSums
    """
    labels = np.ascontiguousarray(labels, dtype=np.int32)
    H, W = labels.shape
    ids, box = _boxes(labels, slices)
    n = ids.size
    m, R, D, w = float(margin_px), float(margin_px + bg_width_px), float(core_depth_px), float(ring_px)
    reach = reach_px(m, R - m, D, w)
    y0, y1, x0, x1 = box.T
    crowd = crowded(y0, y1, x0, x1, reach)
    out = ParticleSums(ids, box, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, N_CLASSES)),
                       np.zeros((n, N_CLASSES)), {k: np.full(n, np.nan) for k in _MEDIANS}, crowd)
    if not n:
        return out
    row = np.zeros(int(ids[-1]) + 1, np.int32)  # int32 owners and strip indices below: peak memory
    row[ids] = np.arange(n)
    ey0, ey1 = y0 - reach, y1 + reach
    near_k, far_k = disc(m), disc(R)
    core_k, deep_k = disc(D, strict=True), disc(D + w, strict=True)  # depth >= r <=> erosion by the open disc
    u8 = image.dtype == np.uint8
    sy = np.zeros(n)
    sx = np.zeros(n)
    if profile is not None:
        pcy, pcx, pr0, half, bin_px, apart = profile
        mixed = None
        if crowd.any():  # pixels with two labels within apart_px (float32 labels: exact below 2^24)
            k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * int(apart) + 1, 2 * int(apart) + 1))
            mixed = np.empty((H, (W + 7) // 8), np.uint8)  # one bit a pixel (np.packbits, big-endian)
            for r0 in range(0, H, _ROWS_PER_STRIP):  # row strips with a halo of apart_px: the same values
                r1 = min(r0 + _ROWS_PER_STRIP, H)
                a, b = max(r0 - int(apart), 0), min(r1 + int(apart), H)
                labf = labels[a:b].astype(np.float32)
                lo = cv2.erode(np.where(labels[a:b] > 0, labf, np.float32(3e38)), k)[r0 - a:r1 - a]
                mixed[r0:r1] = np.packbits((cv2.dilate(labf, k)[r0 - a:r1 - a] != lo) & (lo < np.float32(1e38)), axis=1)
            del labf, lo
        pcy, pcx, pr0 = (np.asarray(v, np.float64) for v in (pcy, pcx, pr0))
        nb = int(np.ceil(2.0 * half / bin_px))
        out.prof_n, out.prof_grey, out.prof_r = (np.zeros(n * nb) for _ in range(3))
        # the mirror images' sums: crowded particles only (the interior rule of the measure stage is for
        # particles with a neighbour; a pixel near two labels needs one),
        # float32 (counts and integer grey sums exact below 2^24; distances to 1e-7): peak memory
        m_rows = np.flatnonzero(crowd)
        m_row = np.full(n, -1, np.int64)
        m_row[m_rows] = np.arange(m_rows.size)
        out.mirror_n, out.mirror_grey, out.mirror_r = (np.zeros(m_rows.size * nb, np.float32) for _ in range(3))
    pending: dict[int, np.ndarray] = {}  # u8: (3, 256) histograms of particles that span strips
    samples: list[tuple] = []  # other dtypes: (row, median class, grey)
    nk = n * N_CLASSES
    # float grey values are not whole numbers: their sums keep the order of one pass per strip
    chunk = _PX_PER_CHUNK if image.dtype.kind in "ui" else max(W * (_ROWS_PER_STRIP + 2 * reach), 1)

    def strip(r0: int):
        """The sums of one row strip (None when no particle reaches it), in chunks of its pixels.

        The integer-valued sums (counts, coordinates, the grey sums of an integer image: exact
        in float64) are added chunk by chunk; a float image's strip is one chunk (its grey
        sums in the order one ``np.bincount`` of the strip adds them); the distances of the
        profile, in the order of the strip's pixels (``np.add.at``, as one ``np.bincount`` of
        the strip would add them).
        """
        r1 = min(r0 + _ROWS_PER_STRIP, H)
        hit = (ey0 < r1) & (ey1 > r0)
        if not hit.any():
            return None
        a, b = max(r0 - reach, 0), min(r1 + reach, H)
        inner = slice(r0 - a, r1 - a)
        lab = labels[a:b]
        fgm = cv2.bitwise_and(cv2.compare(lab, 0, cv2.CMP_NE), 1)
        near = cv2.dilate(fgm, near_k)[inner]
        far = cv2.dilate(fgm, far_k)[inner]
        cls = cv2.add(near, fgm[inner])
        cls = cv2.add(cls, cv2.erode(fgm, core_k)[inner])
        cls = cv2.add(cls, cv2.erode(fgm, deep_k)[inner])
        cls = cv2.scaleAdd(cv2.subtract(far, near), 5.0, cls)
        del near, far, fgm
        px_all = nonzero_index(cls)
        crowd_strip = bool((crowd & hit).any())
        if owner_rule == "nearest" or crowd_strip:
            j_all = row[nearest_owner(lab, px_all + (r0 - a) * W)]
        else:
            j_all = row[_dilated_owner(lab, reach)[inner].ravel()[px_all]]
        c_all = cls.ravel()[px_all]
        g_all = image[r0:r1].ravel()[px_all]
        del cls
        res = {"grey_sum": np.zeros(nk), "n_px": np.zeros(nk), "sy": np.zeros(n), "sx": np.zeros(n)}
        if profile is not None:  # profiles of the owners present (rows ``present``): 1/8 of the (n, nb) arrays
            present = np.flatnonzero(np.bincount(j_all, minlength=n))
            local = np.zeros(n, np.int64)
            local[present] = np.arange(present.size)
            npb = present.size * nb
            res["present"] = present
            for name in _PROFILES if mixed is not None and crowd_strip else _PROFILES[:3]:  # mirror: crowded strips
                res[name] = np.zeros(npb)
        meds = []
        for i in range(0, px_all.size, chunk):
            sl = slice(i, i + chunk)
            px, j, c, g = px_all[sl], j_all[sl], c_all[sl].astype(np.int64), g_all[sl]
            key = j * N_CLASSES + c
            res["grey_sum"] += np.bincount(key, weights=g.astype(np.float64), minlength=nk)
            res["n_px"] += np.bincount(key, minlength=nk)
            del key
            yy = px // W  # row in the strip, column: once per chunk
            xx = px - yy * W
            part = (c >= 2) & (c <= 4)
            jp = j[part]
            res["sy"] += np.bincount(jp, weights=(yy[part] + r0).astype(np.float64), minlength=n)
            res["sx"] += np.bincount(jp, weights=xx[part].astype(np.float64), minlength=n)
            del part, jp
            if profile is not None:
                cy, cx = pcy[j], pcx[j]
                rr = np.hypot(yy + (r0 - cy), xx - cx)
                kb = np.floor((rr - pr0[j] + half) / bin_px)
                inb = (kb >= 0) & (kb < nb)
                mirror = None
                if mixed is not None and crowd_strip:  # near two particles, or mirroring such a pixel
                    yy += r0
                    bad = _bit(mixed, yy, xx)
                    my = np.clip(np.rint(2.0 * cy - yy), 0, H - 1).astype(np.int64)
                    mx = np.clip(np.rint(2.0 * cx - xx), 0, W - 1).astype(np.int64)
                    mirror = _bit(mixed, my, mx) & ~bad & inb
                    del my, mx
                    inb &= ~bad
                    inb &= ~mirror
                    del bad
                del cy, cx
                for sel, (n_, g_, r_) in ((inb, _PROFILES[:3]), (mirror, _PROFILES[3:])):
                    if sel is None or not sel.any():
                        continue
                    kk = local[j[sel]] * nb + kb[sel].astype(np.int64)
                    res[n_] += np.bincount(kk, minlength=npb)
                    res[g_] += np.bincount(kk, weights=g[sel].astype(np.float64), minlength=npb)
                    np.add.at(res[r_], kk, rr[sel])
                    del kk
                del rr, kb, inb, mirror
            med = c >= 3
            meds.append((j[med], c[med] - 3, g[med]))
            del px, j, c, g, med, yy, xx
        jm, cm, gm = (np.concatenate(v) for v in zip(*meds)) if meds else (j_all, c_all.astype(np.int64), g_all)
        del meds, px_all, j_all, c_all, g_all  # before the next strip's (bounded temporaries)
        if not u8:
            res["samples"] = (jm, cm, gm)
            return res
        loc = np.flatnonzero(np.bincount(jm, minlength=n))  # the owners present in this strip
        lut = np.zeros(n, np.int64)
        lut[loc] = np.arange(loc.size)
        inv = lut[jm]
        hist = np.bincount((inv * 3 + cm) * 256 + gm, minlength=loc.size * 768).reshape(loc.size, 3, 256)
        spans = (np.maximum(ey0[loc], 0) < r0) | (np.minimum(ey1[loc], H) > r1)  # classed pixels beyond this strip
        res["hist"] = (loc, hist, spans)
        return res

    for r0 in range(0, H, _ROWS_PER_STRIP):
        res = strip(r0)
        if res is None:
            continue
        out.grey_sum += res["grey_sum"].reshape(n, N_CLASSES)
        out.n_px += res["n_px"].reshape(n, N_CLASSES)
        sy += res["sy"]
        sx += res["sx"]
        if profile is not None:  # (a row's sum + 0 where the strip adds nothing: the same sums)
            rows = res["present"]
            mr = m_row[rows]
            mk = mr >= 0
            for name in _PROFILES:
                if name.startswith("prof"):
                    acc = getattr(out, name).reshape(n, nb)
                    acc[rows] += res[name].reshape(rows.size, nb)
                elif name in res and mk.any():
                    acc = getattr(out, name).reshape(m_rows.size, nb)
                    acc[mr[mk]] += res[name].reshape(rows.size, nb)[mk]
        if not u8:
            samples.append(res["samples"])
            continue
        loc, hist, spans = res["hist"]
        del res
        for i in np.flatnonzero(spans).tolist():  # particles cut by a strip boundary (a few per strip)
            k = int(loc[i])
            pending[k] = pending[k] + hist[i] if k in pending else hist[i].astype(np.int64)
        keep = ~spans
        _fill_medians(out.median, loc[keep], hist[keep])
        del loc, hist, spans, keep
    if pending:
        keys = np.fromiter(pending, np.int64, len(pending))
        _fill_medians(out.median, keys, np.stack([pending[k] for k in keys.tolist()]))
    if samples:
        jm, cm, gm = (np.concatenate(s) for s in zip(*samples))
        for name, sel in (("ring", cm == 0), ("deep", cm == 1), ("core", cm <= 1), ("annulus", cm == 2)):
            out.median[name] = grouped_median(jm[sel], gm[sel], n)
    out.count = out.n_px[:, 2:5].sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out.cy = sy / out.count
        out.cx = sx / out.count
        if profile is not None:
            for pre, k in (("prof", n), ("mirror", m_rows.size)):
                cnt = getattr(out, pre + "_n")
                setattr(out, pre + "_grey", (getattr(out, pre + "_grey") / cnt).reshape(k, nb))
                setattr(out, pre + "_r", (getattr(out, pre + "_r") / cnt).reshape(k, nb))
                setattr(out, pre + "_n", cnt.reshape(k, nb))
    return out


_BIT = np.array([128, 64, 32, 16, 8, 4, 2, 1], np.uint8)  # the bit of column x % 8 in np.packbits' byte


def _bit(bits: np.ndarray, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(k,) bool: the pixels ``(y, x)`` of a (M, ceil(N / 8)) ``np.packbits(..., axis=1)`` image.

    One flat ``np.take`` (several times faster than a two-axis fancy index).
    """
    return (np.take(bits.reshape(-1), y.astype(np.intp, copy=False) * bits.shape[1] + (x >> 3)) & _BIT[x & 7]) != 0


def _fill_medians(median: dict, rows: np.ndarray, hist: np.ndarray) -> None:
    """Medians of (k, 3, 256) histograms (ring, deep, annulus) into the rows ``rows``."""
    if not rows.size:
        return
    median["ring"][rows] = hist_median(hist[:, 0])
    median["deep"][rows] = hist_median(hist[:, 1])
    median["core"][rows] = hist_median(hist[:, 0] + hist[:, 1])
    median["annulus"][rows] = hist_median(hist[:, 2])


def subpixel_area(s: ParticleSums) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Partial-area estimate of every particle from its own levels.

    Returns
    -------
    area_px : (n,) ndarray
        ``sum_zone (I - bg) / (fg - bg)`` over classes 1-4 (NaN where ``ok`` is False).
    fg, bg : (n,) ndarray
        The particle's foreground level (median of the deep core: depth ``>= core_depth_px
        + ring_px``, beyond the reach of the blur) and background level (annulus median);
        NaN where it has no such core or no annulus (never another particle's level).
    ok : (n,) bool ndarray
        Both levels are the particle's own and differ: the model holds.
    """
    fg, bg = s.median["deep"], s.median["annulus"]
    zone = s.grey_sum[:, 1:5].sum(1)
    num = s.n_px[:, 1:5].sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        contrast = fg - bg
        ok = np.isfinite(contrast) & (contrast != 0)
        area = np.where(ok, np.clip((zone - num * bg) / np.where(ok, contrast, 1.0), 0.0, None), np.nan)
    return area, fg, bg, ok


def midlevel_area(image: np.ndarray, labels: np.ndarray, ids: np.ndarray, fg: np.ndarray, bg: np.ndarray,
                  band_px: int = 2) -> np.ndarray:
    """Pixel count of each particle at its own mid-level, for images whose edges are steps.

    The labels come from a filtered image at one threshold for the whole image, so their
    edges sit where that level crosses each particle's blurred step: a particle of another
    contrast gets a larger or smaller mask (a 1 px Gaussian and a threshold at a quarter of
    the contrast move a step edge by 0.7 px). Within ``band_px`` of each label's boundary
    (inside and out; a background pixel belongs to its nearest label), a pixel of the *raw*
    image is counted where it lies on the particle's side of ``(fg + bg) / 2``; deeper pixels
    count as the label has them. On a step edge any level between the two grey levels gives
    the same count, and texture or edge brightening inside the particle do not enter.

    Parameters
    ----------
    image : (h, w) ndarray
        The image the levels were measured on.
    labels : (h, w) int32 ndarray
        Labels (0 = background).
    ids : (n,) int ndarray
        The labels to measure.
    fg, bg : (n,) ndarray
        Each particle's interior and background levels (:func:`subpixel_area`).
    band_px : int
        Half width of the re-classified band [px].

    Returns
    -------
    (n,) float64 ndarray
        Area [px^2]; NaN where a level is not finite or ``fg == bg``.
    """
    ids = np.asarray(ids, np.int64)
    level = np.full(int(labels.max()) + 1 if labels.size else 1, np.nan)
    sign = np.zeros_like(level)
    with np.errstate(invalid="ignore"):
        level[ids] = 0.5 * (fg + bg)
        sign[ids] = np.sign(fg - bg)
    mask = cv2.compare(labels, 0, cv2.CMP_GT)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * band_px + 1, 2 * band_px + 1))
    deep = cv2.erode(mask, k)
    band = np.flatnonzero(cv2.dilate(mask, k) & ~deep)
    flat = labels.ravel()
    own = flat[band].astype(np.int64)
    out_bg = own == 0
    if out_bg.any():
        own[out_bg] = nearest_owner(labels, at=band[out_bg])
    with np.errstate(invalid="ignore"):
        side = sign[own] * (image.ravel()[band].astype(np.float64) - level[own]) > 0
    n_lab = level.size
    area = (np.bincount(flat[deep.ravel().view(bool)], minlength=n_lab)
            + np.bincount(own[side], minlength=n_lab)).astype(np.float64)[ids]
    bad = ~np.isfinite(level[ids]) | (sign[ids] == 0)
    area[bad] = np.nan
    return area


_BLUR_SAMPLE = 100  # particles whose edges give the image's blur (the median-sized ones)


@lru_cache(maxsize=1)
def _edge_gradient_table() -> tuple[np.ndarray, np.ndarray]:
    """``log rho`` and ``h(rho)``: the largest radial gradient of a unit-contrast disc of radius
    ``rho`` blurred by a unit Gaussian (``1/sqrt(2 pi)`` for a straight edge, less when curved).

    The blurred disc is ``P(r) = 1 - Q_1(r, rho)`` (Marcum Q), whose radial derivative is
    exact: ``|dP/dr| = rho exp(-(r - rho)^2 / 2) i1e(r rho)`` (``i1e``: the exponentially
    scaled Bessel I1), maximised over ``r`` on a 600-point grid of ``rho +- 6``. (A numerical
    gradient of the non-central chi-square cdf gave the same table to 7e-5 at 50x the cost.)
    """
    from scipy.special import i1e

    rho = np.geomspace(0.2, 400.0, 160)
    r = np.linspace(np.maximum(rho - 6.0, 0.0), rho + 6.0, 600, axis=1)
    h = (rho[:, None] * np.exp(-0.5 * (r - rho[:, None]) ** 2) * i1e(r * rho[:, None])).max(axis=1)
    return np.log(rho), h


def blur_sigma_px(image: np.ndarray, labels: np.ndarray, box: np.ndarray, ids: np.ndarray,
                  count: np.ndarray) -> float:
    """Blur of the image [px]: the sd of the Gaussian that turns the particles' edges into what is seen.

    The largest edge gradient of a disc of radius ``R`` with total blur ``t`` is
    ``contrast * h(R / t) / t`` (``h``: :func:`_edge_gradient_table`). Seen through two
    Gaussian derivative filters of scales ``s1 < s2``, the ratio of the two largest
    gradients along a particle's edge does not depend on its contrast:
    ``h(R / t1) t2 / (h(R / t2) t1)`` with ``t_i^2 = sigma^2 + s_i^2``. Up to 100 particles
    of at least 12 pixels (the median-sized ones) each give ``sigma`` (``R`` from the pixel
    count); the image's blur is their median (NaN without such particles). The scales
    start at 1 and 2 px and follow the estimate (``s1 = max(1, sigma)``, ``s2 = 2 s1``,
    twice) so that neither the pixel noise (small scales) nor the insensitivity of two
    scales much wider than the blur dominates. It includes the pixel box.
    """
    ok = np.flatnonzero(count >= 12)
    if not ok.size:
        return float("nan")
    order = ok[np.argsort(count[ok], kind="stable")]
    mid = order.size // 2
    big = order[max(mid - _BLUR_SAMPLE // 2, 0): mid + _BLUR_SAMPLE // 2]  # the median-sized ones
    R = np.sqrt(count[big] / np.pi)
    lr, h = _edge_gradient_table()
    hh = lambda rho: np.interp(np.log(np.clip(rho, 0.2, 400.0)), lr, h)  # noqa: E731
    sig = np.linspace(0.05, 30.0, 600)
    H, W = labels.shape
    est = float("nan")
    for s1 in (1.0, None, None):
        if s1 is None:
            s1 = max(1.0, est)
        scales = (s1, 2.0 * s1)
        pad = int(np.ceil(3 * scales[1])) + 3
        g = np.zeros((2, big.size))
        for k, j in enumerate(big.tolist()):  # a bounded sample of windows (the sums never loop per particle)
            y0, y1, x0, x1 = box[j].tolist()
            a, b, c, d = max(y0 - pad, 0), min(y1 + pad, H), max(x0 - pad, 0), min(x1 + pad, W)
            win = image[a:b, c:d].astype(np.float32)
            near = cv2.dilate((labels[a:b, c:d] == ids[j]).view(np.uint8), np.ones((5, 5), np.uint8)).view(bool)
            for i, s in enumerate(scales):
                sm = cv2.GaussianBlur(win, (0, 0), s)
                mag = cv2.magnitude(cv2.Sobel(sm, cv2.CV_32F, 1, 0, ksize=1), cv2.Sobel(sm, cv2.CV_32F, 0, 1, ksize=1))
                g[i, k] = 0.5 * float(mag[near].max())
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = g[0] / g[1]
        t1, t2 = np.sqrt(sig**2 + scales[0] ** 2)[None, :], np.sqrt(sig**2 + scales[1] ** 2)[None, :]
        model = (hh(R[:, None] / t1) / t1) / (hh(R[:, None] / t2) / t2)  # falls with sigma
        fin = np.isfinite(ratio)
        if not fin.any():
            return float("nan")
        est = float(np.median(sig[np.argmin(np.abs(model[fin] - ratio[fin, None]), axis=1)]))
    return est
