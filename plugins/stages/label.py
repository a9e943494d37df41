"""Built-in label stage: connected components, hole filling, minimum size, edges."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from katimage.registry import param, register
from katimage.segment.geometry import _flood_outside, fill_holes
from katimage.segment.measure_kernel import nonzero_index
from katimage.segment.stages import LabelStage

__all__ = ["Label", "fill_holes", "edge_labels"]


def edge_labels(labels: np.ndarray) -> np.ndarray:
    """Sorted label ids (> 0) that touch the image border."""
    border = np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])
    ids = np.unique(border)
    return ids[ids > 0]


def _assign_holes(labels: np.ndarray, holes: np.ndarray) -> None:
    """Fill each hole enclosed by a single region with that region's label (in place).

    A hole (4-connected background not reached from the border) whose 4-neighbours carry
    one label is a particle's own hole (texture, a highlight, a hollow look). A pocket of
    substrate enclosed by several particles of a dense cluster borders several regions
    and stays background (filling it would hand it out to its neighbours as cells).
    """
    nh, hl = cv2.connectedComponents(holes.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    if nh <= 1:
        return
    h_ids, l_ids = [], []
    for a_h, a_l in (
        (hl[1:, :], labels[:-1, :]), (hl[:-1, :], labels[1:, :]),
        (hl[:, 1:], labels[:, :-1]), (hl[:, :-1], labels[:, 1:]),
    ):
        m = (a_h > 0) & (a_l > 0)
        h_ids.append(a_h[m])
        l_ids.append(a_l[m])
    hh, ll = np.concatenate(h_ids).astype(np.int64), np.concatenate(l_ids).astype(np.int64)
    if hh.size == 0:
        return
    pairs = np.unique(hh * (int(labels.max()) + 1) + ll)
    ph = pairs // (int(labels.max()) + 1)
    n_lab = np.bincount(ph, minlength=nh)
    lut = np.zeros(nh, labels.dtype)
    single = n_lab == 1
    lut[ph[single[ph]]] = (pairs % (int(labels.max()) + 1))[single[ph]]
    fill = lut[hl]
    sel = fill > 0
    labels[sel] = fill[sel]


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

        See :meth:`apply_with_slices` (the same labels, without the boxes).
        """
        return self.apply_with_slices(mask, partition)[0]

    def apply_with_slices(self, mask: np.ndarray, partition: np.ndarray | None) -> tuple[np.ndarray, list]:
        """Labels as :meth:`apply`, and their bounding boxes.

        Parameters
        ----------
        mask : (M, N) bool ndarray
            Foreground.
        partition : (M, N) int ndarray or None
            Regions from a split stage (0 = background), relabelled in place when it is
            int32; None labels ``mask``.

        Returns
        -------
        labels : (M, N) int32 ndarray
            1..n (0 = background), in raster order of first pixel.
        slices : list of n (slice, slice) tuples
            ``scipy.ndimage.find_objects(labels)``, from the relabelling pass over the
            particle pixels (no extra pass over the image).
        """
        mask = np.ascontiguousarray(mask, dtype=bool)
        ctype = 8 if self.connectivity == 2 else 4
        pad = None
        if self.fill_holes:
            pad, outside = _flood_outside(mask)
            n_filled = pad.size - outside  # particle + hole pixels
        if partition is None:
            src = mask.view(np.uint8) if pad is None else np.not_equal(pad[1:-1, 1:-1], 2).view(np.uint8)
            del pad
            _, labels = cv2.connectedComponents(src, connectivity=ctype, ltype=cv2.CV_32S)
            del src
        else:
            labels = np.ascontiguousarray(partition, dtype=np.int32)
            holes = None
            if pad is not None and n_filled != cv2.countNonZero(labels):
                holes = (pad[1:-1, 1:-1] != 2) & (labels == 0)
            del pad
            if holes is not None:
                _assign_holes(labels, holes)
                del holes
        return _sequential(labels, self.min_size_px, self.exclude_edge)


_STRIP_PX = 1 << 21  # pixels a strip of :func:`_sequential` (its temporaries: 24 bytes a particle pixel of the strip)


def _sequential(labels: np.ndarray, min_size_px: int, exclude_edge: bool) -> tuple[np.ndarray, list]:
    """Relabel ``labels`` in place to 1..n in raster order of each label's first pixel.

    Labels with fewer than ``min_size_px`` pixels (and edge labels if ``exclude_edge``)
    are dropped. Two passes over the particle pixels, in strips of rows (the temporaries
    are a strip's, not the frame's: 8 bytes a particle pixel of the frame was the crowded
    field's peak). The first cuts each strip's pixels into runs (consecutive raster indices
    of one label): a label's first pixel is its first run's start, its size the sum of its
    run lengths, its box the extent of its runs (a run that wraps to the next row spans the
    full width; a run cut by a strip boundary gives the same first pixel, size and box as a
    whole one). The second rewrites the particle pixels. Returns the labels and
    ``scipy.ndimage.find_objects`` of them.
    """
    H, W = labels.shape
    n = int(labels.max(initial=0))
    if n == 0:
        return labels, []
    big = np.iinfo(np.int64).max
    first = np.full(n + 1, big)
    y1, x0, x1 = np.zeros(n + 1, np.int64), np.full(n + 1, big), np.zeros(n + 1, np.int64)
    size = np.zeros(n + 1, np.int64)
    rows = max(1, _STRIP_PX // max(W, 1))
    flat = labels.reshape(-1)
    for r in range(0, H, rows):
        fg = nonzero_index(labels[r:r + rows])
        if not fg.size:
            continue
        fg = fg.astype(np.int64)
        fg += r * W
        lab = flat[fg]
        cut = np.not_equal(lab[1:], lab[:-1])
        cut |= np.diff(fg) != 1
        start = np.r_[0, np.flatnonzero(cut) + 1]
        del cut
        stop = np.r_[start[1:], fg.size]
        run_lab = lab[start]
        lo, hi = fg[start], fg[stop - 1]
        del fg, lab
        ylo, xlo = np.divmod(lo, W)
        yhi, xhi = np.divmod(hi, W)
        wraps = ylo != yhi
        xlo[wraps] = 0
        xhi[wraps] = W - 1
        np.minimum.at(first, run_lab, lo)
        np.maximum.at(y1, run_lab, yhi)
        np.minimum.at(x0, run_lab, xlo)
        np.maximum.at(x1, run_lab, xhi)
        np.add.at(size, run_lab, stop - start)
    keep = first < big
    keep[0] = False
    if min_size_px > 1:
        keep &= size >= min_size_px
    if exclude_edge:
        keep[edge_labels(labels)] = False
    kept = np.flatnonzero(keep)
    kept = kept[np.argsort(first[kept], kind="stable")]
    lut = np.zeros(n + 1, np.int32)
    lut[kept] = np.arange(1, kept.size + 1, dtype=np.int32)
    if not np.array_equal(lut, np.arange(n + 1)):
        for r in range(0, H, rows):
            blk = labels[r:r + rows]
            fg = nonzero_index(blk)
            blk.reshape(-1)[fg] = lut[blk.reshape(-1)[fg]]
    y0 = (first[kept] // W).tolist()
    slices = [(slice(a, b), slice(c, d))
              for a, b, c, d in zip(y0, (y1[kept] + 1).tolist(), x0[kept].tolist(), (x1[kept] + 1).tolist())]
    return labels, slices
