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

from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.segment.stages import MeasureStage
from katimage.table import Table

__all__ = ["Measure", "ml_weights"]

_CORNERS = np.array([[-0.5, -0.5], [0.5, -0.5], [-0.5, 0.5], [0.5, 0.5]], np.float32)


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


def _shape(own_u8: np.ndarray) -> tuple[float, float, float, float, float]:
    """(feret_max, feret_min, hull_area, perimeter, n_pixels) of one mask, in px."""
    contours, _ = cv2.findContours(own_u8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    pts = np.concatenate(contours).reshape(-1, 2).astype(np.float32)
    perim = float(sum(cv2.arcLength(c, True) for c in contours))
    hull = cv2.convexHull(pts).reshape(-1, 2)
    corners = (hull[:, None, :] + _CORNERS[None]).reshape(-1, 2)
    hull = cv2.convexHull(corners).reshape(-1, 2)
    diff = hull[:, None, :] - hull[None, :, :]
    feret_max = float(np.sqrt((diff**2).sum(-1).max()))
    feret_min = float(min(cv2.minAreaRect(hull)[1]))
    return feret_max, feret_min, float(cv2.contourArea(hull)), perim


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

    def apply(self, image: np.ndarray, labels: np.ndarray, px_um: float, image_name: str = "") -> Table:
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

        Returns
        -------
        Table
            The particle table of :mod:`katimage.table`, plus ``feret_max_um,
            feret_min_um, circularity, solidity, bbox_w_px, bbox_h_px, bg_grey, fg_grey,
            fg_local``.
        """
        from katimage._validate import positive

        px_um = positive("px_um", px_um, fix="give the pixel size [um/px]")
        H, W = labels.shape
        slices = ndimage.find_objects(labels)
        ids = np.array([i + 1 for i, s in enumerate(slices) if s is not None], dtype=np.int64)
        n = ids.size
        cols = {k: np.zeros(n) for k in (
            "cy", "cx", "count", "zsum", "znum", "bg", "fg", "fmax", "fmin", "hull", "perim", "bw", "bh")}
        fg_ok = np.zeros(n, bool)
        bg_ok = np.zeros(n, bool)
        edge = np.zeros(n, bool)
        reach = int(np.ceil(self.margin_px + self.bg_width_px)) + 1
        m, bw_px, depth = self.margin_px, self.margin_px + self.bg_width_px, self.core_depth_px
        for j, lab in enumerate(ids):
            sy, sx = slices[lab - 1]
            y0, y1, x0, x1 = max(sy.start - reach, 0), min(sy.stop + reach, H), max(sx.start - reach, 0), min(sx.stop + reach, W)
            L = labels[y0:y1, x0:x1]
            own = L == lab
            own_u8 = own.view(np.uint8)
            grey = image[y0:y1, x0:x1]
            d_own = cv2.distanceTransform(1 - own_u8, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            bgpix = L == 0
            other = ~bgpix & ~own
            if other.any():
                d_other = cv2.distanceTransform((~other).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
                zone = own | (bgpix & (d_own <= m) & (d_own <= d_other))
                ann = bgpix & (d_own > m) & (d_own <= bw_px) & (d_other > m)
            else:
                zone = own | (bgpix & (d_own <= m))
                ann = bgpix & (d_own > m) & (d_own <= bw_px)
            # the window reaches past the particle except at the image border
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
            cols["bh"][j] = sy.stop - sy.start
            cols["bw"][j] = sx.stop - sx.start
            edge[j] = sy.start == 0 or sx.start == 0 or sy.stop == H or sx.stop == W
            if self.shape:
                (cols["fmax"][j], cols["fmin"][j], cols["hull"][j], cols["perim"][j]) = _shape(own_u8[sy.start - y0 : sy.stop - y0, sx.start - x0 : sx.stop - x0].copy())
        return self._table(cols, ids, fg_ok, bg_ok, edge, px_um, image_name, H, W)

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

    def apply(self, image: np.ndarray, labels: np.ndarray, px_um: float, image_name: str = "") -> Table:
        """The :class:`Measure` table with ``d_um``/``px_per_d``/``resolved`` from the contour ECD."""
        table = super().apply(image, labels, px_um, image_name)
        n = len(table)
        d_px = np.asarray(table["d_count_um"], dtype=np.float64) / px_um
        ok = np.zeros(n, bool)
        slices = ndimage.find_objects(labels)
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
