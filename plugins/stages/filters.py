"""Built-in filter stages: gaussian, median, background (flat-field) correction.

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

__all__ = ["Gaussian", "Median", "Background"]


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
