"""Regions of interest: the part of a micrograph that is measured.

Two sources:

- an explicit ``roi``: a crop rectangle ``(y0, x0, y1, x1)`` in pixels (rows ``y0 <= y <
  y1``, columns ``x0 <= x < x1``; CLI ``--roi y0,x0,y1,x1``, kat.toml ``[pipeline] roi``),
  or a mask image (a file of the image's shape, non-zero = measured; cropped to the
  bounding box of the mask and the pixels outside it filled with the median of the
  pixels inside, the objects that reach outside the mask flagged as edge particles);
- a burnt-in **data bar** found by :func:`find_data_bar` (when no explicit roi is given):
  the uniform band with text and a scale bar that SEM software writes over the bottom
  or the top of the image. The rows from the band to that edge are left out and the
  result carries a ``data_bar`` warning that says how many rows were excluded.

How a data bar is recognised (:func:`find_data_bar`): a bar is filled with one exact
grey level (usually 0 or 255), which a micrograph with pixel noise never has over a
large area. Pixels whose 5 x 5 neighbourhood is exactly constant ("flat") are found;
rows whose flat share is at least :data:`BAR_ROW_FLAT` = 10 % form runs (measured on the
nine sem_sio2 images: at most 0.4 % in the micrograph rows, at least 25 % in the bar
rows, text and scale bar included); the run is widened by the 2 rows the 5 x 5 window
loses at each side; its flat pixels must hold one connected fill of one grey level at
least half the image wide (saturated particles are flat too, but as islands). A run within
:data:`BAR_EDGE_SHARE` = 30 % of the image height from the top or bottom edge, at most
25 % of the height tall and at least 8 rows tall, is a bar. Noise-free drawings (ISO
TR 19672 discs, binary masks) are flat everywhere: a flat share above 10 % over more
than half of the rows means "no noise anywhere", and no bar is reported.

The particle table of a cropped image keeps coordinates of the full image (``y_um``,
``x_um`` shifted by the crop origin); ``image_h_px`` and ``image_w_px`` are the size of
the measured region, so imaged areas and Miles-Lantuejoul weights refer to it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from katimage.errors import ConfigError, ImageReadError
from katimage.verdict import Finding

__all__ = ["Roi", "parse_roi", "find_data_bar", "find_scale_bars", "resolve_roi", "run_pipeline"]

BAR_ROW_FLAT = 0.1
BAR_EDGE_SHARE = 0.3
BAR_MAX_SHARE = 0.25
BAR_MIN_ROWS = 8


@dataclass(frozen=True)
class Roi:
    """A measured region: rectangle ``(y0, x0, y1, x1)`` [px] and an optional mask within it."""

    y0: int
    x0: int
    y1: int
    x1: int
    mask: np.ndarray | None = None  # (y1 - y0, x1 - x0) bool, or None (whole rectangle)
    source: str = "roi"

    @property
    def slices(self) -> tuple[slice, slice]:
        return slice(self.y0, self.y1), slice(self.x0, self.x1)


def parse_roi(value, *, where: str = "roi") -> tuple[int, int, int, int] | str:
    """A rectangle from ``"y0,x0,y1,x1"`` or a 4-list, or the path of a mask image (str).

    Raises
    ------
    ConfigError
        Not four integers with ``y0 < y1`` and ``x0 < x1``, or negative values.
    """
    if isinstance(value, str):
        parts = [p.strip() for p in value.split(",")]
        if len(parts) != 4:
            return value  # a mask file
        value = parts
    try:
        vals = [int(float(v)) for v in value]
    except (TypeError, ValueError):
        raise ConfigError(f"{where} = {value!r}: give y0,x0,y1,x1 in pixels (e.g. 0,0,420,712) or a mask image file") from None
    if len(vals) != 4 or min(vals) < 0 or vals[0] >= vals[2] or vals[1] >= vals[3]:
        raise ConfigError(f"{where} = {value!r}: need y0,x0,y1,x1 with 0 <= y0 < y1 and 0 <= x0 < x1 (pixels)")
    return tuple(vals)


def _flat(image: np.ndarray) -> np.ndarray:
    import cv2

    img = np.asarray(image)
    if img.dtype.kind == "f":
        img = img.astype(np.float32)
    elif img.dtype not in (np.uint8, np.uint16, np.int16):
        img = img.astype(np.float32)
    k = np.ones((5, 5), np.uint8)
    out = np.empty(img.shape, bool)
    H = img.shape[0]
    for r0 in range(0, H, 512):  # row strips with a 2-row halo: the same values, bounded temporaries
        r1 = min(r0 + 512, H)
        a, b = max(r0 - 2, 0), min(r1 + 2, H)
        np.equal(cv2.dilate(img[a:b], k)[r0 - a:r1 - a], cv2.erode(img[a:b], k)[r0 - a:r1 - a], out=out[r0:r1])
    return out


def find_data_bar(image: np.ndarray) -> tuple[str, int, int] | None:
    """A burnt-in data bar near the top or bottom edge: ``(side, r0, r1)`` or None.

    Parameters
    ----------
    image : (M, N) ndarray

    Returns
    -------
    tuple or None
        ``side`` "bottom" or "top" and the rows ``r0 <= r < r1`` of the bar itself.
    """
    img = np.asarray(image)
    if img.ndim != 2 or min(img.shape) < 32:
        return None
    h = img.shape[0]
    flat = _flat(img)
    row_flat = flat.mean(axis=1) >= BAR_ROW_FLAT
    if row_flat.mean() > 0.5:  # noise-free drawing: flat everywhere, not a bar
        return None
    # runs of flat rows
    padded = np.concatenate([[False], row_flat, [False]])
    d = np.diff(padded.astype(np.int8))
    starts, stops = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    best = None
    for r0, r1 in zip(starts, stops):
        r0, r1 = max(int(r0) - 2, 0), min(int(r1) + 2, h)  # the 5 x 5 window's half-width
        n = r1 - r0
        if n < BAR_MIN_ROWS or n > BAR_MAX_SHARE * h:
            continue
        if h - r1 <= BAR_EDGE_SHARE * h and r0 >= h / 2:
            cand = ("bottom", int(r0), int(r1))
        elif r0 <= BAR_EDGE_SHARE * h and r1 <= h / 2:
            cand = ("top", int(r0), int(r1))
        else:
            continue
        if not _one_fill(flat[cand[1]:cand[2]], img[cand[1]:cand[2]]):
            continue
        if best is None or (cand[2] - cand[1]) > (best[2] - best[1]):
            best = cand
    return best


def _one_fill(flat: np.ndarray, band: np.ndarray) -> bool:
    """True when the flat pixels of a band are one connected fill of one grey level, half the width wide.

    A bar's fill surrounds its text; saturated particles or dust are flat too, but as
    separate islands (and they never span half the image width as one piece).
    """
    import cv2

    n, lab, stats, _ = cv2.connectedComponentsWithStats(flat.astype(np.uint8), connectivity=8)
    if n <= 1:
        return False
    i = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    if stats[i, cv2.CC_STAT_WIDTH] < 0.5 * flat.shape[1]:
        return False
    vals = band[lab == i]
    return bool(np.mean(vals == vals[0]) > 0.99)


def find_scale_bars(image: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Burnt-in scale bars: long thin flat (exactly uniform) strips -> ``[(y0, x0, y1, x1), ...]``.

    A strip of flat pixels (5 x 5 neighbourhood constant, as in :func:`find_data_bar`)
    longer than 20 % of the image side along it and at least 10 times longer than thick.
    Noise-free drawings (flat over more than half of the image) give none. In raster order
    of the boxes' corners.
    """
    import cv2

    img = np.asarray(image)
    if img.ndim != 2 or min(img.shape) < 32:
        return []
    flat = _flat(img)
    if 2 * np.count_nonzero(flat) > flat.size:
        return []
    # the 8-connected flat pieces' boxes: their outer contours (no label image)
    contours, hier = cv2.findContours(flat.view(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    del flat
    rects = sorted((cv2.boundingRect(c) for c, hh in zip(contours, hier[0] if contours else ()) if hh[3] == -1),
                   key=lambda r: (r[1], r[0]))
    out = []
    h, w = img.shape
    for x0, y0, bw, bh in rects:
        long_, thick = max(bw, bh), min(bw, bh) + 4  # the 5 x 5 window loses 2 px per side
        side = w if bw >= bh else h
        if long_ >= 0.2 * side and long_ >= 10 * thick:
            out.append((y0 - 2, x0 - 2, y0 + bh + 2, x0 + bw + 2))
    return out


def _read_mask(path: str, shape: tuple[int, int]) -> np.ndarray:
    from katimage.imageio import read_micrographs

    try:
        m = read_micrographs(path, px_um=1.0)[0].data
    except Exception as exc:  # noqa: BLE001 - reported as one line
        raise ImageReadError(f"roi mask {path}: {exc}") from None
    if m.shape != shape:
        raise ConfigError(f"roi mask {path} has shape {m.shape}, the image {shape}; draw the mask on this image")
    m = m != 0
    if not m.any():
        raise ConfigError(f"roi mask {path} is empty (no non-zero pixel); mark the measured region with non-zero pixels")
    return m


def resolve_roi(image: np.ndarray, roi=None, *, detect_bar: bool = True, name: str = "") -> tuple[Roi | None, list[Finding]]:
    """The region to measure and the findings that say why.

    Parameters
    ----------
    image : (M, N) ndarray
    roi : tuple, str or None
        Rectangle ``(y0, x0, y1, x1)`` [px], ``"y0,x0,y1,x1"``, or a mask image path.
    detect_bar : bool
        Without an explicit roi, leave out a data bar found by :func:`find_data_bar`.
    name : str
        Image name for messages.

    Returns
    -------
    roi : Roi or None
        None: the whole image.
    findings : list of Finding
    """
    h, w = np.asarray(image).shape[:2]
    where = f"{name}: roi" if name else "roi"
    if roi is not None:
        spec = parse_roi(roi, where=where) if not isinstance(roi, Roi) else roi
        if isinstance(spec, Roi):
            return spec, []
        if isinstance(spec, str):
            m = _read_mask(spec, (h, w))
            ys, xs = np.nonzero(m)
            y0, y1, x0, x1 = int(ys.min()), int(ys.max()) + 1, int(xs.min()), int(xs.max()) + 1
            return Roi(y0, x0, y1, x1, m[y0:y1, x0:x1], source=f"mask {spec}"), []
        y0, x0, y1, x1 = spec
        if y1 > h or x1 > w:
            raise ConfigError(f"{where} = {y0},{x0},{y1},{x1} reaches outside the {h} x {w} px image; "
                              f"give y1 <= {h} and x1 <= {w}")
        return Roi(y0, x0, y1, x1, source="roi"), []
    if not detect_bar:
        return None, []
    bar = find_data_bar(image)
    if bar is None:
        return None, []
    side, r0, r1 = bar
    region = Roi(0, 0, r0, w, source="data bar") if side == "bottom" else Roi(r1, 0, h, w, source="data bar")
    excluded = h - (region.y1 - region.y0)
    return region, [Finding(
        "warning", "data_bar",
        f"a burnt-in data bar (rows {r0}-{r1 - 1}, {side}) was found; {excluded} rows from it to the {side} edge "
        "are left out of the measurement",
        "check the overlay; give --roi y0,x0,y1,x1 (or [roi] rect in kat.toml) to set the measured region yourself")]


def _shift(table, roi: Roi, px_um: float, labels: np.ndarray):
    if not len(table):
        return table
    t = table.with_column("y_um", np.asarray(table["y_um"]) + roi.y0 * px_um)
    t = t.with_column("x_um", np.asarray(t["x_um"]) + roi.x0 * px_um)
    if roi.mask is not None:
        # objects reaching outside the mask are cut by it: edge particles (not counted)
        from scipy import ndimage as ndi

        outside = ~roi.mask
        ids = np.asarray(t["label"], dtype=np.int64)
        hit = ndi.maximum(outside, labels=labels, index=ids).astype(bool) if len(ids) else np.zeros(0, bool)
        grown = ndi.binary_dilation(outside)
        hit |= ndi.maximum(grown, labels=labels, index=ids).astype(bool) if len(ids) else hit
        edge = np.asarray(t["edge"], bool) | hit
        t = t.with_column("edge", edge)
        if "ml_weight" in t:
            t = t.with_column("ml_weight", np.where(edge, 0.0, np.asarray(t["ml_weight"], float)))
    return t


def run_pipeline(pipeline, image: np.ndarray, px_um: float, *, name: str = "", roi=None, detect_bar: bool = True,
                 keep_intermediates: bool = True):
    """:meth:`Pipeline.run` on the region of interest of ``image`` (module notes).

    Returns
    -------
    SegmentationResult
        Of the measured region (``res.image`` is the crop; ``res.info["roi"]`` gives
        ``(y0, x0, y1, x1)`` in the full image and its source); the table's ``y_um`` and
        ``x_um`` are in full-image coordinates; ``res.findings`` starts with the roi
        findings (a data bar left out).
    """
    image = np.asarray(image)
    region, notes = resolve_roi(image, roi, detect_bar=detect_bar, name=name)
    if region is None:
        return pipeline.run(image, px_um, name=name, keep_intermediates=keep_intermediates)
    crop = image[region.slices]
    if region.mask is not None:
        crop = crop.copy()
        crop[~region.mask] = np.median(crop[region.mask]).astype(crop.dtype)
    res = pipeline.run(np.ascontiguousarray(crop), px_um, name=name, keep_intermediates=keep_intermediates)
    res.table = _shift(res.table, region, px_um, res.labels)
    if region.mask is not None and region.mask.mean() < 0.99:
        notes.append(Finding(
            "warning", "roi_mask_area",
            f"the roi mask covers {100 * region.mask.mean():.0f} % of its bounding box; the imaged area of the "
            "particle table (image_h_px x image_w_px) is the bounding box, so number densities are too low by that share",
            "use a rectangle roi when number densities matter (katimage dc)"))
    res.info["roi"] = {"y0": region.y0, "x0": region.x0, "y1": region.y1, "x1": region.x1, "source": region.source,
                       "area_px": int(region.mask.sum()) if region.mask is not None else
                       (region.y1 - region.y0) * (region.x1 - region.x0)}
    res.findings = [*notes, *res.findings]
    return res
