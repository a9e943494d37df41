"""Sub-pixel contact centre and radial intensity profiles (exact distances, fine bins).

Pixel coordinates are array indices: pixel ``(i, j)`` has its centre at ``(i, j)`` and
covers ``[i - 0.5, i + 0.5] x [j - 0.5, j + 0.5]``. Tables report micrometres with the
ImageJ convention ``y_um = (i + 0.5) px_um``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from katimage._validate import positive
from katimage.errors import InputError

__all__ = ["RadialProfile", "radial_symmetry_centre", "refine_centre", "radial_bins", "sector_index", "radial_profile"]


def radial_symmetry_centre(image, mask=None, centre0=None, n_iter: int = 3, r_max_px: float | None = None):
    """Centre of a radially symmetric pattern: the point nearest to all gradient lines.

    Every pixel's intensity gradient of a radially symmetric pattern points along the
    line through the centre; the centre is the weighted least-squares intersection of
    these lines (weights |grad|^2 / (distance + 1), iterated), as in Parthasarathy's
    radial-symmetry method.

    Parameters
    ----------
    image : (M, N) ndarray
    mask : (M, N) bool ndarray, optional
        Valid pixels (False = saturated or a neighbour's).
    centre0 : (2,) tuple, optional
        Start (row, col) [px]; default the image centre.
    n_iter : int
        Re-weighting iterations.
    r_max_px : float, optional
        Ignore pixels farther than this from the current estimate.

    Returns
    -------
    (float, float)
        Centre (row, col) [px], sub-pixel.

    References
    ----------
    .. [1] R. Parthasarathy, "Rapid, accurate particle tracking by calculation of radial
       symmetry centers", Nature Methods 9 (2012) 724-726.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2 or min(img.shape) < 3:
        raise InputError(f"radial_symmetry_centre needs a 2-D image of at least 3 x 3 px, got shape {img.shape}")
    gy, gx = np.gradient(img)
    ok = np.ones(img.shape, bool)
    if mask is not None:  # a central difference is valid when both neighbours are
        m = np.asarray(mask, bool)
        ok = m.copy()
        ok[1:-1, :] &= m[:-2, :] & m[2:, :]
        ok[:, 1:-1] &= m[:, :-2] & m[:, 2:]
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(np.float64)
    g2 = gy * gy + gx * gx
    c = np.array(centre0 if centre0 is not None else ((img.shape[0] - 1) / 2, (img.shape[1] - 1) / 2), float)
    for _ in range(max(1, n_iter)):
        d = np.hypot(yy - c[0], xx - c[1])
        sel = ok & (g2 > 0)
        if r_max_px is not None:
            sel &= d <= r_max_px
        if sel.sum() < 3:
            return float(c[0]), float(c[1])
        gn = np.sqrt(g2[sel])
        ny, nx = -gx[sel] / gn, gy[sel] / gn  # unit normal of each gradient line
        w = g2[sel] / (d[sel] + 1.0)
        py, px = yy[sel], xx[sel]
        a11, a12, a22 = (w * ny * ny).sum(), (w * ny * nx).sum(), (w * nx * nx).sum()
        dot = ny * py + nx * px
        b1, b2 = (w * ny * dot).sum(), (w * nx * dot).sum()
        det = a11 * a22 - a12 * a12
        if not det > 1e-12 * (a11 + a22) ** 2:
            return float(c[0]), float(c[1])
        c = np.array([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det])
    return float(c[0]), float(c[1])


def _profile_misfit(img_v, yy, xx, centre, px_um, bin_um, n_bins):
    """Residual sum of squares of the pixels about their best piecewise-linear radial profile."""
    r = np.hypot(yy - centre[0], xx - centre[1]) * px_um / bin_um
    j = np.minimum(r.astype(np.int64), n_bins - 1)
    t = np.clip(r - j, 0.0, 1.0)
    w0, w1 = 1.0 - t, t
    n = n_bins + 1
    d = np.bincount(j, w0 * w0, n) + np.bincount(j + 1, w1 * w1, n) + 1e-9
    off = np.bincount(j, w0 * w1, n)[:-1]
    b = np.bincount(j, w0 * img_v, n) + np.bincount(j + 1, w1 * img_v, n)
    from scipy.linalg import solveh_banded

    ab = np.zeros((2, n))
    ab[0, 1:] = off
    ab[1] = d
    S = solveh_banded(ab, b)
    return float((img_v * img_v).sum() - b @ S)


def refine_centre(image, centre_px, px_um: float, r_max_um: float, mask=None, bin_um: float | None = None,
                  max_shift_px: float = 3.0):
    """Sub-pixel centre that makes the pattern most radially symmetric.

    Minimises, over the centre, the residual sum of squares of the pixels about their own
    best piecewise-linear radial profile (knots every ``bin_um``): at the true centre the
    pixels at one radius agree; off it the rings smear. Model-free (no optics, no a0), and
    smooth in the centre (linear interpolation between the knots).

    Parameters
    ----------
    image : (M, N) ndarray
    centre_px : (float, float)
        Start (row, col) [px].
    px_um, r_max_um : float
        Pixel size and radius of the disc used [um].
    mask : (M, N) bool ndarray, optional
    bin_um : float, optional
        Knot spacing; default half a pixel, at least 0.05 um.
    max_shift_px : float
        Largest move accepted; beyond it the start is returned.

    Returns
    -------
    (float, float)
    """
    from scipy.optimize import minimize

    img = np.asarray(image, dtype=np.float64)
    bin_um = max(px_um / 2, 0.05) if bin_um is None else bin_um
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]].astype(np.float64)
    c0 = np.asarray(centre_px, float)
    r_lim = (r_max_um / px_um - max_shift_px)
    sel = np.hypot(yy - c0[0], xx - c0[1]) <= max(min(r_lim, 0.6 * r_max_um / px_um), 2.0)
    if mask is not None:
        sel &= np.asarray(mask, bool)
    if sel.sum() < 20:
        return float(c0[0]), float(c0[1])
    v, py, px = img[sel], yy[sel], xx[sel]
    v = v - v.mean()
    n_bins = int(np.ceil((r_max_um + max_shift_px * px_um) / bin_um)) + 2
    step = 0.3
    res = minimize(lambda c: _profile_misfit(v, py, px, c, px_um, bin_um, n_bins), c0, method="Nelder-Mead",
                   options={"initial_simplex": [c0, c0 + [step, 0], c0 + [0, step]], "xatol": 0.02, "fatol": 1e-12,
                            "maxiter": 120})
    c = res.x
    if not np.all(np.isfinite(c)) or np.hypot(*(c - c0)) > max_shift_px:
        return float(c0[0]), float(c0[1])
    return float(c[0]), float(c[1])


def sector_index(dy_px, dx_px, n_sectors: int) -> np.ndarray:
    """Angular sector 0..n_sectors-1 of each offset (sector 0 starts at +x, counter-clockwise on screen)."""
    ang = np.mod(np.arctan2(-np.asarray(dy_px, float), np.asarray(dx_px, float)), 2 * np.pi)
    return np.minimum((ang / (2 * np.pi) * n_sectors).astype(np.int64), n_sectors - 1)


def radial_bins(dy_px, dx_px, px_um: float, bin_um: float, r_max_um: float):
    """Bin index of each pixel by its exact centre distance (-1 beyond ``r_max_um``).

    Returns
    -------
    index : ndarray of int, shape of ``dy_px``
    n_bins : int
    """
    r = np.hypot(np.asarray(dy_px, float), np.asarray(dx_px, float)) * px_um
    n_bins = int(np.ceil(r_max_um / bin_um))
    idx = np.floor(r / bin_um).astype(np.int64)
    return np.where(idx < n_bins, idx, -1), n_bins


@dataclass(frozen=True)
class RadialProfile:
    """Radial intensity profile about a contact centre.

    Attributes
    ----------
    r_um : (n,) ndarray
        Mean exact distance of the pixels of each non-empty bin [um].
    mean, sem, std : (n,) ndarray
        Mean intensity, its standard error (0 for single-pixel bins) and the scatter.
    count : (n,) ndarray of int
        Pixels per bin.
    bin_um : float
        Bin width [um].
    """

    r_um: np.ndarray
    mean: np.ndarray
    sem: np.ndarray
    std: np.ndarray
    count: np.ndarray
    bin_um: float

    def __len__(self) -> int:
        return len(self.r_um)


def radial_profile(
    image,
    centre_yx_px,
    px_um: float,
    r_max_um: float,
    *,
    bin_um: float | None = None,
    mask=None,
    n_sectors: int = 1,
    sector: int | None = None,
) -> RadialProfile:
    """Radial profile of ``image`` about a sub-pixel centre.

    Parameters
    ----------
    image : (M, N) ndarray
    centre_yx_px : (float, float)
        Centre (row, col) [px].
    px_um : float
        Pixel size [um/px].
    r_max_um : float
        Outer radius [um].
    bin_um : float, optional
        Bin width [um]; default a quarter pixel.
    mask : (M, N) bool ndarray, optional
        Valid pixels.
    n_sectors, sector : int, optional
        Restrict to one of ``n_sectors`` equal angular sectors (anisotropy).

    Returns
    -------
    RadialProfile
        Non-empty bins only.
    """
    img = np.asarray(image, dtype=np.float64)
    px_um = positive("px_um", px_um)
    positive("r_max_um", r_max_um)
    bin_um = px_um / 4 if bin_um is None else positive("bin_um", bin_um)
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    dy, dx = yy - centre_yx_px[0], xx - centre_yx_px[1]
    idx, n_bins = radial_bins(dy, dx, px_um, bin_um, r_max_um)
    sel = idx >= 0
    if mask is not None:
        sel &= np.asarray(mask, bool)
    if sector is not None:
        sel &= sector_index(dy, dx, n_sectors) == sector
    i = idx[sel]
    v = img[sel]
    r = np.hypot(dy[sel], dx[sel]) * px_um
    n = np.bincount(i, minlength=n_bins)
    s1 = np.bincount(i, v, minlength=n_bins)
    s2 = np.bincount(i, v * v, minlength=n_bins)
    sr = np.bincount(i, r, minlength=n_bins)
    keep = n > 0
    n, s1, s2, sr = n[keep], s1[keep], s2[keep], sr[keep]
    mean = s1 / n
    var = np.maximum(s2 / n - mean * mean, 0.0) * n / np.maximum(n - 1, 1)
    std = np.sqrt(np.where(n > 1, var, 0.0))
    return RadialProfile(sr / n, mean, std / np.sqrt(n), std, n, float(bin_um))
