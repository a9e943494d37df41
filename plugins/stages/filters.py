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


def _poly_surface(coef: np.ndarray, ys: np.ndarray, xs: np.ndarray, order: int) -> np.ndarray:
    """(len(ys), len(xs)) float32 polynomial of :func:`_poly_terms` at every (y, x) of a grid, exactly.

    ``sum_i y^i (sum_j c_ij x^j)``: a polynomial in y whose coefficients are rows of x
    polynomials, by Horner's rule in float32; no coarse grid, no interpolation, no
    (M, N, T) temporary.
    """
    X = np.zeros((order + 1, xs.size))
    k = 0
    for i in range(order + 1):
        for j in range(order + 1 - i):
            X[i] += coef[k] * xs**j
            k += 1
    X = X.astype(np.float32)
    # Horner in y over rows of x polynomials (broadcast products: no threaded BLAS call)
    y = ys.astype(np.float32)[:, None]
    out = np.empty((ys.size, xs.size), np.float32)
    out[...] = X[order]
    for i in range(order - 1, -1, -1):
        out *= y
        out += X[i]
    return out


def _unit(n_px: int, full_px: int, step: float = 1.0, offset: float = 0.0) -> np.ndarray:
    """Pixel centres ``offset + step * k`` (k < n_px) of an axis of ``full_px`` pixels, scaled to [-1, 1]."""
    return (offset + step * np.arange(n_px)) * (2.0 / max(full_px - 1, 1)) - 1.0


def fit_background(image: np.ndarray, background: np.ndarray, order: int = 2, *, max_samples: int = 20_000,
                   scale: int = 1, full_shape: tuple[int, int] | None = None) -> tuple[np.ndarray, float, np.ndarray]:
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
    scale : int, optional
        ``image`` is a block-mean copy of a larger image (``scale`` x ``scale`` blocks): its
        pixel ``k`` is centred on pixel ``scale * k + (scale - 1) / 2`` of the full image.
    full_shape : (H, W), optional
        Shape of the full image (``image.shape`` when ``scale`` is 1).

    Returns
    -------
    surface : (M, N) float32 ndarray
        The fitted background at the pixels of ``image``.
    resid_sd : float
        Robust sd of the residuals (noise and what the surface cannot follow).
    coef : ndarray
        The polynomial's coefficients (:func:`_poly_terms` order; coordinates of the full
        image scaled to [-1, 1]), for :func:`_poly_surface`.

    Notes
    -----
    Least squares, then twice again on the samples within 3 robust sd of the surface
    (:func:`katimage.segment.noise.robust_stats`): halos, dust and missed particles do
    not pull the surface.
    """
    from katimage.segment.noise import robust_stats

    M, N = image.shape
    H, W = full_shape if full_shape is not None else (M, N)
    off = (scale - 1) / 2.0
    step = max(1, int(np.ceil(np.sqrt(max(1, np.count_nonzero(background)) / max_samples))))
    ys, xs = np.nonzero(background[::step, ::step])
    ys, xs = ys * step, xs * step
    v = np.asarray(image)[ys, xs].astype(np.float64)
    n_terms = (order + 1) * (order + 2) // 2
    A = _poly_terms((off + scale * ys) * (2.0 / max(H - 1, 1)) - 1.0, (off + scale * xs) * (2.0 / max(W - 1, 1)) - 1.0,
                    order) if ys.size else np.zeros((0, n_terms))
    keep = np.ones(v.size, bool)
    coef = np.zeros(n_terms)
    sd = float("nan")
    for _ in range(3):
        if np.count_nonzero(keep) < n_terms * 4:
            break
        Ak = A[keep]
        # normal equations (coordinates in [-1, 1], at most 15 terms: well conditioned); einsum
        # and a 15 x 15 solve stay out of the threaded BLAS, which stalls on a loaded machine
        coef = np.linalg.solve(np.einsum("ki,kj->ij", Ak, Ak), np.einsum("ki,k->i", Ak, v[keep]))
        r = v - A @ coef
        _, sd = robust_stats(r[keep])
        if not np.isfinite(sd) or sd == 0:
            break
        keep = np.abs(r) <= 3.0 * sd
    surface = _poly_surface(coef, _unit(M, H, scale, off), _unit(N, W, scale, off), order)
    return surface, float(sd), coef


#: the flat-field estimate works on a block-mean copy of at most this many pixels
_FLAT_MAX_PX = 2_000_000
#: rows per strip of the full-resolution correction (bounds the float32 temporaries)
_STRIP_ROWS = 512


@register
@dataclass(frozen=True)
class FlatField(FilterStage):
    """Detect an uneven background (gradient, vignetting) and correct it; a no-op on a flat one.

    Notes
    -----
    The estimate runs on a block-mean copy of the image (``f x f`` blocks, ``f`` the
    smallest integer that leaves at most 2 MP: 3 for a 4096 x 4096 field, 2 for 2048 x
    2048): the illumination is smooth, and the block means keep the particles apart from
    the background while costing a ninth of the pixels. Only the pixel noise (step 3) and
    the correction (step 5) use the full image.

    1. A first split (Gaussian sigma 1, Otsu) and the polarity of
       :func:`katimage.segment.polarity.decide_polarity` (or ``polarity``) give the
       particles; grown by ``margin_px`` (``margin_px / f`` + 1 block) they are left out,
       the rest is background.
    2. :func:`fit_background` fits a polynomial surface of degree ``order`` through the
       background pixels (robust; particles of any size leave it alone, unlike an
       opening, whose disc must be larger than the largest particle).
    3. The relief (max - min of the surface) is compared with the pixel noise
       (:func:`katimage.segment.noise.pixel_noise_sd`) and with the particle contrast: the
       image is corrected only when the relief exceeds ``2 x`` the noise sd **and**
       ``min_relief`` x the contrast; otherwise it is returned unchanged.
    4. The particles are taken again from the residuals: the pixels of the start's
       particles that stand more than 3 residual sd beyond the surface (grown as in
       step 1), and the surface is fitted again, twice, unless most of them stand out
       already (then the start found particles). Two starts are tried: the split of step
       1, and no particles at all (a robust fit through every pixel). On a field with a
       gradient the split cuts along the gradient (on a field without particles, half of
       the frame) and the surface fitted on the other half is extrapolated; on a dense
       field the fit through every pixel runs through the particles. The start whose
       surface holds more pixels within 3 pixel-noise sd of it, less the pixels more than
       3 sd beyond it on the background's side (a surface through the particles leaves
       the background there), is kept. A field without particles thus ends with its
       whole frame as background.
    5. Correction: a bright background is illumination (transmitted light, multiplicative):
       the image is divided by the surface; a dark background (below a quarter of the 99th
       percentile: SEM, fluorescence, dark field) is an offset: the surface is subtracted.
       Either way the result is brought back to the median background level. The surface
       is evaluated exactly at every pixel, strip by strip.

    The image is only used for the mask: the measure stage integrates the unfiltered
    image with local levels.
    """

    name = "flatfield"
    #: its correction depends on the whole frame (a polynomial over the image): a tiled mosaic
    #: cannot run it tile by tile (:func:`katimage.mosaic.tile_invariant`)
    image_global = True
    order: int = param(3, min=1, max=4, help="degree of the background polynomial (3: a gradient times a vignetting)")
    min_relief: float = param(0.05, min=0.0, max=1.0, help="correct only when the relief exceeds this share of the particle contrast")
    margin_px: int = param(3, unit="px", min=0, max=100, help="particles grown by this before the background is taken")
    polarity: str = param("auto", choices=("auto", "bright", "dark"), help="particle polarity (auto: from the image)")

    def apply(self, image: np.ndarray, px_um: float) -> np.ndarray:
        """The corrected image (same dtype), or ``image`` itself when the background is flat."""
        return self.apply_with_info(image, px_um)[0]

    def _grow(self, part: np.ndarray, f: int) -> np.ndarray:
        m = int(np.ceil(self.margin_px / f)) + (1 if f > 1 and self.margin_px else 0)
        if not m:
            return part
        k = 2 * m + 1
        return cv2.dilate(part.view(np.uint8), np.ones((k, k), np.uint8)).view(bool)

    def _converge(self, small, smooth, cand, part, sign, f, full_shape):
        """(surface, resid sd, coef, particles) from a start: fit, then the particles again from the residuals."""
        if np.count_nonzero(~part) < 0.05 * part.size:
            return None
        fit, sd, coef = fit_background(small, ~part, self.order, scale=f, full_shape=full_shape)
        for _ in range(2):
            if not np.isfinite(sd) or sd <= 0:
                break
            beyond = cand & (sign * (smooth - fit) > 3.0 * sd)
            if np.count_nonzero(beyond) > 0.5 * np.count_nonzero(cand):
                break  # most of the start's particles stand out of the surface: they are particles
            cand, part = beyond, self._grow(beyond, f)
            if np.count_nonzero(~part) < 0.05 * part.size:
                break
            fit, sd, coef = fit_background(small, ~part, self.order, scale=f, full_shape=full_shape)
        return fit, sd, coef, part

    def apply_with_info(self, image: np.ndarray, px_um: float) -> tuple[np.ndarray, dict]:
        """:meth:`apply` and ``{"background_relief", "background_corrected", "background_mode", "noise_sd"}``.

        ``noise_sd`` is the pixel noise of ``image`` (:func:`~katimage.segment.noise.pixel_noise_sd`).
        """
        from katimage.segment.noise import pixel_noise_sd
        from katimage.segment.polarity import decide_polarity

        from katimage.plugins.stages.thresholds import _otsu_level, histogram256

        img = _as_cv(np.asarray(image))
        info: dict = {"background_relief": 0.0, "background_corrected": False}
        if min(img.shape) < 16:
            return image, info
        lo, hi = cv2.minMaxLoc(img)[:2]
        if hi == lo:
            return image, info
        noise = pixel_noise_sd(img)
        info["noise_sd"] = noise
        H, W = img.shape
        f = int(np.ceil(np.sqrt(img.size / _FLAT_MAX_PX))) if img.size > _FLAT_MAX_PX else 1
        if f > 1:
            small = cv2.resize(img[: (H // f) * f, : (W // f) * f], (W // f, H // f), interpolation=cv2.INTER_AREA)
            small = small.astype(np.float32, copy=False)
        else:
            small = img.astype(np.float32)
        smooth = cv2.GaussianBlur(small, (0, 0), 1.0, borderType=cv2.BORDER_REFLECT)
        split = _otsu_level(*histogram256(smooth))
        polarity = self.polarity
        if polarity == "auto":
            polarity = decide_polarity(small, split, smooth=smooth)[0]
        sign = 1.0 if polarity == "bright" else -1.0
        split_part = smooth > split if sign > 0 else smooth <= split
        # two starts (notes, step 4): the split's particles, and no particles (a field with few)
        noise_s = pixel_noise_sd(small)
        best = None
        for cand, part in ((split_part, self._grow(split_part, f)), (np.ones_like(split_part), np.zeros_like(split_part))):
            got = self._converge(small, smooth, cand, part, sign, f, (H, W))
            if got is None:
                continue
            # pixels on the surface count for it, pixels beyond it on the background's side against
            # it (a surface through the particles leaves the background below it)
            r = sign * (small - got[0])
            score = np.count_nonzero(np.abs(r) <= 3.0 * noise_s) - np.count_nonzero(r < -3.0 * noise_s)
            if best is None or score > best[0]:
                best = (score, *got)
        if best is None:
            return image, info
        _, fit, sd, coef, part = best
        level_bg = float(np.median(fit))
        relief = float(fit.max() - fit.min())
        contrast = abs(float(np.median(smooth[part])) - level_bg) if part.any() else 0.0
        info["background_relief"] = relief
        if relief <= 2.0 * noise or relief <= self.min_relief * contrast:
            return image, info
        p99 = float(np.percentile(small, 99))
        divide = (polarity == "dark" or level_bg >= 0.25 * p99) and fit.min() > 0
        if divide:  # one mode for the whole frame: the full-resolution surface stays positive to its edges
            yc = np.r_[np.arange(0, H, 8), H - 1] * (2.0 / max(H - 1, 1)) - 1.0
            xc = np.r_[np.arange(0, W, 8), W - 1] * (2.0 / max(W - 1, 1)) - 1.0
            divide = bool(_poly_surface(coef, yc, xc, self.order).min() > 0)
        info["background_mode"] = "divide" if divide else "subtract"
        out = np.empty(img.shape, image.dtype if np.issubdtype(image.dtype, np.integer) or image.dtype.kind == "f"
                       else np.float32)
        xs = _unit(W, W)
        for r0 in range(0, H, _STRIP_ROWS):
            r1 = min(H, r0 + _STRIP_ROWS)
            surf = _poly_surface(coef, _unit(r1 - r0, H, 1.0, r0), xs, self.order)
            band = img[r0:r1].astype(np.float32)
            if divide:
                np.multiply(band, level_bg / surf, out=band)
            else:
                np.subtract(band, surf - level_bg, out=band)
            out[r0:r1] = _back_to_dtype(band, image)
        info["background_corrected"] = True
        return out, info
