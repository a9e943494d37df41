"""The split stage cuts the candidates packed side by side as it would on the crop of their union.

:class:`~katimage.plugins.stages.split.Watershed` copies the components that may hold
several particles into one small array (:func:`~katimage.plugins.stages.split._pack_pixels`)
instead of cutting the crop of their union (the whole frame of a crowded field: a distance
transform, maxima, component and basin images of the full size). The cut must be the same,
pixel for pixel, as that of :func:`~katimage.plugins.stages.split.split_components` on the
crop itself, including the flood's tie-breaks (it is on these scenes; ties between markers of
equal height follow the flood's heap layout, which the packing can change: see ``_pack_pixels``). Scenes: ``tests/_truth_fields.py``
(independent of katimage), 35 % touching and overlapping, thresholded by the default
pipeline's filters and threshold stage.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from _truth_fields import render_field
from katimage.plugins.stages.split import Watershed, candidate, split_components
from katimage.segment import default_pipeline


def _same_partition(a: np.ndarray, b: np.ndarray) -> bool:
    """True when the nonzero regions of ``a`` and ``b`` are the same sets of pixels."""
    if not np.array_equal(a > 0, b > 0):
        return False
    fg = a > 0
    pairs = np.unique(np.c_[a[fg], b[fg]], axis=0)
    return np.unique(pairs[:, 0]).size == pairs.shape[0] == np.unique(pairs[:, 1]).size


def _whole_crop(mask: np.ndarray, stage: Watershed, connectivity: int) -> np.ndarray:
    """The box candidates of ``mask`` cut by ``split_components`` on the crop of their union (1-px frame)."""
    n, labels = cv2.connectedComponents(mask.view(np.uint8), connectivity=8 if connectivity == 2 else 4,
                                        ltype=cv2.CV_32S)
    contours, hier = cv2.findContours(mask.view(np.uint8), cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    outer = [c for c, h in zip(contours, hier[0]) if h[3] == -1]
    rect = np.array([cv2.boundingRect(c) for c in outer]).reshape(-1, 4)
    area = np.array([cv2.contourArea(c) for c in outer])
    perim = np.array([cv2.arcLength(c, True) for c in outer])
    sel = np.flatnonzero(candidate(area + perim / 2 + 1, rect[:, 2], rect[:, 3]))
    pick = np.zeros(n + 1, bool)
    pick[[labels[outer[j][0, 0, 1], outer[j][0, 0, 0]] for j in sel]] = True
    x0, y0 = rect[sel, 0].min(), rect[sel, 1].min()
    x1, y1 = (rect[sel, 0] + rect[sel, 2]).max(), (rect[sel, 1] + rect[sel, 3]).max()
    own = np.zeros((y1 - y0 + 2, x1 - x0 + 2), bool)
    own[1:-1, 1:-1] = pick[labels[y0:y1, x0:x1]]
    parts = split_components(own, stage.h_px, stage.neck_ratio, connectivity, stage.notch)[1:-1, 1:-1]
    out = np.zeros_like(labels)
    out[y0:y1, x0:x1] = parts
    return out


@pytest.mark.parametrize("seed,connectivity", [(3, 2), (4, 2), (5, 1)])
def test_packed_cut_is_the_cut_of_the_crop(seed, connectivity):
    # the crowded look of benchmarks/bench_segmentation.py (blur and 8 bits: plateaus and ties in the flood)
    f = render_field((1024, 1088), d_median_px=26.0, gsd=1.35, min_d_px=16.0, coverage=0.3, touching=0.35,
                     overlap=(0.0, 0.15), psf_sigma_px=2.6, polarity="bright", halo="dark", bits=8, dust=0.02,
                     seed=seed)
    p = default_pipeline()
    img = f.image
    for s in p.filters:
        img = s.apply(img, 1.0)
    _, mask, _, _ = p.threshold.segment(img, raw=f.image)
    stage = Watershed(notch=0.0)  # the box candidates only (the notch pass cuts each part on its own)
    got = stage.apply(mask, connectivity)
    ref = _whole_crop(mask, stage, connectivity)
    n_cut = int(np.count_nonzero(np.bincount(got[ref > 0]) > 0))
    assert n_cut > 50  # the scene holds many candidates
    cand = ref > 0
    assert _same_partition(np.where(cand, got, 0), ref)


@pytest.mark.parametrize("connectivity", [1, 2])
def test_flood_in_place_is_scikit_image_watershed(connectivity, monkeypatch):
    # the split's flood calls scikit-image's priority flood on its own arrays (no float64,
    # int8 and padded copies): the labels must be those of the public function, ties included
    from skimage.segmentation import watershed

    from katimage.plugins.stages.split import _flood

    rng = np.random.default_rng(7)
    own = np.zeros((90, 130), bool)
    own[1:-1, 1:-1] = cv2.GaussianBlur(rng.random((88, 128)).astype(np.float32), (0, 0), 3) > 0.5
    dist = np.rint(4 * cv2.distanceTransform(own.view(np.uint8), cv2.DIST_L2, 3)) / 4  # plateaus: ties
    markers = np.zeros(own.shape, np.int32)
    ys, xs = np.nonzero(own)
    pick = rng.choice(ys.size, 40, replace=False)
    markers[ys[pick], xs[pick]] = np.arange(1, 41)
    ref = watershed(-dist, markers, mask=own, connectivity=connectivity)
    got = markers.copy()

    def no_fallback(*a, **k):
        raise AssertionError("_flood fell back on skimage.segmentation.watershed (its copies: issue 16's memory)")

    monkeypatch.setattr("skimage.segmentation.watershed", no_fallback)  # the in-place flood, not the public function
    _flood(-dist.astype(np.float64), got, own, connectivity)
    assert np.count_nonzero(ref) > 1000
    assert np.array_equal(got, ref)


@pytest.mark.parametrize("seed", range(4))
def test_regional_maxima_are_scikit_image_local_maxima(seed):
    # the split finds the distance maxima itself (importing skimage.morphology costs 0.3-0.45 s):
    # the same pixels as local_maxima, plateaus included (integer heights and the exact distance)
    from skimage.morphology import local_maxima

    from katimage.plugins.stages.split import _regional_maxima, exact_distance

    rng = np.random.default_rng(seed)
    own = np.zeros((70, 90), bool)
    own[1:-1, 1:-1] = cv2.GaussianBlur(rng.random((68, 88)).astype(np.float32), (0, 0), 2.5) > 0.5
    heights = (rng.integers(1, 4, own.shape) * own).astype(np.float32)  # many plateaus, some not maxima
    for dist in (heights, exact_distance(own)):
        ref = local_maxima(dist, footprint=np.ones((3, 3), bool), allow_borders=True) & own
        got = _regional_maxima(dist, own)
        assert np.count_nonzero(ref) > 20
        assert np.array_equal(got, ref)
