"""Stability of the segmentation chain on degenerate images.

Every image ends in a particle table whose float columns are finite (it writes as CSV)
or an :class:`InputError` naming the problem; few warnings.
"""

import math
import warnings

import numpy as np
import pytest

from katimage.errors import InputError
from katimage.segment.pipeline import Pipeline, default_pipeline

MAX_WARNINGS = 2
PIPELINES = {
    "default": default_pipeline(),
    "count": Pipeline.from_dict({"stages": [{"use": "otsu"}, {"use": "label"}, {"use": "measure", "diameter": "count"}]}),
    "contour+bg": Pipeline.from_dict({"stages": [{"use": "background", "radius_px": 120.0}, {"use": "otsu"},
                                                 {"use": "watershed"}, {"use": "label"}, {"use": "measure_contour"}]}),
}


def _disc_image(shape, centres, r, dtype=np.uint8, fg=40, bg=200):
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    img = np.full(shape, bg, np.float64)
    for cy, cx in centres:
        img[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = fg
    return img.astype(dtype)


def _images():
    rng = np.random.default_rng(0)
    yield "constant", np.full((64, 64), 100, np.uint8)
    yield "saturated", np.full((64, 64), 255, np.uint8)
    yield "1x1", np.array([[7]], np.uint16)
    yield "1xN", rng.integers(0, 4096, (1, 300)).astype(np.uint16)
    yield "5000x3", rng.integers(0, 4096, (5000, 3)).astype(np.uint16)
    yield "two_levels_only", np.tile(np.array([0, 255], np.uint8), (32, 16))
    discs = _disc_image((96, 96), [(30, 30), (60, 70)], 8, np.uint16, fg=300, bg=3800)
    yield "12bit_in_16", discs
    yield "float01", _disc_image((96, 96), [(30, 30), (60, 70)], 8, np.float64, fg=0.1, bg=0.9)
    yield "float65535", _disc_image((96, 96), [(30, 30), (60, 70)], 8, np.float32, fg=1000.0, bg=60000.0)
    yield "negative_float", _disc_image((96, 96), [(48, 48)], 10, np.float64, fg=-5.0, bg=-1.0)
    yield "single_huge_particle", _disc_image((300, 300), [(150, 150)], 100)  # 35 % of the frame
    yield "particle_fills_frame", _disc_image((100, 100), [(50, 50)], 80)  # > 50 %: auto polarity inverts (documented)
    yield "all_touching_edge", _disc_image((100, 100), [(0, 50), (99, 50), (50, 0), (50, 99), (0, 0)], 12)
    noisy = _disc_image((128, 128), [(40, 40), (90, 80)], 9, np.float64) + rng.normal(0, 60, (128, 128))
    yield "contrast_below_noise", np.clip(noisy, 0, 255).astype(np.uint8)


IMAGES = list(_images())


def _check_table(table):
    from katimage.table import MAY_BE_EMPTY

    assert table.to_csv() is not None  # refuses NaN/inf (NaN allowed as empty cells in MAY_BE_EMPTY)
    for name in table.columns:
        col = table[name]
        if col.dtype.kind == "f" and name not in MAY_BE_EMPTY:
            assert np.all(np.isfinite(col)), name
    if len(table):
        assert np.all(table["d_um"] >= 0) and np.all(table["d_count_um"] > 0)


@pytest.mark.parametrize("pipe", sorted(PIPELINES))
@pytest.mark.parametrize("name,image", IMAGES, ids=[n for n, _ in IMAGES])
def test_degenerate_images_give_finite_tables(pipe, name, image):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = PIPELINES[pipe].run(image, 0.93, name=name)
    assert len(caught) <= MAX_WARNINGS, [str(w.message) for w in caught]
    _check_table(res.table)
    if name in ("constant", "saturated", "1x1"):
        assert len(res.table) <= 1
    if name == "all_touching_edge":
        assert len(res.table) and res.table["edge"].all()
        assert np.all(res.table["ml_weight"] == 0)
    if name == "single_huge_particle":
        inner = res.table.filter(~res.table["edge"])
        assert len(inner) == 1
        assert inner["d_um"][0] / 0.93 == pytest.approx(201.0, rel=0.02)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_pixels_are_an_input_error(bad):
    img = _disc_image((64, 64), [(32, 32)], 8, np.float64)
    img[3, 3] = bad
    with pytest.raises(InputError, match="NaN or inf"):
        default_pipeline().run(img, 1.0, name="x.tif")


@pytest.mark.parametrize("image", [np.zeros((0, 5)), np.zeros((4, 4, 3), np.uint8), np.zeros((4, 4), bool),
                                   np.zeros((4, 4), complex)])
def test_unusable_arrays_are_input_errors(image):
    with pytest.raises(InputError):
        default_pipeline().run(image, 1.0)


@pytest.mark.parametrize("px", [0.0, -1.0, math.nan, math.inf])
def test_invalid_pixel_size(px):
    with pytest.raises(InputError, match="px_um"):
        default_pipeline().run(np.zeros((8, 8), np.uint8), px)


@pytest.mark.slow
def test_1e5_tiny_particles():
    """10^5 specks of 3 px diameter: all found, all finite, all unresolved."""
    n_side = 317  # 100 489 particles
    pitch = 6
    img = np.full((n_side * pitch, n_side * pitch), 220, np.uint8)
    c = np.arange(n_side) * pitch + pitch // 2
    for dy, dx in [(0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)]:
        img[np.ix_(c + dy, c + dx)] = 30
    pipe = Pipeline.from_dict({"stages": [{"use": "otsu"}, {"use": "label", "min_size_px": 1},
                                          {"use": "measure", "shape": False}]})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        table = pipe.run(img, 1.0, keep_intermediates=False).table
    assert len(caught) <= MAX_WARNINGS
    assert len(table) == n_side * n_side
    _check_table(table)
    assert not table["resolved"].any()
    assert np.median(table["d_count_um"]) == pytest.approx(2 * math.sqrt(5 / math.pi), rel=1e-6)
