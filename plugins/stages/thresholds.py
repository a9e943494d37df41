"""Built-in threshold stages: otsu, li, triangle, isodata, ij_default, manual, local.

Every global method returns a level ``t`` and the foreground is ``I > t`` (bright
particles) or ``I <= t`` (dark particles), see
:class:`~katimage.segment.stages.ThresholdStage`.

Notes
-----
*Otsu, two rules.* On images with few occupied grey levels (``blobs.tif`` has 31:
8, 16, ..., 248) the between-class variance is flat between two occupied levels and
implementations differ in which partition they report:

- ``rule = "standard"`` (scikit-image ``threshold_otsu``, and ImageJ 1.53t as installed
  here): maximise the between-class variance over the cut between class 0 = ``[0, k]``
  and class 1 = ``(k, 255]``. blobs: foreground ``>= 128`` (skimage reports t = 120).
- ``rule = "imagej"``: the partition of the ImageJ build that produced the reference
  label image ``blobs_labels_imagej_otsu.tif``: take the *last* k of maximal variance
  (ImageJ's ``>=`` comparison, k* = 127 on blobs), and foreground ``I > k* + 1`` (ImageJ's
  ``lower = threshold + 1`` applied to a threshold that is already the first level of
  class 1), i.e. one grey level above the standard cut. On blobs the next occupied
  level is 136: foreground ``>= 136``. On a 256-level image the two rules differ by one
  grey level.

*Valley* (the default pipeline's rule, :class:`Valley`): the level sits in the histogram
valley between the background peak and the particles, and never within ``floor_sd``
background sd of the background level (the noise floor). Otsu's level maximises the
between-class variance, which puts it in the middle of a broad particle distribution: on
the AMPIS SEM powder images (dark substrate at grey 15 +- 4, particles 40 to 255 with
texture and shading) Otsu lands at 74 to 100 and cuts the dim sides and the texture of the
particles into fragments (20 to 31 % of the objects inside another object's hull at a
level of 75, against 2 to 6 % at 40; the valley lies at 35 to 45). On a near-empty field
Otsu splits the noise peak in two; the noise floor keeps the level out of the noise, so
a field without particles gives no particles.

*ImageJ "Default"* is ImageJ's IJ_IsoData: the histogram mode is clipped to 1.5 x the
second-highest count when it exceeds twice that count, the end bins 0 and 255 are
ignored, and the level is the first moving index i with ``i + 1 > (mean_below + mean_above)
/ 2``, rounded; foreground ``I > level`` (ImageJ's ``lower = level + 1`` for dark
backgrounds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import cv2

from katimage.errors import ConfigError
from katimage.registry import param, register
from katimage.segment.stages import ThresholdStage, polarity_param

__all__ = ["Otsu", "Li", "Triangle", "IsoData", "IJDefault", "Manual", "Local", "Valley", "histogram256", "valley_level"]


def histogram256(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """256-bin histogram as ImageJ builds it.

    Returns
    -------
    counts : (256,) ndarray of float64
    values : (256,) ndarray of float64
        Grey value of each bin: 0..255 for uint8; bin centres of 256 equal bins over
        [min, max] otherwise (ImageJ's 16-bit and float histogram).
    """
    image = np.asarray(image)
    if image.dtype == np.uint8 and image.ndim == 2 and image.shape[1] < 2**24:
        import cv2

        # calcHist counts in float32 (exact below 2^24): row blocks of < 2^24 pixels, summed in float64
        rows = max(1, (2**24 - 1) // max(image.shape[1], 1))
        counts = np.zeros(256)
        for r0 in range(0, image.shape[0], rows):
            block = np.ascontiguousarray(image[r0 : r0 + rows])
            counts += cv2.calcHist([block], [0], None, [256], [0, 256]).ravel()
        return counts, np.arange(256.0)
    if image.dtype == np.uint8:
        return np.bincount(image.ravel(), minlength=256).astype(np.float64), np.arange(256.0)
    lo, hi = float(np.min(image)), float(np.max(image))
    if hi <= lo:
        counts = np.zeros(256)
        counts[0] = image.size
        return counts, np.full(256, lo)
    counts, edges = np.histogram(image, bins=256, range=(lo, hi))
    return counts.astype(np.float64), 0.5 * (edges[:-1] + edges[1:])


def _between_class_variance(counts: np.ndarray) -> np.ndarray:
    """Otsu's criterion for the cut after bin k, k = 0..255 (0 where a class is empty)."""
    k = np.arange(counts.size, dtype=np.float64)
    n = counts.sum()
    n1 = np.cumsum(counts)
    s1 = np.cumsum(k * counts)
    denom = n1 * (n - n1)
    num = n1 / n * s1[-1] - s1
    out = np.zeros_like(denom)
    ok = denom > 0
    out[ok] = num[ok] ** 2 / denom[ok]
    return out


def _ij_isodata(counts: np.ndarray) -> int:
    """ImageJ's IJ_IsoData ("Default") level on a 256-bin histogram (bin index)."""
    data = counts.astype(np.float64).copy()
    mode = int(np.argmax(data))
    second = np.max(np.delete(data, mode)) if data.size > 1 else 0.0
    if data[mode] > 2 * second and second != 0:
        data[mode] = int(second * 1.5)
    data[0] = 0.0
    data[-1] = 0.0
    occupied = np.flatnonzero(data)
    if occupied.size == 0 or occupied[0] >= occupied[-1]:
        return data.size // 2
    lo, hi = int(occupied[0]), int(occupied[-1])
    idx = np.arange(data.size, dtype=np.float64)
    c_n = np.cumsum(data)
    c_s = np.cumsum(idx * data)
    result = 0.0
    for moving in range(lo, hi):  # at most 255 iterations over the histogram, not pixels
        n1, s1 = c_n[moving], c_s[moving]
        n2, s2 = c_n[hi] - n1, c_s[hi] - s1
        result = (s1 / n1 + s2 / n2) / 2.0 if n1 > 0 and n2 > 0 else float(moving)
        if not ((moving + 2) <= result and (moving + 1) < hi - 1):
            break
    return int(np.floor(result + 0.5))


@register
@dataclass(frozen=True)
class Otsu(ThresholdStage):
    """Otsu's global threshold (maximum between-class variance)."""

    name = "otsu"
    polarity: str = polarity_param()
    rule: str = param(
        "standard",
        choices=("standard", "imagej"),
        help="standard = scikit-image; imagej = the partition of ImageJ's 'Otsu' reference (one level up)",
    )

    def level(self, image: np.ndarray) -> float:
        """Threshold t (foreground ``I > t`` for bright particles)."""
        counts, values = histogram256(image)
        bcv = _between_class_variance(counts)
        best = np.flatnonzero(bcv >= bcv.max())
        if self.rule == "standard":  # first maximum, as skimage.filters.threshold_otsu
            return float(values[best[0]])
        return float(values[min(int(best[-1]) + 1, 255)])


def _skimage_method(fname: str):
    def level(self, image: np.ndarray) -> float:
        import skimage.filters as f

        return float(getattr(f, fname)(image))

    level.__doc__ = f"Threshold t from ``skimage.filters.{fname}``."
    return level


@register
@dataclass(frozen=True)
class Li(ThresholdStage):
    """Li's minimum cross-entropy threshold."""

    name = "li"
    polarity: str = polarity_param()
    level = _skimage_method("threshold_li")


@register
@dataclass(frozen=True)
class Triangle(ThresholdStage):
    """Triangle (Zack) threshold, for a dominant background peak."""

    name = "triangle"
    polarity: str = polarity_param()
    level = _skimage_method("threshold_triangle")


@register
@dataclass(frozen=True)
class IsoData(ThresholdStage):
    """Ridler-Calvard iterative intermediate means (scikit-image ``threshold_isodata``)."""

    name = "isodata"
    polarity: str = polarity_param()
    level = _skimage_method("threshold_isodata")


@register
@dataclass(frozen=True)
class IJDefault(ThresholdStage):
    """ImageJ's "Default" threshold (IJ_IsoData with mode clipping)."""

    name = "ij_default"
    polarity: str = polarity_param()

    def level(self, image: np.ndarray) -> float:
        counts, values = histogram256(image)
        return float(values[_ij_isodata(counts)])


@register
@dataclass(frozen=True)
class Manual(ThresholdStage):
    """A fixed grey level (foreground ``I > level_grey`` for bright particles)."""

    name = "manual"
    level_grey: float = param(help="grey level t; bright particles are I > t, dark ones I <= t")
    polarity: str = polarity_param()

    def level(self, image: np.ndarray) -> float:
        return self.level_grey


@register
@dataclass(frozen=True)
class Local(ThresholdStage):
    """Adaptive (local) threshold: Gaussian-weighted local mean minus an offset."""

    name = "local"
    block_px: int = param(51, unit="px", min=3, help="odd neighbourhood side, larger than the particles")
    offset_grey: float = param(0.0, help="subtracted from the local mean")
    polarity: str = polarity_param()

    def validate(self) -> None:
        if self.block_px % 2 == 0:
            raise ConfigError(f"stage 'local': block_px = {self.block_px} must be odd (e.g. {self.block_px + 1})")

    def level(self, image: np.ndarray) -> np.ndarray:
        """(M, N) float32 local threshold."""
        import cv2

        src = image.astype(np.float32)
        sigma = (self.block_px - 1) / 6.0  # as skimage.filters.threshold_local(method="gaussian")
        mean = cv2.GaussianBlur(src, (self.block_px, self.block_px), sigma, borderType=cv2.BORDER_REFLECT)
        mean -= np.float32(self.offset_grey)
        return mean


def _otsu_level(counts: np.ndarray, values: np.ndarray) -> float:
    bcv = _between_class_variance(counts)
    return float(values[np.flatnonzero(bcv >= bcv.max())[0]])


def valley_level(image: np.ndarray, polarity: str, *, floor_sd: float = 5.0, split: float | None = None) -> tuple[float, dict]:
    """The valley level of :class:`Valley` for a known polarity.

    Parameters
    ----------
    image : (M, N) ndarray
        The (filtered) grey image.
    polarity : {"bright", "dark"}
    floor_sd : float, optional
        Noise floor: the level stands at least ``floor_sd`` background sd from the
        background level.
    split : float, optional
        A first split of background and particles (Otsu's level if None).

    Returns
    -------
    level : float
        Bright particles are ``I > level``, dark ones ``I <= level``.
    info : dict
        ``background_mean``, ``background_sd`` (robust, from the background peak),
        ``threshold_floor`` (the noise floor), ``threshold_in_noise`` (True when no valley
        lies beyond the floor: the particles, if any, are within the noise).

    Notes
    -----
    1. The 256-bin histogram is oriented so that particles lie at high bins (reversed for
       dark particles) and smoothed (Gaussian, 1.5 bins).
    2. The background peak is the mode on the background side of ``split``; its sd is the
       robust sd (:func:`katimage.segment.noise.robust_stats`) of the background pixels on
       the far side of the mode, mirrored about it (the near side holds blurred particle
       rims and dim particles, the far side only noise and slow shading), or the median
       local sd (7 x 7) of those pixels when smaller: a background with structure of its
       own (deeper layers of spheres on ``sem_sio2``: spread 8-27 grey, local sd about 1)
       would otherwise push the floor past the particles.
    3. Floor = mode + ``floor_sd`` x sd. The level is the minimum over [floor, split]
       of the smoothed count times ``1 + 0.25 u^2`` (``u`` = distance from the middle of
       the interval in half-widths): a valley below the split (a narrow background peak
       and broad, textured particles, as on SEM powder) wins; where the count only falls
       toward the split (blurred sparse fields, where Otsu sits at the edges' mid-level)
       the level stays at the split. A split inside the noise gives the floor.
    """
    from scipy.ndimage import gaussian_filter1d

    from katimage.segment.noise import robust_stats

    counts, values = histogram256(image)
    if split is None:
        split = _otsu_level(counts, values)
    dark = polarity == "dark"
    c = counts[::-1] if dark else counts
    v = values[::-1] if dark else values
    sign = -1.0 if dark else 1.0
    hs = gaussian_filter1d(c.astype(np.float64), 1.5, mode="constant")
    bg_side = np.flatnonzero(sign * v <= sign * split)
    if bg_side.size == 0:
        bg_side = np.arange(1)
    mode_bin = int(bg_side[np.argmax(hs[bg_side])])
    mode = float(v[mode_bin])
    img = np.asarray(image)
    step = max(1, int(np.sqrt(img.size / 1_000_000)))
    sub = img[::step, ::step].ravel()
    if sub.dtype == np.uint8 and float(mode).is_integer():  # the mirrored values are whole, within int16:
        sub = sub.astype(np.int16)                          # robust_stats counts them (the same numbers)
        far = sub[sign * sub <= sign * mode]
        far = np.concatenate([far, (2 * int(mode) - far).astype(np.int16)])
    else:
        sub = sub.astype(np.float64)
        far = sub[sign * sub <= sign * mode]
        far = np.concatenate([far, 2 * mode - far])
    _, sd = robust_stats(far)
    if not np.isfinite(sd) or sd <= 0:
        sd = float(np.abs(np.diff(values[:2]))[0]) if values.size > 1 else 0.0
    # the floor is about noise: where the background has structure of its own (deeper
    # layers of spheres, a rough substrate) its spread is not noise; take the local sd
    # (7 x 7) of the far-side background pixels when it is smaller
    crop = img[: min(img.shape[0], 2048), : min(img.shape[1], 2048)]
    far_sd = _far_local_sd(crop, mode, sign > 0)
    if far_sd.size >= 100:
        sd = min(sd, float(np.median(far_sd)))
    floor = mode + sign * floor_sd * sd
    beyond = np.flatnonzero(sign * v > sign * floor)
    info = {"background_mean": mode, "background_sd": float(sd), "threshold_floor": float(floor),
            "threshold_floor_sd": float(floor_sd), "threshold_in_noise": False}
    if beyond.size == 0 or c[beyond].sum() == 0:
        return float(floor), info  # nothing beyond the noise: no particles
    lo = int(beyond[0])
    hi = int(np.flatnonzero(sign * v <= sign * split)[-1]) if np.any(sign * v <= sign * split) else lo
    if hi <= lo:  # the first split lies inside the noise: the floor decides
        info["threshold_in_noise"] = bool(sign * split < sign * floor and c[beyond].sum() > 0.01 * c.sum())
        return float(floor), info
    b = np.arange(lo, hi + 1)
    mid, half = 0.5 * (lo + hi), max(0.5 * (hi - lo), 1.0)
    cost = hs[b] * (1.0 + 0.25 * ((b - mid) / half) ** 2)
    k = int(b[np.argmin(cost)])
    level = float(v[k])
    if dark:  # particles are I <= level: the level is the last grey of the particle class
        level = float(v[k + 1]) if k + 1 < v.size else level
    return level, info


def _far_local_sd(crop: np.ndarray, mode: float, bright: bool, size_px: int = 7) -> np.ndarray:
    """Local sd (:func:`~katimage.segment.polarity.local_sd`) of the pixels of ``crop`` on the far side of ``mode``, in raster order.

    For 8- and 16-bit integer images in row strips with a halo of ``size_px // 2`` rows (the
    strips give the values of the whole crop there; for 32-bit integers a strip's values
    differ by up to 128 from the whole crop's): about 20 bytes a pixel of the crop less at the
    peak. Wider integers and float images in one piece.
    """
    from katimage.segment.polarity import local_sd

    def far(a):
        return a <= mode if bright else a >= mode

    if crop.dtype.kind not in "ui" or crop.dtype.itemsize > 2:
        return local_sd(crop, size_px)[far(crop)]
    h, half = crop.shape[0], size_px // 2
    out = []
    for r0 in range(0, h, 256):
        r1 = min(r0 + 256, h)
        a, b = max(r0 - half, 0), min(r1 + half, h)
        out.append(local_sd(crop[a:b], size_px)[r0 - a:r1 - a][far(crop[r0:r1])])
    return np.concatenate(out)


def _fill_particle_holes(fg: np.ndarray, image: np.ndarray, floor: float, polarity: str) -> None:
    """Fill the holes of ``fg`` whose pixels lie mostly beyond the noise floor (in place).

    A hole below the level but above the floor is particle material (a dim centre, a
    texture pit: SEM spheres are bright at the rim and dimmer at the centre); a hole at the
    background level is substrate, left for the label stage to judge by its neighbours.
    """
    from katimage.segment.geometry import fill_holes

    holes = fill_holes(fg) & ~fg
    if not holes.any():
        return
    nh, hl = cv2.connectedComponents(holes.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    at = np.flatnonzero(holes)  # the hole pixels only (no image-sized temporaries)
    del holes
    g = np.take(image, at)
    beyond = (g > floor) if polarity == "bright" else (g < floor)
    sel = np.take(hl, at)
    del hl
    share = np.bincount(sel, weights=beyond, minlength=nh) / np.maximum(np.bincount(sel, minlength=nh), 1)
    ok = share >= 0.5
    ok[0] = False
    np.put(fg, at, ok[sel])  # fg is False in the holes


@register
@dataclass(frozen=True)
class Valley(ThresholdStage):
    """Histogram valley above the noise floor, with polarity from evidence (module notes).

    ``level_grey`` fixes the level (the batch learns it on the before fields, which hold
    plenty of particles, and applies it to every field taken with the same optics); the
    noise floor is still measured and a given level inside it is reported.
    """

    name = "valley"
    polarity: str = polarity_param()
    floor_sd: float = param(5.0, min=0.0, max=100.0, help="the level stands at least this many background sd from the background (noise floor)")
    level_grey: float = param(
        None, allow_none=True,
        help="a level learned on other fields with the same optics (the batch's shared threshold); unset = per image",
    )

    def _polarity(self, image: np.ndarray, raw: np.ndarray | None) -> tuple[str, float, dict]:
        if self.polarity != "auto":
            return self.polarity, 1.0, {"polarity_confidence": 1.0, "polarity_source": "given"}
        from katimage.segment.polarity import decide_polarity

        split = _otsu_level(*histogram256(image))
        pol, conf, ev = decide_polarity(image if raw is None else raw, split, smooth=image)
        return pol, conf, {"polarity_confidence": conf, "polarity_source": "evidence", "polarity_evidence": ev}

    def level(self, image: np.ndarray) -> float:
        return self.segment(image)[0]

    def classify(self, image: np.ndarray, level, *, raw: np.ndarray | None = None) -> tuple[np.ndarray, str, dict]:
        pol, _, info = self._polarity(image, raw)
        fg = image > level
        if pol == "dark":
            np.logical_not(fg, out=fg)
        return fg, pol, info

    def segment(self, image: np.ndarray, *, raw: np.ndarray | None = None):
        """``(level, mask, polarity, info)``: polarity first, then the level for it."""
        pol, _, info = self._polarity(image, raw)
        level, linfo = valley_level(image, pol, floor_sd=self.floor_sd)
        info.update(linfo)
        info["threshold_source"] = "image"
        if self.level_grey is not None:
            level = float(self.level_grey)
            info["threshold_source"] = "given"
            info["threshold_in_noise"] = bool(np.sign(level - linfo["threshold_floor"]) != (1.0 if pol == "bright" else -1.0))
        fg = image > level
        if pol == "dark":
            np.logical_not(fg, out=fg)
        if not np.ptp(image) > 0:  # a uniform field holds no particles
            fg[...] = False
        else:
            _fill_particle_holes(fg, image, linfo["threshold_floor"], pol)
        return level, fg, pol, info
