"""Built-in measure stage: edge-profile, grey-level integral and pixel-count diameters, shape, trust flags.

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

Edge-profile diameter
---------------------
The grey-level integral counts every grey value that differs from the particle's
background: a halo, a rim darker or brighter than the interior, the tails of a wide PSF.
The edge-profile diameter (:mod:`katimage.segment.edge_profile`) locates the edge
instead: the kernel's pass also bins each particle's own pixels by their distance to
its centroid (the nearest-label partition, so a neighbour's light is never in it), and a
blurred-disc model with the particle's own contrast and background, plus a halo ring and
limb shading (a dome of the sphere's projected thickness), is fitted to that radial
profile. The blur, the halo and the limb are the optics: fitted once per image on up to
80 median-sized particles whose profile no neighbour cuts (never told), the halo and the
limb only where an F test calls for them and the limb only where those particles'
``R / sigma >= 3``. ``edge_ok`` is False where the model cannot hold (no minimum in the
search range, the contrast of the wrong sign, ``R / sigma < 1.5``: a blob blurred over its
whole width); those particles keep the grey-level integral (``subpx_ok``), else the pixel
count. Columns: ``d_edge_um`` (NaN where not ``edge_ok``), ``edge_ok``, ``edge_sigma_px``,
``halo_amp``, ``halo_w_px``, ``limb_amp``, ``curv_amp``, and ``optics_misfit`` (the share of the
optics fit's cost that a model refused at a bound would have removed:
:attr:`katimage.segment.edge_profile.EdgeOptics.misfit`).

Which diameter is ``d_um``
--------------------------
Measured on independent scenes (``python tests/_measure_figures.py``:
``tests/_truth_fields.py``, 12-bit camera, shot and read noise, lognormal sizes gsd 1.1,
15 % coverage, 35 % touching, random placement, two 768^2 fields (seeds 0-1), the default
pipeline's own labels; |error| median / p95 in %), one effect at a time on flat discs
(PSF 0.1 d unless named; ``limb``: a rim term drawn in [-0.3, 0.4] per field; ``real``:
every effect, the PSF drawn in 0.10-0.25 d):

===============  ===============  ===============  ===============  ===============
10 px/d          edge fit         integral         contour          pixel count
===============  ===============  ===============  ===============  ===============
flat             0.20 / 0.7       0.53 / 3.6       2.42 / 5.3       2.83 / 6.9
highlight        0.93 / 1.9       1.06 / 3.8       1.39 / 4.0       5.74 / 13.4
halo bright      0.26 / 1.0       3.78 / 6.3       4.83 / 7.3       2.07 / 5.5
halo dark        0.39 / 1.2       4.19 / 6.4       0.72 / 3.9       6.77 / 14.3
texture          0.23 / 0.8       0.58 / 3.4       2.43 / 4.9       3.10 / 7.8
limb             0.23 / 0.8       2.23 / 5.4       4.90 / 7.6       4.83 / 9.9
gradient         0.21 / 0.9       0.53 / 3.8       2.44 / 5.2       3.08 / 7.3
PSF 0.25 d       0.84 / 13.2      5.57 / 15.1      4.97 / 14.7      7.51 / 19.4
dense (35 %)     0.22 / 1.0       0.64 / 4.2       2.37 / 5.6       5.65 / 10.8
real             1.56 / 11.2      2.67 / 17.4      2.45 / 17.4      7.96 / 19.6
===============  ===============  ===============  ===============  ===============

At 20 px/d, edge fit against integral: flat 0.09 / 0.4 against 0.47 / 2.1; highlight 1.12 /
2.0 against 0.91 / 2.6; halo bright 0.57 / 1.3 against 2.85 / 4.9; halo dark 0.31 / 0.8
against 3.48 / 4.6; texture 0.16 / 0.5 against 0.55 / 2.0; limb 0.12 / 0.5 against 2.50 /
4.4; gradient 0.12 / 0.6 against 0.51 / 2.2; PSF 0.25 d 0.50 / 14.0 against 5.63 / 14.2;
dense 0.11 / 0.4 against 0.51 / 2.3; real 1.68 / 14.7 against 1.36 / 14.0 (there the
integral's errors of opposite sign, a halo's light and a limb, happen to cancel on these
two fields). Before the limb term (last round's notes): limb 0.85 (10 px/d) and 0.55 %
(20 px/d), highlight 1.20 and 1.13 %.

On issue 13's realistic fields (``tests/test_accuracy_independent.py``, four 1024^2 fields
per resolution: PSF 0.10, 0.15, 0.20, 0.25 d, every effect) the edge fit against the
integral of the same labels, median / p95 %, on three seed sets (the test's, +7000,
+9000): 10 px/d 1.18 / 5.2, 1.32 / 7.3, 1.36 / 8.1 against 6.45 / 14.6, 4.08 / 13.5,
3.93 / 14.3; 20 px/d 1.89 / 8.8, 1.03 / 3.5, 0.76 / 4.6 against 5.55 / 15.9, 4.48 / 12.4,
2.90 / 11.7. What the edge fit does not fix (its module notes): a limb under ``R / sigma``
3 (fields at 0.2-0.25 d: about 10 x the limb amplitude, up to +4 %), a halo narrower than
half the blur (+2 to +3.5 %) and the highlight (-1.3 to +0.7 %).

So ``d_um`` is the edge-profile diameter (``diameter = "edge"``): it is 2-6 x closer than
the integral on every kind but one pair of fields, and where it does not hold it says so
(``edge_ok``) and ``d_um`` falls back to the integral. ``diameter = "subpixel"`` keeps the
integral, ``"count"`` the pixel count. ``tests/test_measure_kernel.py`` checks the edge
fit on blurred discs with and without a halo, with limb shading, its flag on a blob, and
that flat discs get neither a halo nor a limb.

Irregular particles. The edge model is a disc's: around the centroid, an elongated or
lobed outline spreads the edge over a range of radii. Measured on irregular particles drawn
outside the package (ellipses of aspect 1.2-2.0 and lobed outlines, 5-8 lobes of +-12 % of
the radius; flat, PSF 1 px, 12 % coverage, 20 px/d): when the optics were fitted on them too,
the blur came out 2.2-2.3 px for a true 1.0 with a limb of +0.5-0.6, and ``d_um`` was -3 to
-7 % (status ok, the integral within 0.3 %). The optics are now fitted on round particles
only (second-moment aspect ratio ``OPTICS_ASPECT_MAX`` = 1.1; drawn discs 1.01-1.02): on a
field of aspects 1.0-1.6 the edge fit is then within 0.2 % up to an aspect of 1.3, -0.3 to
-0.7 % at 1.3-1.45 and -1.1 % beyond, the integral within 0.3 % throughout; beyond
``EDGE_ASPECT_MAX`` = 1.45 (merged pairs and elongated particles), ``d_um`` is the integral.
With fewer than five round particles (and under half of them round) no edge fit is trusted:
the ellipse fields at 12-40 px/d then give -0.1 to +0.2 %, the lobed ones at 12-20 px/d +0.1
to +0.4 % (the integral; the split cuts lobed outlines at the notches between lobes: 467
objects for 400 particles at 20 px/d, 181 for 100 at 40, status ok; ``notch = 0`` in the
watershed stage keeps them whole: 401 and 100). On issue 13's realistic fields (10 px/d) the
median |error| moved 1.19 -> 1.11 % and the p95 4.94 -> 5.03 %; at 20 px/d 1.73 / 6.07 %
unchanged. On the two AMPIS SEM images that get the edge fit (Sc2Tile 003-001, Sc3Tile 010-001;
the other four are step-edged, mid-level counts), 21-25 particles an image (satellites,
doublets: aspect over 1.45) now have the integral, about +5 % against their edge fit and +3 %
against their pixel count (the integral reads the SEM's edge brightening; their mid-level
count would be -0.5 %, but it is -0.6 % on flat ellipses and -10 % beside a dark halo, where the
integral is +0.05 % and -5 %); the others' diameters moved by +0.1 %.

Where the image's edges are steps -- the fitted blur under ``SIGMA_MIN_PX`` (0.3 px; an
area-integrating pixel alone gives 0.29 px): binary drawings, an SEM's point-sampled,
edge-enhanced scans -- ``d_um`` is the pixel count at each particle's own mid-level
(``d_method = "midlevel"``, :func:`~katimage.segment.measure_kernel.midlevel_area`): within
2 px of the label's boundary the raw pixels on the particle's side of ``(fg + bg) / 2`` are
counted. The grey-level integral's premise, one interior level, fails on textured,
edge-brightened particles; the label's own count moves with the global threshold's place on
the filtered image (a 1 px Gaussian blurs the step). Measured:

- independent step-edge scene (``tests/test_measure_kernel.py``: point-sampled discs of
  16-40 px, edge brightening inside, an undershoot outside, texture; four seeds): mid-level
  0.13-0.14 % median |error| (p95 0.4-0.5 %), the label's count +6.2 to +7.1 %, the
  integral +1.0 to +1.2 %;
- the six AMPIS metal-powder SEM images (no truth; fitted blur 0.05 px on four of them):
  against the label's count, mid-level -1.0 to -1.8 % (median per image), the integral
  +2.1 to +3.8 %; a level at a quarter of the contrast instead of a half moves the
  mid-level count by +0.4 to +0.5 %; the edge fit, run there with its blur test off, lies
  between (-0.8 to +0.2 %, p5 -3.5 to -6.5 %, p95 +5 to +8 %: it measures a mean radius
  about the centroid);
- the ISO TR 19672 binary disks: the mid-level count is the count (within 0.05 px of the
  nominal ECD from 5 px); the edge fit is 0.04 (30-90 px) to 0.14 px (5 px) low.

A particle without its own levels keeps the label's count. ``d_method`` names the diameter
each row's ``d_um`` is (``edge``, ``integral``, ``midlevel``, ``count``).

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
from katimage.segment.edge_profile import OPTICS_SAMPLE, SIGMA_MIN_PX, EdgeOptics, fit_optics, fit_radii, profile_window
from katimage.segment.measure_kernel import (blur_sigma_px, label_moments, midlevel_area, particle_sums, reach_px,
                                             subpixel_area)
from katimage.segment.stages import MeasureStage
from katimage.table import Table

__all__ = ["ContourMeasure", "Measure", "crowded", "ml_weights", "shapes"]

#: most aspect ratio (of the label's second moments) of an optics-sample particle (a disc: 1.01-1.02)
OPTICS_ASPECT_MAX = 1.1
#: most aspect ratio of a particle whose ``d_um`` is the edge fit (module notes: irregular particles)
EDGE_ASPECT_MAX = 1.45
#: least share of a full annulus that the profile of an optics-sample particle holds outside its label
PROFILE_WHOLE = 0.97
#: the same share when fewer than five particles have a whole profile (dense islands: the
#: spheres on an island's rim have half of it; inside an island, the neighbours' light fills
#: the annulus and widens the fitted PSF: 2.8 % small diameters on a field of ``dense_islands``)
PROFILE_HALF = 0.5
#: least share of the band inside the edge that a symmetric profile keeps (_profiles_with_interior)
INTERIOR_MIN = 0.05


def _profiles_with_interior(s, r0: np.ndarray, half: float, bin_px: float, sigma_px: float):
    """The profiles the radii are fitted on: ``prof_*`` of :func:`particle_sums`, or, where
    those keep under ``INTERIOR_MIN`` of the band ``r0 - 2 sigma .. r0`` inside the edge,
    ``prof_*`` and ``mirror_*`` together (the pixels near two labels left out, not their
    mirror images). The rows are replaced in ``s.prof_*`` (no copies: peak memory).

    Why (measured): a small particle touching a large one under a wide PSF (20 px/d, PSF
    0.25 d: ``apart`` 8 px) loses its whole interior to the symmetric rule: the pixels near
    the large label and their mirror images cover it. The fit then found its step in the
    large particle's light, outside: +30 to +51 % on the worst particles of issue 13's fields
    (``tests/_truth_fields.py``), with ``edge_ok`` True. Keeping the mirror images there:
    10 px/d median / p95 1.19 / 5.23 -> 1.19 / 4.96 %, 20 px/d 1.81 / 8.56 -> 1.72 / 6.07 %;
    on the seed sets +7000 and +9000 (not looked at while choosing): p95 7.36 -> 5.82 and
    8.13 -> 6.75 % at 10 px/d, 3.45 -> 3.46 and 4.56 -> 3.28 % at 20 px/d, medians equal or
    lower. Why only where the band is nearly empty: swapping wherever it keeps under 25 %
    took in the centroid's pull toward the neighbour that the symmetric rule is there to
    cancel (10 px/d: p95 5.23 -> 6.14 %, the small partners' bias -0.7 -> -1.1 %).
    Other ``apart`` rules, tried before this one on the same fields (10 / 20 px/d, median /
    p95): 1.5 sigma (kept) 1.19 / 5.23, 1.81 / 8.56 %; 1 sigma 1.22 / 5.14, 1.91 / 6.50 %
    (medians higher); 2.5 sigma 1.17 / 12.83, 2.02 / 15.19 %; no mirror images 1.24 / 7.17,
    1.98 / 7.19 %; no pixel left out 1.30 / 9.87, 2.26 / 11.47 %.
    """
    if s.mirror_n is None or not s.mirror_n.any():
        return s.prof_n, s.prof_grey, s.prof_r
    # the band's bins: the same columns for every particle (bin k starts at r0 - half + k bin_px)
    k0 = max(int(np.floor((half - 2.0 * sigma_px) / bin_px)), 0)
    k1 = min(int(np.floor(half / bin_px)), s.prof_n.shape[1])
    lo = r0[:, None] - half + bin_px * np.arange(k0, k1)[None, :]
    band = (lo >= np.maximum(r0 - 2.0 * sigma_px, 0.0)[:, None]) & (lo + bin_px <= r0[:, None])
    full = (np.pi * ((lo + bin_px) ** 2 - np.maximum(lo, 0.0) ** 2) * band).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = (s.prof_n[:, k0:k1] * band).sum(1) / full
    del lo, band, full
    crowded = np.flatnonzero(s.crowded)  # the rows of mirror_*
    pick = (share[crowded] < INTERIOR_MIN) & (s.mirror_n.sum(1) > 0)
    swap, m = crowded[pick], np.flatnonzero(pick)
    n_px, grey, r_px = s.prof_n, s.prof_grey, s.prof_r  # rows ``swap`` replaced in place
    n1, n2 = n_px[swap], s.mirror_n[m].astype(np.float64)
    n = n1 + n2
    with np.errstate(invalid="ignore", divide="ignore"):
        for out, b in ((grey, s.mirror_grey), (r_px, s.mirror_r)):
            out[swap] = (np.where(n1 > 0, out[swap] * n1, 0.0) + np.where(n2 > 0, b[m] * n2, 0.0)) / n
    n_px[swap] = n
    return n_px, grey, r_px


def _whole_outlines(labels: np.ndarray, ids: np.ndarray, crowd: np.ndarray) -> list:
    """External outlines of the particles without neighbours, from one contour pass over the
    mask (None for the others): such a particle is one connected component of the mask, so
    its outer contour in the pass is its outline. The pass holds a mask of the frame (one
    byte a pixel): :meth:`Measure.apply` runs it before the sums, not beside them (peak memory).
    """
    n = ids.size
    out: list = [None] * n
    if not n or crowd.all():
        return out
    row = np.zeros(int(ids[-1]) + 1, np.int64)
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
    return out


def _all_outlines(labels: np.ndarray, ids: np.ndarray, box: np.ndarray, out: list) -> list:
    """External outlines of every particle: ``out`` of :func:`_whole_outlines`, completed by
    tracing each crowded particle (it may touch another) alone in its bounding box."""
    for jj in [i for i in range(ids.size) if out[i] is None]:  # crowded particles (and any odd one)
        y0, y1, x0, x1 = box[jj].tolist()
        out[jj] = outlines((labels[y0:y1, x0:x1] == ids[jj]).view(np.uint8))
    return out


@register
@dataclass(frozen=True)
class Measure(MeasureStage):
    """Particle table: edge-profile, sub-pixel integral and pixel-count ECD, Feret, circularity, solidity, flags."""

    name = "measure"
    min_px_per_d: float = param(10.0, unit="px", min=0.0, help="particles with fewer px per diameter are unresolved")
    margin_px: float = param(4.0, unit="px", min=0.0, max=100.0, help="blur margin around each particle (>= 3 PSF sigma)")
    bg_width_px: float = param(3.0, unit="px", min=1.0, max=100.0, help="width of the local background annulus")
    core_depth_px: float = param(3.0, unit="px", min=1.0, max=100.0, help="depth inside the label of the foreground core")
    diameter: str = param("edge", choices=("edge", "subpixel", "count"),
                          help="which ECD is d_um: edge-profile fit, grey-level integral or pixel count")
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
            fg_local, subpx_ok, blur_sigma_px, d_edge_um, edge_ok, edge_sigma_px, halo_amp, halo_w_px, limb_amp, curv_amp, optics_misfit``.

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
        edge_fit = self.diameter == "edge" and ids.size > 0
        if (self.adapt_to_blur or edge_fit) and ids.size:
            count, cy, cx, syy, sxx, sxy = label_moments(labels, ids, second=True)
            half_tr = 0.5 * (syy + sxx)
            root = np.sqrt(np.maximum(half_tr * half_tr - (syy * sxx - sxy * sxy), 0.0))
            with np.errstate(invalid="ignore", divide="ignore"):
                aspect = np.sqrt((half_tr + root) / np.maximum(half_tr - root, 1e-12))
            del syy, sxx, sxy, half_tr, root
            sigma = blur_sigma_px(image, labels, box, ids, count)
            if np.isfinite(sigma) and self.adapt_to_blur:
                margin = max(margin, float(np.ceil(3.5 * sigma)))
                depth_safe = max(depth_safe, 2.5 * sigma)
        kw = dict(margin_px=margin, bg_width_px=self.bg_width_px, core_depth_px=self.core_depth_px,
                  ring_px=depth_safe - self.core_depth_px)
        profile = None
        if edge_fit:
            span, half, bin_px = profile_window(sigma)
            r0 = np.sqrt(count / np.pi)
            apart = max(2, int(round(1.5 * sigma))) if np.isfinite(sigma) else 2  # measured: 2 px at sigma 1 px
            profile = (cy, cx, r0, half, bin_px, apart)
        with ThreadPoolExecutor(max_workers=1) as pool:
            shape_job = None
            if self.shape and ids.size:
                # cv2 releases the GIL: Feret/hull in a worker while the strips run here
                whole = _whole_outlines(labels, ids, crowded(*box.T, reach_px(**kw)))
                shape_job = pool.submit(lambda: shapes(_all_outlines(labels, ids, box, whole),
                                                       box[:, 3] - box[:, 2], box[:, 1] - box[:, 0]))
            sums = particle_sums(image, labels, slices=slices, profile=profile, **kw)
            edge_res = self._edge_fit(sums, sigma, span, H, W, half, bin_px, margin, aspect) if edge_fit else None
            shaped = shape_job.result() if shape_job is not None else None
        sums.blur_sigma_px = sigma
        return self._table(sums, shaped, px_um, image_name, H, W, edge_res, image=image, labels=labels)

    @staticmethod
    def _edge_fit(s, sigma: float, span: float, H: int, W: int, half: float, bin_px: float, margin: float,
                  aspect: np.ndarray):
        """(fit dict of :func:`fit_radii`, EdgeOptics) of every particle's radial profile.

        The optics are fitted on round particles (``aspect``, the labels' second-moment aspect
        ratio, at most ``OPTICS_ASPECT_MAX``) whose profile is whole: outside the label, out to
        the margin, the profile holds at least ``PROFILE_WHOLE`` of the pixels of a full
        annulus (a neighbour's share, the pixels near two labels, the frame take them away);
        with fewer than five of them, on those that hold ``PROFILE_HALF`` of it, then on any
        round one. With fewer than five round particles, and fewer than half the interior
        ones, no fit is ``ok`` (the disc model's optics cannot be measured), nor where
        ``aspect > EDGE_ASPECT_MAX``.
        """
        r0 = np.sqrt(s.count / np.pi)
        y0, y1, x0, x1 = s.box.T
        nb = s.prof_n.shape[1]
        lo = r0[:, None] - half + bin_px * np.arange(nb)[None, :]  # inner radius of each bin
        ring = (lo >= r0[:, None] + 1.0) & (lo + bin_px <= r0[:, None] + margin - 1.0)
        full = np.pi * ((lo + bin_px) ** 2 - np.maximum(lo, 0.0) ** 2)
        with np.errstate(invalid="ignore", divide="ignore"):
            whole = (s.prof_n * ring).sum(1) / (full * ring).sum(1)
        del lo, ring, full  # (n, bins) each: not held through the fits
        interior = (y0 > 0) & (x0 > 0) & (y1 < H) & (x1 < W) & (s.count >= 12)
        round_ = aspect <= OPTICS_ASPECT_MAX
        n_round = np.count_nonzero(interior & round_)
        # irregular particles: too few round ones to measure the disc model's optics on (a
        # near-empty field of a few round particles keeps them)
        no_discs = n_round < 5 and n_round < 0.5 * np.count_nonzero(interior)
        interior &= round_
        cand = np.flatnonzero(interior & (whole >= PROFILE_WHOLE))
        if cand.size < 5:  # too few isolated particles: those with half their annulus or more
            cand = np.flatnonzero(interior & (whole >= PROFILE_HALF))
        if cand.size < 5:  # then any interior one
            cand = np.flatnonzero(interior)
        order = cand[np.argsort(s.count[cand], kind="stable")]
        mid = order.size // 2
        sample = order[max(mid - OPTICS_SAMPLE // 2, 0): mid + OPTICS_SAMPLE // 2]  # the median-sized ones
        optics = fit_optics(s.prof_n, s.prof_grey, s.prof_r, r0, sigma, sample, span) if sample.size and not no_discs \
            else EdgeOptics(sigma if np.isfinite(sigma) else 1.0)
        n_px, grey, r_px = _profiles_with_interior(s, r0, half, bin_px, optics.sigma_px)
        s.mirror_n = s.mirror_grey = s.mirror_r = None  # taken in: not held through the fits
        fit = fit_radii(n_px, grey, r_px, r0, optics, span)
        fit["ok"] = fit["ok"] & (aspect <= EDGE_ASPECT_MAX) & (not no_discs)
        return fit, optics

    def _table(self, s, shaped, px_um, image_name, H, W, edge_res=None, *, image=None, labels=None) -> Table:
        n = s.ids.size
        y0, y1, x0, x1 = s.box.T
        bw, bh = (x1 - x0).astype(np.int64), (y1 - y0).astype(np.int64)
        edge = (y0 == 0) | (x0 == 0) | (y1 == H) | (x1 == W)
        count = s.count
        area_sub, fg, bg, ok = subpixel_area(s)
        area_sub = np.where(ok, area_sub, count)  # where the model does not hold: the pixel count
        d_sub_px = 2.0 * np.sqrt(area_sub / np.pi)
        d_count_px = 2.0 * np.sqrt(count / np.pi)
        if edge_res is not None:
            fit, optics = edge_res
            edge_ok = fit["ok"]
            d_edge_px = np.where(edge_ok, 2.0 * fit["radius_px"], np.nan)
        else:
            optics, edge_ok, d_edge_px = None, np.zeros(n, bool), np.full(n, np.nan)
        steps = optics is not None and optics.sigma_px < SIGMA_MIN_PX and self.diameter == "edge"
        d_mid_px = np.full(n, np.nan)
        if steps:  # the edges are steps (module notes): the count at each particle's own mid-level
            with np.errstate(invalid="ignore"):
                d_mid_px = 2.0 * np.sqrt(midlevel_area(image, labels, s.ids, fg, bg) / np.pi)
        if self.diameter == "edge":  # where the edge model does not hold: the integral, else the count
            method = np.where(edge_ok, "edge", np.where(steps & np.isfinite(d_mid_px), "midlevel",
                                                        np.where(ok & ~steps, "integral", "count")))
        else:
            method = np.full(n, "integral" if self.diameter == "subpixel" else "count")
            method[(method == "integral") & ~ok] = "count"
        d_px = np.select([method == "edge", method == "integral", method == "midlevel"],
                         [d_edge_px, d_sub_px, d_mid_px], d_count_px)
        out = {
            "image": np.full(n, image_name, dtype=object),
            "label": s.ids,
            "y_um": (s.cy + 0.5) * px_um,
            "x_um": (s.cx + 0.5) * px_um,
            "d_um": d_px * px_um,
            "d_count_um": d_count_px * px_um,
            "d_method": method.astype(object),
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
            "d_edge_um": d_edge_px * px_um,
            "edge_ok": edge_ok,
            "edge_sigma_px": np.full(n, optics.sigma_px if optics is not None else np.nan),
            "halo_amp": np.full(n, optics.halo_amp if optics is not None else np.nan),
            "halo_w_px": np.full(n, optics.halo_w_px if optics is not None else np.nan),
            "limb_amp": np.full(n, optics.limb_amp if optics is not None else np.nan),
            "curv_amp": np.full(n, optics.curv_amp if optics is not None else np.nan),
            "optics_misfit": np.full(n, optics.misfit if optics is not None else np.nan),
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
