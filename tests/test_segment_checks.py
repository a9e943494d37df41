"""The image checks' figures: the edge-blur gradient taken at the ring pixels only, and the
background's level and sd."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from katimage.segment.checks import _sobel_at


def _sobel_reference(img: np.ndarray):
    """Full-frame 3 x 3 Sobel in float32, in the documented order, borders reflected (reflect 101)."""
    p = np.pad(img, 1, mode="reflect")  # numpy's "reflect" is OpenCV's BORDER_REFLECT_101
    L, M, R = p[:, :-2], p[:, 1:-1], p[:, 2:]
    gx = (R[:-2] + 2 * R[1:-1] + R[2:]) - (L[:-2] + 2 * L[1:-1] + L[2:])
    gy = (L[2:] + 2 * M[2:] + R[2:]) - (L[:-2] + 2 * M[:-2] + R[:-2])
    return gx, gy


@pytest.mark.parametrize("shape", [(2, 2), (3, 7), (40, 33), (61, 5)])
def test_sobel_at_is_the_full_frame_sobel_bit_for_bit(shape):
    rng = np.random.default_rng(sum(shape))
    img = cv2.GaussianBlur((rng.random(shape) * 255).astype(np.float32), (0, 0), 1.0)
    gx, gy = _sobel_reference(img)
    if min(shape) >= 3:
        assert np.allclose(gx, cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3), atol=1e-3)
        assert np.allclose(gy, cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3), atol=1e-3)
    H, W = shape
    for r0, r1 in ((0, H), (0, max(H // 3, 1)), (H // 3, H), (H // 3, max(2 * H // 3, H // 3 + 1))):
        a, b = max(r0 - 5, 0), min(r1 + 5, H)  # the strip: its rows and 5 on either side
        y, x = np.mgrid[r0:r1, 0:W]
        keep = rng.random(y.shape) < 0.5  # some pixels of the strip, in raster order
        got_x, got_y = _sobel_at(np.ascontiguousarray(img[a:b]), y[keep] - a, x[keep])
        assert got_x.dtype == got_y.dtype == np.float32
        assert np.array_equal(got_x.view(np.uint32), gx[y[keep], x[keep]].view(np.uint32))
        assert np.array_equal(got_y.view(np.uint32), gy[y[keep], x[keep]].view(np.uint32))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32])
def test_background_stats_counted_in_strips_are_the_medians_of_the_pixels(dtype):
    """``background_stats`` counts 8- and 16-bit images in strips of rows (no copy of the
    pixels): the same centre, sd and count as the medians of the background pixels taken out."""
    from katimage.segment.noise import background_stats

    rng = np.random.default_rng(5)
    lo, hi = (-700, 900) if dtype == np.int16 else (0, 250 if dtype == np.uint8 else 3000)
    img = rng.integers(lo, hi, (700, 61)).astype(dtype)  # three strips of 256 rows
    fg = rng.random(img.shape) < 0.03
    c, s, n = background_stats(img, fg)
    bg = ~cv2.dilate(fg.view(np.uint8), np.ones((5, 5), np.uint8)).view(bool)
    v = img[bg].astype(np.float64)
    assert n == v.size and c == np.median(v)
    assert s == pytest.approx(1.482602218505602 * np.median(np.abs(v - np.median(v))), rel=1e-15)
    assert all(np.isnan(x) for x in background_stats(img, np.ones(img.shape, bool))[:2])
