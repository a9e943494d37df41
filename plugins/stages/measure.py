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

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.segment.geometry import crowded, ml_weights, outlines, shapes
from katimage.segment.measure_kernel import particle_sums, reach_px, subpixel_area
from katimage.segment.stages import MeasureStage
from katimage.table import Table

__all__ = ["ContourMeasure", "Measure", "crowded", "ml_weights", "shapes"]


def _all_outlines(labels: np.ndarray, ids: np.ndarray, box: np.ndarray, crowd: np.ndarray) -> list:
    """External outlines of every particle: one contour pass over the mask, windows for crowded ones.

    A particle without neighbours within ``reach`` is one connected component of the mask,
    so its outer contour in the whole-mask pass is its outline; a crowded particle may
    touch another and is traced alone in its bounding box.
    """
    n = ids.size
    out: list = [None] * n
    row = np.zeros(int(ids[-1]) + 1 if n else 1, np.int64)
    row[ids] = np.arange(n)
    mask = cv2.compare(labels, 0, cv2.CMP_NE)
    contours, hier = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    del mask
    if contours:
        start = np.array([c[0, 0] for c in contours]).reshape(-1, 2)
        k = labels[start[:, 1], start[:, 0]]
        j = row[k]
        take = np.flatnonzero((hier[0][:, 3] == -1) & ~crowd[j])
        for i, jj in zip(take.tolist(), j[take].tolist()):
            out[jj] = [contours[i]]
    for jj in [i for i in range(n) if out[i] is None]:  # crowded particles (and any odd one)
        y0, y1, x0, x1 = box[jj].tolist()
        out[jj] = outlines((labels[y0:y1, x0:x1] == ids[jj]).view(np.uint8))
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
            fg_local, subpx_ok``.

        Notes
        -----
        Sums, centroids and local levels of all particles come from one whole-image pass
        of :func:`katimage.segment.measure_kernel.particle_sums` (crowded neighbourhoods
        included, no per-particle loop); Feret and hull run in a worker thread meanwhile.
        """
        from katimage._validate import positive

        px_um = positive("px_um", px_um, fix="give the pixel size [um/px]")
        labels = np.ascontiguousarray(labels, dtype=np.int32)
        H, W = labels.shape
        if slices is None:
            slices = ndimage.find_objects(labels)
        ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=np.int64)
        box = np.array([(s[0].start, s[0].stop, s[1].start, s[1].stop) for s in slices if s is not None],
                       dtype=np.int64).reshape(ids.size, 4)
        kw = dict(margin_px=self.margin_px, bg_width_px=self.bg_width_px, core_depth_px=self.core_depth_px)
        with ThreadPoolExecutor(max_workers=1) as pool:
            shape_job = None
            if self.shape and ids.size:
                # cv2 releases the GIL: Feret/hull in a worker while the strips run here
                crowd = crowded(*box.T, reach_px(**kw, ring_px=2.0))
                shape_job = pool.submit(lambda: shapes(_all_outlines(labels, ids, box, crowd),
                                                       box[:, 3] - box[:, 2], box[:, 1] - box[:, 0]))
            sums = particle_sums(image, labels, slices=slices, **kw)
            shaped = shape_job.result() if shape_job is not None else None
        return self._table(sums, shaped, px_um, image_name, H, W)

    def _table(self, s, shaped, px_um, image_name, H, W) -> Table:
        n = s.ids.size
        y0, y1, x0, x1 = s.box.T
        bw, bh = (x1 - x0).astype(np.int64), (y1 - y0).astype(np.int64)
        edge = (y0 == 0) | (x0 == 0) | (y1 == H) | (x1 == W)
        count = s.count
        area_sub, fg, bg, ok = subpixel_area(s)
        area_sub = np.where(ok, area_sub, count)  # where the model does not hold: the pixel count
        d_sub_px = 2.0 * np.sqrt(area_sub / np.pi)
        d_count_px = 2.0 * np.sqrt(count / np.pi)
        d_px = d_sub_px if self.diameter == "subpixel" else d_count_px
        out = {
            "image": np.full(n, image_name, dtype=object),
            "label": s.ids,
            "y_um": (s.cy + 0.5) * px_um,
            "x_um": (s.cx + 0.5) * px_um,
            "d_um": d_px * px_um,
            "d_count_um": d_count_px * px_um,
            "area_um2": count * px_um**2,
            "px_per_d": d_px,
            "edge": edge,
            "resolved": d_px >= self.min_px_per_d,
            "ml_weight": ml_weights(bw, bh, W, H, edge),
            "px_um": np.full(n, px_um),
            "image_h_px": np.full(n, H, dtype=np.int64),
            "image_w_px": np.full(n, W, dtype=np.int64),
            "area_subpx_um2": area_sub * px_um**2,
            "bbox_w_px": bw,
            "bbox_h_px": bh,
            "bg_grey": bg,
            "fg_grey": fg,
            "fg_local": np.isfinite(fg),
            "subpx_ok": ok,
        }
        if self.shape:
            fmax, fmin, hull, perim = shaped if shaped is not None else (np.zeros(n),) * 4
            out["feret_max_um"] = fmax * px_um
            out["feret_min_um"] = fmin * px_um
            with np.errstate(invalid="ignore", divide="ignore"):
                circ = np.where(perim > 0, 4 * np.pi * count / np.maximum(perim, 1e-12) ** 2, 1.0)
                out["circularity"] = np.minimum(circ, 1.0)
                out["solidity"] = np.where(hull > 0, count / np.maximum(hull, 1e-12), 1.0)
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
