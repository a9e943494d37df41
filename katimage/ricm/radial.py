"""From a radial function on a fine grid to pixels, exactly like the data.

A contact image is radially symmetric about a sub-pixel centre. Both the renderer and
the forward model of the fit evaluate the intensity on a fine uniform radial grid
``r_j = j dr`` and average it over each pixel by supersampling (``s x s`` sub-samples,
linear interpolation in r). The fit additionally applies a Gaussian PSF as a radial
(Hankel-type) operator and averages pixels into radial bins; all of these are linear
maps precomputed once per contact, so a model evaluation is one matrix product.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import sparse
from scipy.special import i0e

__all__ = ["sub_offsets", "n_sub_for", "pixel_average", "binned_pixel_operator", "gaussian_blur_operator"]


def n_sub_for(px_um: float, sub_um: float, n_min: int = 3, n_max: int = 64) -> int:
    """Sub-samples per pixel side so that the sub-sample pitch is at most ``sub_um``."""
    return int(min(n_max, max(n_min, math.ceil(px_um / sub_um))))


def sub_offsets(n_sub: int) -> np.ndarray:
    """Sub-sample offsets in a pixel [px], midpoints of ``n_sub`` equal cells in [-0.5, 0.5]."""
    return (np.arange(n_sub) + 0.5) / n_sub - 0.5


def _sub_distances_um(dy_px, dx_px, px_um, n_sub):
    off = sub_offsets(n_sub)
    yy = (np.asarray(dy_px, dtype=np.float64)[:, None, None] + off[None, :, None]) * px_um
    xx = (np.asarray(dx_px, dtype=np.float64)[:, None, None] + off[None, None, :]) * px_um
    return np.sqrt(yy * yy + xx * xx).reshape(len(yy), -1)


def pixel_average(f, dr_um: float, dy_px, dx_px, px_um: float, n_sub: int) -> np.ndarray:
    """Average of a radial function over each pixel.

    Parameters
    ----------
    f : (n_r,) ndarray
        Values on the grid ``r_j = j dr_um``; must reach beyond the farthest sub-sample.
    dr_um : float
        Grid step [um].
    dy_px, dx_px : (n_pix,) ndarray
        Pixel-centre offsets from the contact centre [px].
    px_um : float
        Pixel size [um/px].
    n_sub : int
        Sub-samples per pixel side.

    Returns
    -------
    (n_pix,) ndarray
    """
    r = _sub_distances_um(dy_px, dx_px, px_um, n_sub)
    grid = np.arange(len(f)) * dr_um
    return np.interp(r, grid, f).mean(axis=1)


def binned_pixel_operator(dy_px, dx_px, bin_index, n_bins: int, px_um: float, dr_um: float, n_r: int, n_sub: int,
                          *, sparse_out: bool = False):
    """Operator (n_bins, n_r): fine radial grid -> pixel averages -> bin means.

    ``(op @ f)[b]`` is the mean over the pixels of bin ``b`` of the pixel-averaged radial
    function ``f`` (linear interpolation on ``r_j = j dr_um``), i.e. exactly what the
    radial profile of the data measures. Pixels with ``bin_index < 0`` are ignored.

    Parameters
    ----------
    dy_px, dx_px : (n_pix,) ndarray
        Pixel-centre offsets from the contact centre [px].
    bin_index : (n_pix,) int ndarray
        Bin of each pixel (< 0: ignored).
    n_bins : int
    px_um, dr_um : float
        Pixel size and fine grid step [um].
    n_r : int
        Fine grid length.
    n_sub : int
        Sub-samples per pixel side.
    sparse_out : bool
        Return a ``scipy.sparse`` CSR matrix (each row touches only the grid points its
        pixels reach) instead of a dense ndarray.

    Returns
    -------
    (n_bins, n_r) ndarray or scipy.sparse.csr_matrix
    """
    bin_index = np.asarray(bin_index)
    keep = bin_index >= 0
    r = _sub_distances_um(np.asarray(dy_px)[keep], np.asarray(dx_px)[keep], px_um, n_sub) / dr_um
    j = np.minimum(np.floor(r).astype(np.int64), n_r - 2)
    t = r - j
    b = np.broadcast_to(bin_index[keep][:, None], r.shape).astype(np.int64)
    flat = b * n_r
    idx = np.concatenate([(flat + j).ravel(), (flat + j + 1).ravel()])
    w = np.bincount(idx, weights=np.concatenate([(1 - t).ravel(), t.ravel()]), minlength=n_bins * n_r)
    if sparse_out:
        nz = np.flatnonzero(w)
        op = sparse.csr_matrix((w[nz], (nz // n_r, nz % n_r)), shape=(n_bins, n_r))
        tot = np.asarray(op.sum(axis=1)).ravel()
        return (sparse.diags(1.0 / np.where(tot > 0, tot, 1.0)) @ op).tocsr()
    op = w.reshape(n_bins, n_r)
    tot = op.sum(axis=1, keepdims=True)
    return op / np.where(tot > 0, tot, 1.0)


def gaussian_blur_operator(n_r: int, dr_um: float, sigma_um: float, cache: bool = True):
    """Sparse (n_r, n_r) operator of a 2-D Gaussian blur acting on a radial function.

    ``(f * G)(r) = int f(r') (r'/s^2) exp(-(r - r')^2 / (2 s^2)) i0e(r r'/s^2) dr'``
    (exact for a radially symmetric f), truncated at 6 sigma and row-normalised.
    Returns the identity for ``sigma_um == 0``.

    Notes
    -----
    The kernel entries do not depend on ``n_r``: the unnormalised kernel is computed once
    for a grid at least as long (cached per ``dr_um, sigma_um``) and cut to ``n_r``; the
    row normalisation after the cut makes the result identical to a fresh computation.
    ``cache=False`` (a sigma used once, e.g. off the PSF nodes of the estimate) computes it
    without touching the caches.
    """
    if sigma_um <= 0:
        return sparse.identity(n_r, format="csr")
    if not cache:
        return _blur_operator.__wrapped__(int(n_r), float(dr_um), float(sigma_um), _blur_kernel.__wrapped__)
    return _blur_operator(int(n_r), float(dr_um), float(sigma_um))


@functools.lru_cache(maxsize=16)
def _blur_operator(n_r: int, dr_um: float, sigma_um: float, kernel=None):
    """Row-normalised cut of the cached kernel (cached too: contacts of one image share n_r)."""
    if kernel is not None:  # uncached use: just the band the grid needs
        K = kernel(int(n_r), float(dr_um), float(sigma_um))
    else:
        n_big = 1 << max(int(n_r) - 1, 1).bit_length()
        K = _blur_kernel(n_big, float(dr_um), float(sigma_um))[:n_r, :n_r]
    s = np.asarray(K.sum(axis=1)).ravel()
    return (sparse.diags(1.0 / s) @ K).tocsr()


@functools.lru_cache(maxsize=16)
def _blur_kernel(n_r: int, dr_um: float, sigma_um: float):
    """Unnormalised blur kernel of :func:`gaussian_blur_operator` (CSR, read-only use)."""
    band = int(math.ceil(6 * sigma_um / dr_um))
    r = np.arange(n_r) * dr_um
    s2 = sigma_um * sigma_um
    off = np.arange(-band, band + 1)
    i = np.repeat(np.arange(n_r), len(off))
    j = i + np.tile(off, n_r)
    ok = (j >= 0) & (j < n_r)
    i, j = i[ok], j[ok]
    ri, rp = r[i], r[j]
    x = ri * rp / s2
    # i0e(x) by its asymptotic series where x > 25 (relative error < 1e-6; a third of the cost)
    big = x > 25.0
    b = np.empty_like(x)
    b[~big] = i0e(x[~big])
    xb = x[big]
    q = 1.0 / (8.0 * xb)
    b[big] = (1.0 + q * (1.0 + 4.5 * q * (1.0 + 25.0 / 3.0 * q))) / np.sqrt(2 * np.pi * xb)
    v = (rp / s2) * np.exp(-((ri - rp) ** 2) / (2 * s2)) * b
    # entries are in row order with sorted columns: CSR directly (no COO sort)
    indptr = np.concatenate(([0], np.cumsum(np.bincount(i, minlength=n_r))))
    return sparse.csr_matrix((v, j, indptr), shape=(n_r, n_r))
