"""Built-in filter stages: gaussian, median, background (flat-field) correction, flatfield (automatic).

Filters keep the dtype of the image: integer images are computed in float32 and
rounded back (as ImageJ does for 8/16-bit images), which keeps the memory of a
4096 x 4096 8-bit field at one byte a pixel through the chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from katimage.registry import param, register
from katimage.segment.stages import FilterStage

__all__ = ["Gaussian", "Median", "Background", "FlatField", "fit_background"]


def _back_to_dtype(out: np.ndarray, like: np.ndarray) -> np.ndarray:
    if np.issubdtype(like.dtype, np.integer):
        info = np.iinfo(like.dtype)
        return np.clip(np.rint(out), info.min, info.max).astype(like.dtype)
    return out.astype(like.dtype if like.dtype.kind == "f" else np.float32, copy=False)


def _as_cv(image: np.ndarray) -> np.ndarray:
    """uint8 / uint16 / float32 views cv2 accepts (other types via float32)."""
    if image.dtype in (np.uint8, np.uint16, np.float32):
        return image
    return image.astype(np.float32)


@register
@dataclass(frozen=True)
class Gaussian(FilterStage):
    """Gaussian smoothing (noise suppression before thresholding)."""

    name = "gaussian"
    sigma_px: float = param(1.0, unit="px", min=0.0, max=100.0, help="standard deviation of the Gaussian")

    def apply(self, image: np.ndarray, px_um: float) -> np.ndarray:
        """Smoothed image, kernel truncated at 4 sigma, borders reflected (same dtype).

        Examples
        --------
        >>> import numpy as np
        >>> Gaussian(sigma_px=1.0).apply(np.zeros((5, 5), np.uint8), 1.0).dtype
        dtype('uint8')
        """
        if self.sigma_px == 0:
            return image
        half = int(np.ceil(4 * self.sigma_px))
        src = _as_cv(image)
        out = cv2.GaussianBlur(src, (2 * half + 1, 2 * half + 1), self.sigma_px, borderType=cv2.BORDER_REFLECT)
        return out if out.dtype == image.dtype else _back_to_dtype(out, image)


@register
@dataclass(frozen=True)
class Median(FilterStage):
    """Median filter over a square window (salt-and-pepper noise)."""

    name = "median"
    size_px: int = param(3, unit="px", min=1, max=255, help="window side (odd)")

    def validate(self) -> None:
        if self.size_px % 2 == 0:
            from katimage.errors import ConfigError

            raise ConfigError(f"stage 'median': size_px = {self.size_px} must be odd (e.g. {self.size_px + 1})")

    def apply(self, image: np.ndarray, px_um: float) -> np.ndarray:
        """Median-filtered image (same dtype)."""
        if self.size_px == 1:
            return image
        if image.dtype == np.uint8 or (self.size_px <= 5 and image.dtype in (np.uint16, np.float32)):
            return cv2.medianBlur(image, self.size_px)
        from scipy import ndimage

        return ndimage.median_filter(image, size=self.size_px, mode="reflect")


@register
@dataclass(frozen=True)
class Background(FilterStage):
    """Flat-field correction: divide (or subtract) a smooth background estimate.

    The background is a grey-level morphological estimate of the illumination: the
    image opened (bright particles) or closed (dark particles) by a disk larger than the
    particles, then Gaussian-smoothed. ``auto`` takes the particle polarity from the
    image median (a background covers most of the field).
    """

    name = "background"
    radius_px: float = param(50.0, unit="px", min=1.0, help="larger than the biggest particle radius")
    polarity: str = param("auto", choices=("auto", "bright", "dark"), help="particle polarity")
    mode: str = param("divide", choices=("divide", "subtract"), help="flat-field division or subtraction")

    def apply(self, image: np.ndarray, px_um: float) -> np.ndarray:
        """Image with uniform background, rescaled to the original background level."""
        src = _as_cv(image).astype(np.float32)
        polarity = self.polarity
        if polarity == "auto":
            polarity = "bright" if np.median(src) < src.mean() else "dark"
        # a downsampled morphological estimate: illumination is smooth, particles are not
        scale = max(1, int(self.radius_px // 8))
        small = cv2.resize(src, (max(1, src.shape[1] // scale), max(1, src.shape[0] // scale)), interpolation=cv2.INTER_AREA)
        r = max(1, int(round(self.radius_px / scale)))
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        op = cv2.MORPH_OPEN if polarity == "bright" else cv2.MORPH_CLOSE
        bg = cv2.morphologyEx(small, op, k, borderType=cv2.BORDER_REFLECT)
        bg = cv2.GaussianBlur(bg, (0, 0), max(1.0, r / 2))
        bg = cv2.resize(bg, (src.shape[1], src.shape[0]), interpolation=cv2.INTER_LINEAR)
        level = float(np.median(bg))
        if self.mode == "divide":
            out = src / np.maximum(bg, 1e-6 * max(abs(level), 1.0)) * level
        else:
            out = src - bg + level
        return _back_to_dtype(out, image)


def _poly_terms(y: np.ndarray, x: np.ndarray, order: int) -> np.ndarray:
    """(K, T) monomials y^i x^j, i + j <= order, of coordinates scaled to [-1, 1]."""
    return np.stack([y**i * x**j for i in range(order + 1) for j in range(order + 1 - i)], axis=1)


def fit_background(image: np.ndarray, background: np.ndarray, order: int = 2, *, max_samples: int = 20_000) -> tuple[np.ndarray, float]:
    """Robust polynomial surface through the background pixels.

    Parameters
    ----------
    image : (M, N) ndarray
    background : (M, N) bool ndarray
        Pixels known to be background (particles grown by a margin excluded).
    order : int, optional
        Total degree of the polynomial (2: gradient and vignetting).
    max_samples : int, optional
        The fit uses a regular subsample of at most this many background pixels.

    Returns
    -------
    surface : (M, N) float32 ndarray
        The fitted background.
    resid_sd : float
        Robust sd of the residuals (noise and what the surface cannot follow).

    Notes
    -----
    Least squares, then twice again on the samples within 3 robust sd of the surface
    (:func:`katimage.segment.noise.robust_stats`): halos, dust and missed particles do
    not pull the surface.
    """
    from katimage.segment.noise import robust_stats

    H, W = image.shape
    step = max(1, int(np.ceil(np.sqrt(max(1, np.count_nonzero(background)) / max_samples))))
    ys, xs = np.nonzero(background[::step, ::step])
    ys, xs = ys * step, xs * step
    v = np.asarray(image)[ys, xs].astype(np.float64)
    sy, sx = 2.0 / max(H - 1, 1), 2.0 / max(W - 1, 1)
    A = _poly_terms(ys * sy - 1.0, xs * sx - 1.0, order)
    keep = np.ones(v.size, bool)
    coef = np.zeros(A.shape[1])
    sd = float("nan")
    for _ in range(3):
        if np.count_nonzero(keep) < A.shape[1] * 4:
            break
        coef = np.linalg.lstsq(A[keep], v[keep], rcond=None)[0]
        r = v - A @ coef
        _, sd = robust_stats(r[keep])
        if not np.isfinite(sd) or sd == 0:
            break
        keep = np.abs(r) <= 3.0 * sd
    # evaluate on a coarse grid and interpolate (the surface is smooth)
    gh, gw = min(H, 128), min(W, 128)
    gy, gx = np.meshgrid(np.linspace(-1.0, 1.0, gh), np.linspace(-1.0, 1.0, gw), indexing="ij")
    coarse = (_poly_terms(gy.ravel(), gx.ravel(), order) @ coef).reshape(gh, gw).astype(np.float32)
    surface = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_LINEAR) if (gh, gw) != (H, W) else coarse
    return surface, float(sd)


@register
@dataclass(frozen=True)
class FlatField(FilterStage):
    """Detect an uneven background (gradient, vignetting) and correct it; a no-op on a flat one.

    Notes
    -----
    1. A first split (Gaussian sigma 1, Otsu) and the polarity of
       :func:`katimage.segment.polarity.decide_polarity` (or ``polarity``) give the
       particles; grown by ``margin_px`` they are left out, the rest is background.
    2. :func:`fit_background` fits a polynomial surface of degree ``order`` through the
       background pixels (robust; particles of any size leave it alone, unlike an
       opening, whose disc must be larger than the largest particle).
    3. The relief (max - min of the surface) is compared with the pixel noise
       (:func:`katimage.segment.noise.pixel_noise_sd`) and with the particle contrast: the
       image is corrected only when the relief exceeds ``2 x`` the noise sd **and**
       ``min_relief`` x the contrast; otherwise it is returned unchanged.
    4. The split is redone on the corrected image and the surface fitted again (a strong
       gradient moves the first split).
    5. Correction: a bright background is illumination (transmitted light, multiplicative):
       the image is divided by the surface; a dark background (below a quarter of the 99th
       percentile: SEM, fluorescence, dark field) is an offset: the surface is subtracted.
       Either way the result is brought back to the mean background level.

    The image is only used for the mask: the measure stage integrates the unfiltered
    image with local levels.
    """

    name = "flatfield"
    #: its correction depends on the whole frame (a polynomial over the image): a tiled mosaic
    #: cannot run it tile by tile (:func:`katimage.mosaic.tile_invariant`)
    image_global = True
    order: int = param(2, min=1, max=4, help="degree of the background polynomial (2: gradient + vignetting)")
    min_relief: float = param(0.05, min=0.0, max=1.0, help="correct only when the relief exceeds this share of the particle contrast")
    margin_px: int = param(3, unit="px", min=0, max=100, help="particles grown by this before the background is taken")
    polarity: str = param("auto", choices=("auto", "bright", "dark"), help="particle polarity (auto: from the image)")

    def apply(self, image: np.ndarray, px_um: float) -> np.ndarray:
        """The corrected image (same dtype), or ``image`` itself when the background is flat."""
        return self.apply_with_info(image, px_um)[0]

    def apply_with_info(self, image: np.ndarray, px_um: float) -> tuple[np.ndarray, dict]:
        """:meth:`apply` and ``{"background_relief", "background_corrected", "background_mode"}``."""
        from katimage.segment.noise import pixel_noise_sd
        from katimage.segment.polarity import decide_polarity

        from katimage.plugins.stages.thresholds import _otsu_level, histogram256

        src = _as_cv(image).astype(np.float32)
        info: dict = {"background_relief": 0.0, "background_corrected": False}
        if min(src.shape) < 16 or np.ptp(src) == 0:
            return image, info
        noise = pixel_noise_sd(src)
        cur, polarity = src, self.polarity
        surface = None
        for it in range(2):
            smooth = cv2.GaussianBlur(cur, (0, 0), 1.0, borderType=cv2.BORDER_REFLECT)
            split = _otsu_level(*histogram256(smooth))
            if polarity == "auto":
                polarity = decide_polarity(src, split, smooth=smooth)[0]
            part = smooth > split if polarity == "bright" else smooth <= split
            if self.margin_px:
                k = 2 * self.margin_px + 1
                part = cv2.dilate(part.view(np.uint8), np.ones((k, k), np.uint8)).view(bool)
            if np.count_nonzero(~part) < 0.05 * part.size:
                break
            fit, _ = fit_background(src, ~part, self.order)
            level_bg = float(np.median(fit))
            relief = float(fit.max() - fit.min())
            contrast = abs(float(np.median(smooth[part])) - level_bg) if part.any() else 0.0
            info["background_relief"] = relief
            if relief <= 2.0 * noise or relief <= self.min_relief * contrast:
                break
            surface = fit
            p99 = float(np.percentile(src[::4, ::4], 99))
            divide = polarity == "dark" or level_bg >= 0.25 * p99
            if divide and fit.min() > 0:
                cur = src * (level_bg / fit)
                info["background_mode"] = "divide"
            else:
                cur = src - fit + level_bg
                info["background_mode"] = "subtract"
        if surface is None:
            return image, info
        info["background_corrected"] = True
        return _back_to_dtype(cur, image), info
