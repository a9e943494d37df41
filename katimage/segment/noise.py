"""The noise floor of an image: robust background level and pixel noise.

One place for the two estimates every threshold rule and every image check needs:

- :func:`robust_stats`: median and MAD-based standard deviation of a set of values
  (a Gaussian's sd is 1.4826 x its median absolute deviation); a minority of outliers
  (particles, dust) moves neither.
- :func:`pixel_noise_sd`: the sd of the pixel noise alone, from the image's second
  differences (Immerkaer's operator), which cancel smooth structure (gradients, particle
  interiors) so that the estimate does not need a mask. Edges inflate it a little; the
  median of local estimates keeps that bias small on micrographs, where edges cover a
  small share of the pixels.
- :func:`background_stats`: the level and sd of the background, from the pixels outside a
  foreground mask grown by a margin (so that blurred particle rims are not counted).

References
----------
.. [1] J. Immerkaer, "Fast noise variance estimation", Computer Vision and Image
   Understanding 64 (1996) 300-302.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> img = 100 + rng.normal(0, 5, (256, 256))
>>> round(pixel_noise_sd(img))
5
>>> c, s = robust_stats(img.ravel())
>>> round(c), round(s)
(100, 5)
"""

from __future__ import annotations

import numpy as np

__all__ = ["robust_stats", "pixel_noise_sd", "background_stats"]

_MAD_TO_SD = 1.482602218505602  # 1 / Phi^-1(3/4)


_CHUNK = 1 << 20  # values counted at a time by robust_stats


def robust_stats(values) -> tuple[float, float]:
    """Median and MAD-based sd of ``values`` (NaN-free 1-D array) -> ``(center, sd)``.

    Returns ``(nan, nan)`` for an empty input. Integer values of at most 16 bits (8- and
    16-bit images) take an exact counting path: the same two numbers as the float64
    medians, without a float64 copy or a sort of the values.
    """
    v = np.asarray(values).ravel()
    if v.size == 0:
        return float("nan"), float("nan")
    if _countable(v.dtype):
        return _stats_of_counts(_value_counts(v), v.dtype)
    v = v.astype(np.float64, copy=False)
    c = float(np.median(v))
    return c, float(_MAD_TO_SD * np.median(np.abs(v - c)))


def _countable(dtype) -> bool:
    """Integers of at most 16 bits (8- and 16-bit images): :func:`robust_stats` counts them."""
    return dtype.kind in "ui" and dtype.itemsize <= 2


def _value_counts(v: np.ndarray, counts: np.ndarray | None = None) -> np.ndarray:
    """How often each value of the countable 1-D ``v`` occurs, added to ``counts`` (one per
    value of the dtype, from its least); in chunks: bincount's index copy is 8 bytes a value."""
    lo = int(np.iinfo(v.dtype).min)
    if counts is None:
        counts = np.zeros(1 << (8 * v.dtype.itemsize), np.int64)
    for i in range(0, v.size, _CHUNK):
        chunk = v[i:i + _CHUNK]
        counts += np.bincount(chunk.astype(np.int32) - lo if lo else chunk, minlength=counts.size)
    return counts


def _stats_of_counts(counts: np.ndarray, dtype) -> tuple[float, float]:
    """:func:`robust_stats` of the values counted by :func:`_value_counts` (exact: the same
    two numbers as the float64 medians); NaN when nothing was counted."""
    vals = np.flatnonzero(counts)
    if vals.size == 0:
        return float("nan"), float("nan")
    counts = counts[vals]
    vals = (vals + int(np.iinfo(dtype).min)).astype(np.float64)
    c = _median_of_counts(vals, counts)
    d = np.abs(vals - c)
    order = np.argsort(d, kind="stable")
    return c, float(_MAD_TO_SD * _median_of_counts(d[order], counts[order]))


def _median_of_counts(sorted_vals: np.ndarray, counts: np.ndarray) -> float:
    """``np.median`` of the values ``sorted_vals`` repeated ``counts`` times (the mean of the two middle ones)."""
    cum = np.cumsum(counts)
    n = int(cum[-1])
    lo, hi = np.searchsorted(cum, [(n - 1) // 2, n // 2], side="right")
    return float(np.mean([sorted_vals[lo], sorted_vals[hi]]))


def pixel_noise_sd(image: np.ndarray, *, block_px: int = 32) -> float:
    """Standard deviation of the pixel noise of a 2-D image, without a mask.

    Parameters
    ----------
    image : (M, N) ndarray
        Grey image.
    block_px : int, optional
        Side of the blocks whose local estimates are combined by their median.

    Returns
    -------
    float
        Noise sd in grey levels (0 for images smaller than 3 x 3).

    Notes
    -----
    The operator ``[[1,-2,1],[-2,4,-2],[1,-2,1]]`` annihilates planes and quadratic
    ramps; applied to white noise of sd s its output has sd 6 s. Per block, the mean
    absolute response times sqrt(pi/2)/6 estimates s [1]_; the median over blocks rejects
    the blocks that hold particle edges.
    """
    img = np.asarray(image)
    if img.ndim != 2 or min(img.shape) < 3:
        return 0.0
    import cv2

    if img.dtype not in (np.uint8, np.uint16, np.int16, np.float32):
        img = img.astype(np.float32)
    b = int(max(4, block_px))
    scale = np.sqrt(np.pi / 2.0) / 6.0
    M, N = img.shape[0] - 2, img.shape[1] - 2  # the operator's valid region
    m, n = (M // b) * b, (N // b) * b
    if m == 0 or n == 0:
        r = cv2.filter2D(img, cv2.CV_32F, _IMMERKAER, borderType=cv2.BORDER_REPLICATE)[1:-1, 1:-1]
        return float(scale * np.abs(r).mean(dtype=np.float64))
    # the 3 x 3 operator by cv2, in bands of whole blocks (float32 temporaries of one band);
    # a band of valid rows [r0, r1) needs image rows [r0, r1 + 2): the same values as one pass
    band = b * max(1, 512 // b)
    local = []
    for r0 in range(0, m, band):
        r1 = min(m, r0 + band)
        r = cv2.filter2D(img[r0 : r1 + 2], cv2.CV_32F, _IMMERKAER, borderType=cv2.BORDER_REPLICATE)
        a = np.abs(np.ascontiguousarray(r[1:-1, 1 : n + 1]))
        # block means: an area resize by an integer factor averages exactly the b x b blocks
        local.append(cv2.resize(a, (n // b, (r1 - r0) // b), interpolation=cv2.INTER_AREA))
    return float(scale * np.median(np.concatenate(local, axis=0)))


_IMMERKAER = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


def background_stats(image: np.ndarray, mask: np.ndarray, *, margin_px: int = 2) -> tuple[float, float, int]:
    """Level and sd of the background: the pixels outside ``mask`` grown by ``margin_px``.

    Parameters
    ----------
    image : (M, N) ndarray
    mask : (M, N) bool ndarray
        Foreground (particles).
    margin_px : int, optional
        Dilation of the mask before the background is taken (excludes blurred rims).

    Returns
    -------
    mean, sd : float
        Robust centre and sd (:func:`robust_stats`) of the background pixels; NaN when no
        pixel is left.
    n : int
        Number of background pixels used.
    """
    img = np.asarray(image)
    fg = np.asarray(mask, dtype=bool)
    if fg.shape != img.shape:
        raise ValueError(f"mask shape {fg.shape} differs from image shape {img.shape}")
    if margin_px > 0 and fg.any():
        import cv2

        k = 2 * int(margin_px) + 1
        bg = cv2.dilate(fg.view(np.uint8), np.ones((k, k), np.uint8)).view(bool)
        np.logical_not(bg, out=bg)
    else:
        bg = ~fg
    if img.ndim == 2 and _countable(img.dtype):  # counted in strips of rows: no copy of the values
        counts = None
        for r in range(0, img.shape[0], 256):
            counts = _value_counts(img[r:r + 256][bg[r:r + 256]], counts)
        if counts is None:
            return float("nan"), float("nan"), 0
        c, s = _stats_of_counts(counts, img.dtype)
        return c, s, int(counts.sum())
    vals = img[bg]
    c, s = robust_stats(vals)
    return c, s, int(vals.size)
