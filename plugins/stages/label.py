"""Built-in label stage: connected components, hole filling, minimum size, edges."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from katimage.registry import param, register
from katimage.segment.stages import LabelStage

__all__ = ["Label", "fill_holes", "edge_labels"]


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """(M, N) bool: ``mask`` with every background region not connected to the border filled.

    Background connectivity is 4 (the dual of 8-connected particles), as ImageJ's
    "Fill Holes". One flood fill from a 1-px frame around the image.
    """
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = mask
    ff = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(pad, ff, (0, 0), 2, flags=4)
    return pad[1:-1, 1:-1] != 2


def edge_labels(labels: np.ndarray) -> np.ndarray:
    """Sorted label ids (> 0) that touch the image border."""
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    ids = np.unique(border)
    return ids[ids > 0]


def _assign_holes(labels: np.ndarray, holes: np.ndarray) -> None:
    """Give hole pixels the label of their labelled 4-neighbours, ring by ring (in place)."""
    ys, xs = np.nonzero(holes)
    h, w = labels.shape
    while ys.size:
        best = np.zeros(ys.size, labels.dtype)
        for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            yy, xx = np.clip(ys + dy, 0, h - 1), np.clip(xs + dx, 0, w - 1)
            best = np.maximum(best, labels[yy, xx])
        done = best > 0
        if not done.any():  # pragma: no cover - a hole is always enclosed by labels
            break
        labels[ys[done], xs[done]] = best[done]
        ys, xs = ys[~done], xs[~done]


@register
@dataclass(frozen=True)
class Label(LabelStage):
    """Label particles: connectivity, fill holes, minimum size, drop or mark edge particles."""

    name = "label"
    connectivity: int = param(2, choices=(1, 2), help="1 = 4-connected, 2 = 8-connected (ImageJ)")
    fill_holes: bool = param(True, help="fill enclosed background (hollow-looking particles)")
    min_size_px: int = param(1, unit="px", min=1, help="drop particles with fewer pixels")
    exclude_edge: bool = param(False, help="drop edge-touching particles (default: keep and flag them)")

    def apply(self, mask: np.ndarray, partition: np.ndarray | None) -> np.ndarray:
        """(M, N) int32 labels 1..n (0 = background), in raster order of first pixel.

        Parameters
        ----------
        mask : (M, N) bool ndarray
            Foreground.
        partition : (M, N) int ndarray or None
            Regions from a split stage (0 = background), relabelled in place when it is
            int32; None labels ``mask``.
        """
        mask = np.ascontiguousarray(mask, dtype=bool)
        if self.fill_holes:
            filled = fill_holes(mask)
        else:
            filled = mask
        if partition is None:
            _, labels = cv2.connectedComponents(
                filled.view(np.uint8), connectivity=8 if self.connectivity == 2 else 4, ltype=cv2.CV_32S
            )
        else:
            labels = np.ascontiguousarray(partition, dtype=np.int32)
            if self.fill_holes:
                holes = filled & (labels == 0)
                if holes.any():
                    _assign_holes(labels, holes)
        n = int(labels.max(initial=0))
        keep = np.ones(n + 1, bool)
        keep[0] = False
        if self.min_size_px > 1:
            keep &= np.bincount(labels.ravel(), minlength=n + 1) >= self.min_size_px
        if self.exclude_edge:
            keep[edge_labels(labels)] = False
        # sequential relabel in raster order of each label's first pixel
        order = _first_pixel_order(labels, n)
        lut = np.zeros(n + 1, np.int32)
        kept = order[keep[order]]
        lut[kept] = np.arange(1, kept.size + 1, dtype=np.int32)
        return np.take(lut, labels, out=labels, mode="clip")  # in place: no second label image


def _first_pixel_order(labels: np.ndarray, n: int) -> np.ndarray:
    """Label ids 1..n sorted by the raster index of their first pixel."""
    if n == 0:
        return np.zeros(0, np.int64)
    from scipy import ndimage

    slices = ndimage.find_objects(labels, max_label=n)
    first = np.full(n + 1, np.iinfo(np.int64).max)
    w = labels.shape[1]
    for i, sl in enumerate(slices, start=1):
        if sl is None:
            continue
        row = labels[sl[0].start, sl[1]]
        cols = np.flatnonzero(row == i)
        first[i] = sl[0].start * w + sl[1].start + (cols[0] if cols.size else 0)
    ids = np.arange(1, n + 1)
    return ids[np.argsort(first[1:], kind="stable")]
