"""From a radial function on a fine grid to pixels, exactly like the data.

A contact image is radially symmetric about a sub-pixel centre. Both the renderer and
the forward model of the fit evaluate the intensity on a fine uniform radial grid
``r_j = j dr`` and average it over each pixel by supersampling (``s x s`` sub-samples,
linear interpolation in r). The fit additionally applies a Gaussian PSF as a radial
(Hankel-type) operator and averages pixels into radial bins; all of these are linear
maps precomputed once per contact, so a model evaluation is one matrix product.
"""

from __future__ import annotations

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


def binned_pixel_operator(dy_px, dx_px, bin_index, n_bins: int, px_um: float, dr_um: float, n_r: int, n_sub: int):
    """Dense (n_bins, n_r) operator: fine radial grid -> pixel averages -> bin means.

    ``(op @ f)[b]`` is the mean over the pixels of bin ``b`` of the pixel-averaged radial
    function ``f`` (linear interpolation on ``r_j = j dr_um``), i.e. exactly what the
    radial profile of the data measures. Pixels with ``bin_index < 0`` are ignored.
    """
    bin_index = np.asarray(bin_index)
    keep = bin_index >= 0
    r = _sub_distances_um(np.asarray(dy_px)[keep], np.asarray(dx_px)[keep], px_um, n_sub) / dr_um
    j = np.minimum(np.floor(r).astype(np.int64), n_r - 2)
    t = r - j
    b = np.broadcast_to(bin_index[keep][:, None], r.shape)
    flat = b.astype(np.int64) * n_r
    w = np.bincount((flat + j).ravel(), weights=(1 - t).ravel(), minlength=n_bins * n_r)
    w += np.bincount((flat + j + 1).ravel(), weights=t.ravel(), minlength=n_bins * n_r)
    op = w.reshape(n_bins, n_r)
    tot = op.sum(axis=1, keepdims=True)
    return op / np.where(tot > 0, tot, 1.0)


def gaussian_blur_operator(n_r: int, dr_um: float, sigma_um: float):
    """Sparse (n_r, n_r) operator of a 2-D Gaussian blur acting on a radial function.

    ``(f * G)(r) = int f(r') (r'/s^2) exp(-(r - r')^2 / (2 s^2)) i0e(r r'/s^2) dr'``
    (exact for a radially symmetric f), truncated at 6 sigma and row-normalised.
    Returns the identity for ``sigma_um == 0``.
    """
    if sigma_um <= 0:
        return sparse.identity(n_r, format="csr")
    band = int(math.ceil(6 * sigma_um / dr_um))
    r = np.arange(n_r) * dr_um
    rows, cols, vals = [], [], []
    s2 = sigma_um * sigma_um
    for off in range(-band, band + 1):
        i = np.arange(max(0, -off), min(n_r, n_r - off))
        j = i + off
        rp = r[j]
        v = (rp / s2) * np.exp(-((r[i] - rp) ** 2) / (2 * s2)) * i0e(r[i] * rp / s2)
        rows.append(i)
        cols.append(j)
        vals.append(v)
    K = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n_r, n_r))
    s = np.asarray(K.sum(axis=1)).ravel()
    return sparse.diags(1.0 / s) @ K
