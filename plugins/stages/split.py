"""Built-in split stages: distance-transform watershed, and none.

The watershed works component by component: one exact Euclidean distance transform
of the whole mask finds the components with more than one 3 x 3 maximum of the
distance (cheap, vectorised); only those are cut, each in its own bounding box, with
the h-maxima of the distance as markers. A single convex particle has one h-maximum
and is never cut; two touching disks of radius r joined by a neck of half-width w
are cut when ``r - w >= h_px``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.segment.stages import SplitStage

__all__ = ["Watershed", "NoSplit", "peak_candidates"]

_ROWS_PER_TILE = 1024


def peak_candidates(dist: np.ndarray) -> np.ndarray:
    """(M, N) bool: pixels equal to the maximum of their 3 x 3 neighbourhood, dist > 0.

    Computed in row tiles so that the temporary stays small on large fields.
    """
    out = np.zeros(dist.shape, dtype=bool)
    kernel = np.ones((3, 3), np.uint8)
    for r0 in range(0, dist.shape[0], _ROWS_PER_TILE):
        a, b = max(r0 - 1, 0), min(r0 + _ROWS_PER_TILE + 1, dist.shape[0])
        tile = dist[a:b]
        dil = cv2.dilate(tile, kernel, borderType=cv2.BORDER_REPLICATE)
        peak = (tile >= dil) & (tile > 0)
        out[r0 : min(r0 + _ROWS_PER_TILE, dist.shape[0])] = peak[r0 - a : r0 - a + min(_ROWS_PER_TILE, dist.shape[0] - r0)]
    return out


def _component_labels(mask_u8: np.ndarray, connectivity: int) -> tuple[int, np.ndarray]:
    n, lab = cv2.connectedComponents(mask_u8, connectivity=8 if connectivity == 2 else 4, ltype=cv2.CV_32S)
    return n - 1, lab


@register
@dataclass(frozen=True)
class Watershed(SplitStage):
    """Cut touching particles: watershed of the distance transform from its h-maxima."""

    name = "watershed"
    h_px: float = param(
        1.0, unit="px", min=0.0, max=1000.0,
        help="strength: a distance maximum must stand h_px above the saddle to its neighbour to become a particle",
    )

    def apply(self, mask: np.ndarray, connectivity: int) -> np.ndarray:
        """(M, N) int32 partition of ``mask``: components, with touching clusters cut.

        Parameters
        ----------
        mask : (M, N) bool ndarray
        connectivity : {1, 2}
            1 = 4-connected, 2 = 8-connected components.
        """
        from skimage.morphology import h_maxima
        from skimage.segmentation import watershed

        mask_u8 = mask.view(np.uint8) if mask.dtype == bool else (mask > 0).astype(np.uint8)
        dist = cv2.distanceTransform(mask_u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        peaks = peak_candidates(dist)
        del dist
        n, labels = _component_labels(mask_u8, connectivity)
        py, px = np.nonzero(peaks)
        del peaks
        comp = labels[py, px]
        # components whose 3 x 3 maxima do not all sit in one 2 x 2 plateau
        spread = np.zeros(n + 1, bool)
        for coord in (py, px):
            hi = np.full(n + 1, -1)
            lo = np.full(n + 1, np.iinfo(np.int64).max)
            np.maximum.at(hi, comp, coord)
            np.minimum.at(lo, comp, coord)
            spread |= (hi - lo) > 1
        candidates = np.flatnonzero(spread)
        if candidates.size == 0:
            return labels
        slices = ndimage.find_objects(labels)
        next_label = n + 1
        footprint = ndimage.generate_binary_structure(2, connectivity)
        for lab in candidates:
            sl = slices[lab - 1]
            sl = tuple(slice(max(s.start - 1, 0), s.stop + 1) for s in sl)
            own = labels[sl] == lab
            d = cv2.distanceTransform(own.view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            if self.h_px > 0:
                markers_mask = h_maxima(d, self.h_px, footprint=footprint).astype(bool)
            else:
                markers_mask = ndimage.maximum_filter(d, footprint=footprint) == d
            markers_mask &= own
            markers, nm = ndimage.label(markers_mask, structure=footprint)
            if nm < 2:
                continue
            parts = watershed(-d, markers, mask=own, connectivity=connectivity)
            win = labels[sl]
            new = parts > 1  # region 1 keeps the component label
            win[new] = parts[new] - 2 + next_label
            next_label += nm - 1
        return labels


@register
@dataclass(frozen=True)
class NoSplit(SplitStage):
    """Do not split touching particles (the label stage labels the mask as it is)."""

    name = "none"

    def apply(self, mask: np.ndarray, connectivity: int) -> None:
        return None
