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
    area = np.bincount(lab.ravel(), minlength=n + 1)
    ids = np.flatnonzero(area >= min_px)
    ids = ids[ids > 0]
    if ids.size == 0:
        return ids, np.zeros(0, bool)
    cy, cx = (np.asarray(c) for c in zip(*ndimage.center_of_mass(np.ones(lab.shape), lab, ids)))
    slices = ndimage.find_objects(lab)
    hull_img = np.zeros(lab.shape, np.int32)
    for k in ids[np.argsort(area[ids], kind="stable")]:  # the largest hull is drawn last
        sl = slices[k - 1]
        own = (lab[sl] == k).astype(np.uint8)
        contours, _ = cv2.findContours(own, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        pts = np.concatenate(contours).reshape(-1, 2) + np.array([sl[1].start, sl[0].start])
        cv2.fillConvexPoly(hull_img, cv2.convexHull(pts), int(k))
    at = hull_img[np.clip(np.rint(cy).astype(int), 0, lab.shape[0] - 1), np.clip(np.rint(cx).astype(int), 0, lab.shape[1] - 1)]
    inside = (at != ids) & (at > 0) & (area[at] > area[ids])
    return ids, inside


def fragment_share(labels: np.ndarray, *, min_px: int = 10) -> float:
    """Share of the objects (at least ``min_px`` px) that lie inside a larger object's hull."""
    ids, inside = hull_fragments(labels, min_px=min_px)
    return float(inside.mean()) if ids.size else 0.0
