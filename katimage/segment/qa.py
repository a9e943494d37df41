"""Checks of a segmentation that need no truth: fragments inside another object's hull.

A particle cut by its own texture or a background cell cut inside a particle leaves an
object whose centre lies inside the convex hull of a larger object. On a field of round
particles an honest segmentation has almost none (a small particle lying in the concave
bay of a touching cluster is the exception).

Examples
--------
>>> import numpy as np
>>> lab = np.zeros((40, 40), np.int32)
>>> lab[5:35, 5:35] = 1
>>> lab[15:25, 15:25] = 2          # an object inside object 1's hull
>>> lab[2:4, 37:39] = 3
>>> round(fragment_share(lab, min_px=1), 3)
0.333
"""

from __future__ import annotations

import numpy as np

__all__ = ["fragment_share", "hull_fragments"]


def hull_fragments(labels: np.ndarray, *, min_px: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Objects whose centroid lies inside the convex hull of a larger object.

    Parameters
    ----------
    labels : (M, N) int ndarray
        Label image (0 = background).
    min_px : int, optional
        Only objects of at least this many pixels count (on both sides).

    Returns
    -------
    ids : (K,) ndarray
        Label ids of the objects that count.
    inside : (K,) bool ndarray
        True for an object inside a larger object's hull.
    """
    import cv2
    from scipy import ndimage

    lab = np.asarray(labels)
    n = int(lab.max(initial=0))
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, bool)
    # areas and centroids (mean pixel row and column of each label, as ndimage.center_of_mass,
    # exactly) in row strips (whole-number sums: exact in any order), no full-image index arrays
    area = np.zeros(n + 1, np.int64)
    sy, sx = np.zeros(n + 1), np.zeros(n + 1)
    step = max(1, (1 << 20) // max(lab.shape[1], 1))
    for r0 in range(0, lab.shape[0], step):
        strip = lab[r0:r0 + step].ravel()
        idx = np.flatnonzero(strip)
        own = strip[idx]
        area += np.bincount(own, minlength=n + 1)  # the objects' pixels only (area[0] is not used)
        rows, cols = np.divmod(idx, lab.shape[1])
        sy += np.bincount(own, weights=rows + r0, minlength=n + 1)
        sx += np.bincount(own, weights=cols, minlength=n + 1)
    del idx, own, rows, cols, strip
    ids = np.flatnonzero(area >= min_px)
    ids = ids[ids > 0]
    if ids.size == 0:
        return ids, np.zeros(0, bool)
    cnt = area.astype(np.float64)
    cy = sy[ids] / cnt[ids]
    cx = sx[ids] / cnt[ids]
    py = np.clip(np.rint(cy).astype(np.int64), 0, lab.shape[0] - 1)
    px = np.clip(np.rint(cx).astype(np.int64), 0, lab.shape[1] - 1)
    slices = ndimage.find_objects(lab)
    box = np.array([(sl[0].start, sl[0].stop, sl[1].start, sl[1].stop) for sl in (slices[k - 1] for k in ids)], np.int64)
    # a hull lies within its object's bounding box: only the (point, box) pairs where the box
    # holds the point and its object is the larger one need a hull (few, on round particles)
    pts, objs = _points_in_boxes(py, px, box)
    sel = area[ids[objs]] > area[ids[pts]]
    pts, objs = pts[sel], objs[sel]
    inside = np.zeros(ids.size, bool)
    for o in np.unique(objs):
        k = int(ids[o])
        y0, y1, x0, x1 = (int(v) for v in box[o])
        own_k = (lab[y0:y1, x0:x1] == k).astype(np.uint8)
        contours, _ = cv2.findContours(own_k, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        hull = np.zeros(own_k.shape, np.uint8)
        cv2.fillConvexPoly(hull, cv2.convexHull(np.concatenate(contours).reshape(-1, 2)), 1)
        p = pts[objs == o]
        inside[p[hull[py[p] - y0, px[p] - x0] > 0]] = True
    return ids, inside


def _points_in_boxes(py: np.ndarray, px: np.ndarray, box: np.ndarray, cell: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """All (point i, box j) with point i inside box j (rows ``y0 <= y < y1``, columns ``x0 <= x < x1``).

    Boxes are binned into ``cell`` x ``cell`` cells; a point meets only the boxes of its cell.
    """
    if box.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    cy0, cy1 = box[:, 0] // cell, (box[:, 1] - 1) // cell
    cx0, cx1 = box[:, 2] // cell, (box[:, 3] - 1) // cell
    ny, nx = cy1 - cy0 + 1, cx1 - cx0 + 1
    per = ny * nx
    j = np.repeat(np.arange(box.shape[0]), per)
    k = np.arange(per.sum()) - np.repeat(np.cumsum(per) - per, per)
    cyy = cy0[j] + k // nx[j]
    cxx = cx0[j] + k % nx[j]
    width = int(cx1.max()) + 2
    key_box = cyy * width + cxx
    order = np.argsort(key_box, kind="stable")
    key_box, j = key_box[order], j[order]
    key_pt = (py // cell) * width + (px // cell)
    lo = np.searchsorted(key_box, key_pt, side="left")
    hi = np.searchsorted(key_box, key_pt, side="right")
    m = hi - lo
    i = np.repeat(np.arange(py.size), m)
    jj = j[np.repeat(lo, m) + (np.arange(m.sum()) - np.repeat(np.cumsum(m) - m, m))]
    ok = (py[i] >= box[jj, 0]) & (py[i] < box[jj, 1]) & (px[i] >= box[jj, 2]) & (px[i] < box[jj, 3])
    return i[ok], jj[ok]


def fragment_share(labels: np.ndarray, *, min_px: int = 10) -> float:
    """Share of the objects (at least ``min_px`` px) that lie inside a larger object's hull."""
    ids, inside = hull_fragments(labels, min_px=min_px)
    return float(inside.mean()) if ids.size else 0.0
