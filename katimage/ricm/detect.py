"""Detection of RICM contacts in a field: normalisation, saturation, candidate centres.

Candidates come from gradient voting: every strong-gradient pixel of a ring pattern
votes along its gradient line (both directions, up to the window radius); concentric
fringes make the votes pile up at the common centre. Peaks of the smoothed vote map
are non-maximum suppressed and refined to sub-pixel centres by the radial-symmetry
method (:func:`katimage.ricm.profile.radial_symmetry_centre`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from katimage._validate import positive
from katimage.errors import InputError
from katimage.ricm.profile import radial_symmetry_centre

__all__ = ["Candidate", "flat_field", "saturation_mask", "detect_contacts"]


@dataclass(frozen=True)
class Candidate:
    """A candidate contact centre (row, col) [px] with its vote score (relative to the best)."""

    y_px: float
    x_px: float
    score: float


def flat_field(image, scale_px: float) -> np.ndarray:
    """Smooth background of ``image`` (median of a coarse grid, interpolated back).

    Parameters
    ----------
    image : (M, N) ndarray
    scale_px : float
        Size of the structures to ignore (a contact window diameter) [px].

    Returns
    -------
    (M, N) ndarray
        Background, > 0 where the image is > 0.
    """
    img = np.asarray(image, dtype=np.float64)
    f = max(1, int(scale_px // 4))
    H, W = img.shape
    hc, wc = -(-H // f), -(-W // f)
    pad = np.pad(img, ((0, hc * f - H), (0, wc * f - W)), mode="edge")
    coarse = np.median(pad.reshape(hc, f, wc, f).transpose(0, 2, 1, 3).reshape(hc, wc, -1), axis=2)
    coarse = ndimage.median_filter(coarse, size=9, mode="nearest")
    zoom = ndimage.zoom(coarse, f, order=1, mode="nearest")[:H, :W]
    return zoom


def saturation_mask(image, level: float | None = None) -> np.ndarray:
    """Valid (unsaturated) pixels.

    Parameters
    ----------
    image : (M, N) ndarray
    level : float, optional
        Saturation level; default: the image maximum if more than 0.05 % of the pixels
        (and at least 5) share it (a clipped sensor), else nothing is saturated.

    Returns
    -------
    (M, N) bool ndarray
        True where the pixel is usable.
    """
    img = np.asarray(image)
    if level is None:
        top = img.max()
        n = int((img == top).sum())
        if n < max(5, 5e-4 * img.size):
            return np.ones(img.shape, bool)
        level = top
    return img < level


def detect_contacts(image, px_um: float, *, window_um: float, mask=None, min_separation_um: float | None = None,
                    threshold_rel: float = 0.3, max_contacts: int | None = None) -> list[Candidate]:
    """Candidate contact centres of a field.

    Parameters
    ----------
    image : (M, N) ndarray
    px_um : float
        Pixel size [um/px].
    window_um : float
        Radius of a contact's fringe pattern [um] (voting range).
    mask : (M, N) bool ndarray, optional
        Valid pixels.
    min_separation_um : float, optional
        Non-maximum suppression distance; default half the window.
    threshold_rel : float
        Keep vote peaks above this fraction of the best one.
    max_contacts : int, optional

    Returns
    -------
    list of Candidate
        Best first.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise InputError(f"detect_contacts needs a 2-D image, got shape {img.shape}")
    px_um = positive("px_um", px_um)
    positive("window_um", window_um)
    valid = np.ones(img.shape, bool) if mask is None else np.asarray(mask, bool)
    # work at about 0.25 um/px at most (voting cost), on the flat-field normalised image
    f = max(1, int(round(0.25 / px_um)))
    bg = flat_field(np.where(valid, img, np.median(img[valid]) if valid.any() else 0.0), 2 * window_um / px_um)
    norm = np.where(valid, img / np.where(bg > 0, bg, 1.0), 1.0)
    if f > 1:
        H, W = (s // f * f for s in norm.shape)
        norm = norm[:H, :W].reshape(H // f, f, W // f, f).mean(axis=(1, 3))
        valid = valid[:H, :W].reshape(H // f, f, W // f, f).all(axis=(1, 3))
    wpx = px_um * f
    sigma = max(1.0, 0.15 / wpx)
    gy = ndimage.gaussian_filter(norm, sigma, order=(1, 0))
    gx = ndimage.gaussian_filter(norm, sigma, order=(0, 1))
    g = np.hypot(gy, gx) * ndimage.binary_erosion(valid, iterations=2)
    thr = np.quantile(g, 0.9)
    iy, ix = np.nonzero(g > thr)
    if len(iy) == 0:
        return []
    if len(iy) > 40000:
        keep = np.argsort(g[iy, ix])[-40000:]
        iy, ix = iy[keep], ix[keep]
    w = g[iy, ix]
    uy, ux = gy[iy, ix] / w, gx[iy, ix] / w
    steps = np.arange(-window_um / wpx, window_um / wpx + 0.5, 0.5)
    vy = np.rint(iy[:, None] + uy[:, None] * steps).astype(np.int64)
    vx = np.rint(ix[:, None] + ux[:, None] * steps).astype(np.int64)
    inside = (vy >= 0) & (vy < norm.shape[0]) & (vx >= 0) & (vx < norm.shape[1])
    acc = np.bincount((vy * norm.shape[1] + vx)[inside], np.broadcast_to(w[:, None], vy.shape)[inside],
                      minlength=norm.size).reshape(norm.shape)
    acc = ndimage.gaussian_filter(acc, 1.5)
    from skimage.feature import peak_local_max

    sep_um = 0.5 * window_um if min_separation_um is None else min_separation_um
    peaks = peak_local_max(acc, min_distance=max(1, int(sep_um / wpx)), threshold_rel=threshold_rel,
                           exclude_border=False, num_peaks=max_contacts if max_contacts else np.inf)
    if len(peaks) == 0:
        return []
    best = acc[peaks[0][0], peaks[0][1]]
    out = []
    r_fit = 0.6 * window_um / px_um
    for py, pxx in peaks:
        c = ((py + 0.5) * f - 0.5, (pxx + 0.5) * f - 0.5)
        for _ in range(2):  # re-centre the window on the refined centre
            y0, x0 = max(0, int(c[0] - r_fit)), max(0, int(c[1] - r_fit))
            y1, x1 = min(img.shape[0], int(c[0] + r_fit) + 2), min(img.shape[1], int(c[1] + r_fit) + 2)
            sub = img[y0:y1, x0:x1]
            if min(sub.shape) < 5:
                break
            m = None if mask is None else np.asarray(mask, bool)[y0:y1, x0:x1]
            cy, cx = radial_symmetry_centre(ndimage.gaussian_filter(sub, max(0.5, 0.05 / px_um)), m,
                                            centre0=(c[0] - y0, c[1] - x0), r_max_px=r_fit)
            c = (cy + y0, cx + x0)
        if math.isfinite(c[0]) and math.isfinite(c[1]):
            out.append(Candidate(float(c[0]), float(c[1]), float(acc[py, pxx] / best)))
    return out
