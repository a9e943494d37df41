"""Built-in measure stage: pixel-count and sub-pixel (partial-area) diameters, shape, trust flags.

Sub-pixel area (partial-area / grey-level integral)
---------------------------------------------------
A blurred, sampled particle of true area A on a background of level ``bg`` with
foreground level ``fg`` satisfies ``sum_p (I_p - bg) = A (fg - bg)`` over any window
that contains the whole blur spread, for any symmetric PSF (the PSF integrates to 1)
and whatever the threshold. The sums come from one whole-image pass of the core kernel
(:mod:`katimage.segment.measure_kernel`, classes and owners in its notes). Per particle:

1. *blur*: the image's blur ``sigma`` is measured on the edges of its largest particles
   (:func:`~katimage.segment.measure_kernel.blur_sigma_px`); with ``adapt_to_blur`` the
   margin becomes ``max(margin_px, ceil(3.5 sigma))`` and the depth of a trusted core
   ``max(core_depth_px, 2.5 sigma)``;
2. *zone*: the particle's pixels plus the background pixels within the margin that are
   nearer to it than to any other particle (nearest-label partition, so a touching
   neighbour's light is excluded);
3. *background*: median grey of the annulus ``margin < distance <= margin + bg_width_px``
   of the pixels nearest to it (local, so uneven illumination cancels);
4. *foreground*: median grey of its own core deeper than the trusted depth;
5. ``area = sum_zone (I - bg) / (fg - bg)``, ``d = 2 sqrt(area / pi)``.

Where the model cannot hold -- no core deep enough for the blur (small particles, a wide
PSF), no annulus, no contrast -- the particle keeps its pixel-count diameter and
``subpx_ok = False``; its missing level is NaN (``fg_grey``/``bg_grey``, an empty CSV
cell). No particle borrows another particle's level or the image's. ``fg_local`` says
that the particle has a core at ``core_depth_px``; ``blur_sigma_px`` is the measured blur.

Which diameter is ``d_um``
--------------------------
Measured on independent scenes (``tests/_truth_fields.py``: uint16 camera, shot and read
noise, lognormal sizes gsd 1.1, 35 % in touching pairs down to 1 : 5, dust, random
placement; 768^2, two seeds each; the default pipeline's own labels; |error| median /
p95 in %, recall of the segmentation beside it), one effect at a time (PSF 0.1 d unless
named):

============  ======  ==============  ==============  ==============
10 px/d       recall  sub-pixel       contour         pixel count
============  ======  ==============  ==============  ==============
flat          0.97    0.55 / 3.9      2.5 / 5.5       2.9 / 7.0
highlight     0.96    1.1 / 3.8       1.5 / 4.7       5.9 / 13
halo bright   0.98    3.8 / 6.6       4.9 / 7.4       2.1 / 5.5
halo dark     0.95    4.2 / 6.3       0.7 / 4.9       7.0 / 14
texture       0.97    0.59 / 3.6      2.5 / 5.2       3.2 / 7.9
limb          0.98    2.3 / 5.6       4.9 / 7.8       4.9 / 9.9
gradient      0.97    0.56 / 3.8      2.5 / 5.4       3.3 / 7.5
PSF 0.25 d    0.83    6.4 / 15        4.5 / 13        7.9 / 23
dense (35 %)  0.97    0.65 / 4.4      2.4 / 5.7       5.7 / 11
all effects   0.89    2.5 / 16        2.2 / 16        8.4 / 19
============  ======  ==============  ==============  ==============

============  ======  ==============  ==============  ==============
20 px/d       recall  sub-pixel       contour         pixel count
============  ======  ==============  ==============  ==============
flat          1.00    0.48 / 2.2      1.9 / 3.6       5.2 / 8.6
highlight     0.99    0.92 / 2.6      1.1 / 2.9       4.8 / 8.1
halo bright   1.00    2.9 / 4.9       4.1 / 5.7       4.2 / 7.7
halo dark     0.99    3.5 / 4.8       0.7 / 2.9       7.7 / 12
texture       1.00    0.55 / 2.1      1.9 / 3.6       5.5 / 8.8
limb          0.99    2.5 / 4.2       4.4 / 6.3       2.3 / 5.0
gradient      1.00    0.53 / 2.3      1.9 / 3.5       3.8 / 6.8
PSF 0.25 d    0.83    5.7 / 14        5.3 / 13        7.7 / 20
dense (35 %)  0.99    0.51 / 2.3      1.7 / 3.7       5.1 / 8.8
all effects   0.88    1.2 / 13        1.3 / 13        3.9 / 15
============  ======  ==============  ==============  ==============

So ``d_um`` is the sub-pixel diameter (``diameter = "subpixel"``): it is the best or
within noise of the best on flat, highlighted, textured, shaded, tilted and dense fields
at both sizes, where the pixel count carries the threshold's offset (+3 to +8 %) and
the half-level contour the blur's curvature bias (about ``-sigma^2 / (2 r)``). It does
*not* hold against a halo (the halo's light is integrated: -3.8 % bright, +4.2 % dark
at 10 px/d) nor against limb darkening or brightening (-2.3 %), and a PSF of 0.25 d
leaves no blur-free core at 10-20 px/d (``subpx_ok = False`` for 40-70 % of the
particles, which keep the pixel count). With ``adapt_to_blur`` (blur-scaled margin and
core) the 20 px/d errors on flat, highlighted, textured, tilted and dense fields fell
from 1.1-2.0 % to 0.5-0.9 % (median) against fixed 4 / 3 px, and "all effects" from
1.9 / 14 % to 1.2 / 13 %; halo-bright and limb fields got worse (1.2 -> 2.9 %,
0.9 -> 2.5 %), where the fixed margin's truncation had cancelled part of their bias.
The p95 on plain fields (2-4 %) comes mostly from the labels: where a touching pair is
cut off its contact line, the cut moves area between the partners (with labels drawn at
the true edge plus 0.5 px, flat fields give 0.47 / 1.5 % at 10 px/d and 0.30 / 0.9 % at
20 px/d). Issue 13's targets (0.5 / 2 % at 10 px/d, 0.3 / 1 % at 20 px/d) are met by no
row with the default pipeline's labels.
Reproduce: ``python tests/_measure_figures.py [kinds] [px_per_d,...]``.

The pixel-count ECD (``d_count_um``) is reported beside it.

Trust rules: ``px_per_d = d / px``; ``resolved = px_per_d >= min_px_per_d`` (the paper's
10 px per diameter); edge-touching particles are flagged, get ``ml_weight = 0``; the
others carry the Miles-Lantuejoul weight ``W H / ((W - Fx - 1)(H - Fy - 1))`` (Fx, Fy the
bounding-box extents [px]; :func:`katimage.segment.geometry.ml_weights`) that makes edge
exclusion unbiased [1]_.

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

from katimage.registry import param, register
from katimage.segment.geometry import crowded, ml_weights, outlines, shapes
from katimage.segment.measure_kernel import blur_sigma_px, particle_sums, reach_px, subpixel_area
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
    adapt_to_blur: bool = param(True, help="widen the margin to 3.5 and the core depth to 2.5 x the image's measured blur")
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
            from scipy import ndimage

            slices = ndimage.find_objects(labels)
        ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=np.int64)
        box = np.array([(s[0].start, s[0].stop, s[1].start, s[1].stop) for s in slices if s is not None],
                       dtype=np.int64).reshape(ids.size, 4)
        sigma = float("nan")
        margin, depth_safe = self.margin_px, self.core_depth_px
        if self.adapt_to_blur and ids.size:
            count = np.bincount(labels.ravel(), minlength=int(ids[-1]) + 1)[ids].astype(np.float64)
            sigma = blur_sigma_px(image, labels, box, ids, count)
            if np.isfinite(sigma):
                margin = max(margin, float(np.ceil(3.5 * sigma)))
                depth_safe = max(depth_safe, 2.5 * sigma)
        kw = dict(margin_px=margin, bg_width_px=self.bg_width_px, core_depth_px=self.core_depth_px,
                  ring_px=depth_safe - self.core_depth_px)
        with ThreadPoolExecutor(max_workers=1) as pool:
            shape_job = None
            if self.shape and ids.size:
                # cv2 releases the GIL: Feret/hull in a worker while the strips run here
                crowd = crowded(*box.T, reach_px(**kw))
                shape_job = pool.submit(lambda: shapes(_all_outlines(labels, ids, box, crowd),
                                                       box[:, 3] - box[:, 2], box[:, 1] - box[:, 0]))
            sums = particle_sums(image, labels, slices=slices, **kw)
            shaped = shape_job.result() if shape_job is not None else None
        sums.blur_sigma_px = sigma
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
            "fg_local": np.isfinite(s.median["core"]),
            "subpx_ok": ok,
            "blur_sigma_px": np.full(n, s.blur_sigma_px),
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
        from scipy import ndimage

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
