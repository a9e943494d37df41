"""Segmentation chain: stages, pipeline TOML/order, reference images, synthetic accuracy."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from katimage.errors import ConfigError
from katimage.registry import available, create
from katimage.segment import Pipeline, default_pipeline

from _segment_scenes import grid_disks, match, render

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
needs_data = pytest.mark.skipif(not DATA.is_dir(), reason=f"reference images not found at {DATA}")


def pipe(*stages):
    return Pipeline.from_dict({"stages": list(stages)})


@pytest.fixture(scope="module")
def blobs():
    import tifffile

    return tifffile.imread(DATA / "blobs" / "blobs.tif")


# --- pipeline construction -------------------------------------------------------------
def test_default_pipeline_round_trips_toml(tmp_path):
    p = default_pipeline()
    p.to_toml(tmp_path / "p.toml")
    assert Pipeline.from_toml(tmp_path / "p.toml") == p
    assert Pipeline.loads(p.dumps()) == p
    assert [s.stage_kind for s in p.stages] == ["filter", "filter", "threshold", "split", "label", "measure"]


def test_all_kinds_registered():
    names = set(available("stage"))
    assert {"gaussian", "median", "background", "otsu", "li", "triangle", "isodata", "ij_default",
            "manual", "local", "watershed", "none", "label", "measure"} <= names


@pytest.mark.parametrize("stages, needle", [
    ([{"use": "label"}, {"use": "measure"}], "expected a threshold stage at position 1"),
    ([{"use": "otsu"}, {"use": "measure"}], "expected a label stage at position 2"),
    ([{"use": "otsu"}, {"use": "label"}, {"use": "measure"}, {"use": "gaussian"}], "after the measure stage"),
    ([{"use": "otsu"}, {"use": "gaussian"}, {"use": "label"}, {"use": "measure"}], "filter* -> threshold"),
])
def test_kind_order_errors(stages, needle):
    with pytest.raises(ConfigError, match=None) as e:
        pipe(*stages)
    assert needle in str(e.value) and "Stages given" in str(e.value)


def test_unknown_stage_and_parameter_list_what_exists():
    with pytest.raises(ConfigError, match="Available: .*gaussian"):
        pipe({"use": "gausian"}, {"use": "otsu"}, {"use": "label"}, {"use": "measure"})
    with pytest.raises(ConfigError, match="its parameters are sigma_px"):
        pipe({"use": "gaussian", "sigma": 1}, {"use": "otsu"}, {"use": "label"}, {"use": "measure"})
    with pytest.raises(ConfigError, match="unknown key"):
        Pipeline.from_dict({"stages": [{"use": "otsu"}], "stage": []})
    with pytest.raises(ConfigError, match="must be odd"):
        create("stage", {"use": "median", "size_px": 4})


def test_filters_keep_dtype_and_flat_field_removes_tilt():
    rng = np.random.default_rng(0)
    y, x, d, shape = grid_disks(rng, 6, 12.0, 40.0)
    img, _ = render(y, x, d, shape, rng, tilt=0.6, noise=0.0)
    img8 = np.clip(img, 0, 255).astype(np.uint8)
    for spec in ({"use": "gaussian"}, {"use": "median"}, {"use": "background", "radius_px": 20}):
        out = create("stage", spec).apply(img8, 1.0)
        assert out.dtype == np.uint8 and out.shape == img8.shape
    flat = create("stage", {"use": "background", "radius_px": 20}).apply(img, 1.0)
    bgpix = render(y, x, d, shape, rng, noise=0.0)[0] > 199  # background pixels
    assert np.ptp(img[bgpix]) > 100 and np.ptp(flat[bgpix]) < 0.2 * np.ptp(img[bgpix])


# --- reference images ---------------------------------------------------------------------
@needs_data
def test_blobs_counts_under_each_rule(blobs):
    import tifffile

    r = pipe({"use": "manual", "level_grey": 127}, {"use": "label", "fill_holes": False}, {"use": "measure"}).run(blobs, 1.0)
    assert (len(r.table), r.table["area_um2"].sum()) == (64, 22243)
    r = pipe({"use": "ij_default"}, {"use": "label", "fill_holes": False}, {"use": "measure"}).run(blobs, 1.0)
    assert (len(r.table), r.table["area_um2"].sum()) == (64, 22243)  # ImageJ Default = the >= 128 split
    r = pipe({"use": "otsu"}, {"use": "label", "fill_holes": False}, {"use": "measure"}).run(blobs, 1.0)
    assert r.threshold == 120 and len(r.table) == 64
    r = pipe({"use": "otsu", "rule": "imagej"}, {"use": "label", "fill_holes": False}, {"use": "measure"}).run(blobs, 1.0)
    assert (len(r.table), r.table["area_um2"].sum()) == (63, 21413)
    ref = tifffile.imread(DATA / "blobs" / "blobs_labels_imagej_otsu.tif")
    np.testing.assert_array_equal(r.labels, ref)  # same particles, same raster numbering
    np.testing.assert_array_equal(r.table["area_um2"], np.bincount(ref.ravel())[1:])
    g = pipe({"use": "gaussian", "sigma_px": 1.0}, {"use": "otsu"}, {"use": "label", "fill_holes": False}, {"use": "measure"})
    t = g.run(blobs, 1.0).table
    assert len(t) == 62 and int((~t["edge"]).sum()) == 44


@needs_data
def test_ij_default_matches_imagej_levels(blobs):
    """Levels measured with ImageJ 1.53t: 'Default dark' lower = 126 (inverted image: upper = 128)."""
    s = create("stage", {"use": "ij_default"})
    assert s.level(blobs) == 125 and s.level(255 - blobs) == 128


@needs_data
def test_mini_blobs_area_column_exact():
    import tifffile

    img = tifffile.imread(DATA / "blobs" / "mini" / "mini_blobs.tif")
    with open(DATA / "blobs" / "mini" / "mini_blobs_measurements_imagej.csv") as fh:
        ref = list(csv.DictReader(fh))
    t = pipe({"use": "otsu"}, {"use": "label", "fill_holes": False, "exclude_edge": True}, {"use": "measure"}).run(img, 1.0).table
    np.testing.assert_array_equal(t["area_um2"], [float(r["Area"]) for r in ref])
    np.testing.assert_allclose(t["x_um"], [float(r["X"]) for r in ref], atol=1e-3)
    np.testing.assert_allclose(t["y_um"], [float(r["Y"]) for r in ref], atol=1e-3)
    np.testing.assert_allclose(t["feret_max_um"], [float(r["Feret"]) for r in ref], atol=1e-3)
    np.testing.assert_allclose(t["feret_min_um"], [float(r["MinFeret"]) for r in ref], atol=0.6)
    np.testing.assert_allclose(t["solidity"], [float(r["Solidity"]) for r in ref], atol=0.02)


def _iso_frames(path, frames):
    import tifffile

    with tifffile.TiffFile(path) as tif:
        return [tif.pages[i].asarray() for i in frames]


@needs_data
@pytest.mark.slow
@pytest.mark.parametrize("rel, nominal, frames", [
    ("A.2/StrictMonodisperse_5px.tif", 5.0, (0, 1, 2)),
    ("A.2/StrictMonodisperse_10px.tif", 10.0, (0, 1, 2)),
    ("A.2/StrictMonodisperse_30px.tif", 30.0, (0, 1, 2)),
    *[(f"A.3/Monodisperse_n100_{n}px.tif", float(n), range(5)) for n in (5, 7, 10, 15, 30, 55, 90)],
])
def test_iso_tr19672_median_ecd(rel, nominal, frames):
    """ISO TR 19672 disks (A.2: frames 0-2 of 100; A.3: all 5): median ECD within 0.05 px."""
    p = pipe({"use": "otsu"}, {"use": "label"}, {"use": "measure", "min_px_per_d": 0.0})
    d, dc = [], []
    for img in _iso_frames(DATA / "iso_tr19672" / rel, frames):
        t = p.run(img, 1.0).table
        t = t.filter(~t["edge"])
        d.append(t["d_um"]), dc.append(t["d_count_um"])
    assert abs(np.median(np.concatenate(d)) - nominal) <= 0.05
    assert abs(np.median(np.concatenate(dc)) - nominal) <= 0.05


# --- synthetic accuracy ----------------------------------------------------------------
@pytest.mark.parametrize("d_px, tol_med, tol_p95, tilt", [(10.0, 0.005, 0.02, 0.0), (10.0, 0.005, 0.02, 0.4), (40.0, 0.002, 0.005, 0.0)])
def test_subpixel_diameter_accuracy(d_px, tol_med, tol_p95, tilt):
    rng = np.random.default_rng(int(d_px) + int(10 * tilt))
    n = 16 if d_px == 10 else 6
    y, x, d, shape = grid_disks(rng, n, rng.uniform(0.9, 1.1, n * n) * d_px, 2.5 * d_px, jitter_px=0.3 * d_px)
    img, _ = render(y, x, d, shape, rng, blur_px=1.0, noise=2.0, tilt=tilt)
    t = default_pipeline().run(img.astype(np.float32), 1.0).table
    i = match(t["y_um"] - 0.5, t["x_um"] - 0.5, y, x, 2.0)
    assert np.all(i >= 0) and len(t) == d.size
    err = np.abs(t["d_um"] / d[i] - 1)
    assert np.median(err) <= tol_med and np.percentile(err, 95) <= tol_p95
    if d_px == 10:  # the pixel-count diameter beside it is biased by the threshold level
        assert np.median(np.abs(t["d_count_um"] / d[i] - 1)) > 2 * np.median(err)


def test_touching_pairs_are_split():
    rng = np.random.default_rng(7)
    n = 12
    y, x, d, shape = grid_disks(rng, n, rng.uniform(9.5, 10.5, n * n), 30.0, pad_px=10)
    ang = rng.uniform(0, np.pi, d.size)
    d2 = rng.uniform(9.5, 10.5, d.size)
    sep = (d + d2) / 2 + rng.uniform(0.0, 1.0, d.size)  # touching or nearly touching
    Y, X, D = np.r_[y, y + sep * np.sin(ang)], np.r_[x, x + sep * np.cos(ang)], np.r_[d, d2]
    img, _ = render(Y, X, D, (shape[0] + 20, shape[1] + 20), rng, blur_px=1.0, noise=2.0)
    t = default_pipeline().run(img, 1.0).table
    t = t.filter(~t["edge"])
    i = match(t["y_um"] - 0.5, t["x_um"] - 0.5, Y, X, 2.0)
    ok = i >= 0
    recall = np.unique(i[ok]).size / D.size
    precision = ok.sum() / len(t)
    assert recall >= 0.97 and precision >= 0.99
    assert np.median(np.abs(t["d_um"][ok] / D[i[ok]] - 1)) < 0.01  # neighbours' light excluded


def test_trust_flags_and_ml_weights():
    rng = np.random.default_rng(3)
    y, x, d, shape = grid_disks(rng, 5, [6.0] * 12 + [14.0] * 13, 30.0)
    y[0] = 2.0  # cut by the top border
    img, _ = render(y, x, d, shape, rng, noise=1.0)
    t = default_pipeline().run(img, 0.5).table
    assert t["edge"].sum() == 1 and np.all(t["ml_weight"][t["edge"]] == 0)
    inner = ~t["edge"]
    W, H = shape[1], shape[0]
    expect = W * H / ((W - t["bbox_w_px"] - 1) * (H - t["bbox_h_px"] - 1))
    np.testing.assert_allclose(t["ml_weight"][inner], expect[inner])
    np.testing.assert_allclose(t["px_per_d"], t["d_um"] / 0.5)
    np.testing.assert_array_equal(t["resolved"], t["px_per_d"] >= 10)
    assert 10 <= (~t["resolved"]).sum() <= 12


def test_label_stage_fill_holes_min_size_connectivity():
    m = np.zeros((20, 20), bool)
    m[2:9, 2:9] = True
    m[4:7, 4:7] = False  # a hole
    m[12, 12] = m[13, 13] = True  # diagonal pair
    lab = create("stage", {"use": "label"}).apply(m, None)
    assert lab.max() == 2 and np.all(lab[4:7, 4:7] == 1)
    lab4 = create("stage", {"use": "label", "connectivity": 1, "fill_holes": False}).apply(m, None)
    assert lab4.max() == 3 and np.all(lab4[4:7, 4:7] == 0)
    assert create("stage", {"use": "label", "min_size_px": 3}).apply(m, None).max() == 1


def test_flood_outside_in_one_buffer_is_the_plain_flood_fill():
    """``_flood_outside`` fills its own mask (no second frame-sized array): the same values and
    count as OpenCV's fill of the framed mask."""
    import cv2

    from katimage.plugins.stages.label import _flood_outside

    rng = np.random.default_rng(13)
    for _ in range(100):
        m = rng.random(tuple(rng.integers(1, 50, 2))) < rng.uniform(0.1, 0.9)
        ref = np.zeros((m.shape[0] + 2, m.shape[1] + 2), np.uint8)
        ref[1:-1, 1:-1] = m
        n_ref = cv2.floodFill(ref, None, (0, 0), 2, flags=4)[0]
        got, n = _flood_outside(m)
        assert n == n_ref and np.array_equal(got, ref)


def test_label_stage_strips_give_the_labels_and_boxes_of_one_pass(monkeypatch):
    """``_sequential`` runs in strips of rows: runs cut by a strip boundary (and labels spread
    over many strips, one wrapping the raster row) give the labels, sizes and boxes of the
    whole-frame pass."""
    from scipy import ndimage

    from katimage.plugins.stages import label as label_mod

    rng = np.random.default_rng(12)
    stage = create("stage", {"use": "label", "min_size_px": 4})
    for _ in range(10):
        m = ndimage.binary_dilation(rng.random((61, 29)) < 0.05, iterations=2)
        m[20, -3:] = m[21, :3] = True  # a region through the row wrap, across a strip boundary below
        part = (rng.integers(1, 5, m.shape).astype(np.int32) * m)
        for p in (None, part):
            monkeypatch.setattr(label_mod, "_STRIP_PX", 1 << 21)
            ref, ref_sl = stage.apply_with_slices(m, None if p is None else p.copy())
            for strip_px in (29, 2 * 29, 29 * 7 + 5):  # one row, two, seven (not a whole row)
                monkeypatch.setattr(label_mod, "_STRIP_PX", strip_px)
                lab, sl = stage.apply_with_slices(m, None if p is None else p.copy())
                assert np.array_equal(lab, ref) and sl == ref_sl == ndimage.find_objects(lab)


def test_label_stage_slices_are_find_objects_of_the_labels():
    from scipy import ndimage

    rng = np.random.default_rng(11)
    stage = create("stage", {"use": "label", "min_size_px": 3})
    for _ in range(40):
        m = rng.random((23, 17)) < 0.4
        m[5, -2:] = m[6, :2] = True  # one region through the row wrap of the raster index
        part = rng.integers(1, 4, m.shape).astype(np.int32) * m  # split-stage-like partition
        for p in (None, part):
            lab, sl = stage.apply_with_slices(m, None if p is None else p.copy())
            assert sl == ndimage.find_objects(lab)
            assert np.array_equal(lab, stage.apply(m, None if p is None else p.copy()))
            first = [np.flatnonzero(lab.ravel() == k)[0] for k in range(1, lab.max() + 1)]
            assert first == sorted(first)  # raster order of each label's first pixel
    img = rng.normal(100.0, 5.0, m.shape)
    meas = create("stage", {"use": "measure"})
    a, b = meas.apply(img, lab, 0.5, "x"), meas.apply(img, lab, 0.5, "x", slices=sl)
    assert all(np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f") for k in a.columns)


def test_subclass_overriding_only_apply_keeps_its_apply_in_the_pipeline():
    from dataclasses import dataclass

    from katimage.plugins.stages.label import Label
    from katimage.plugins.stages.measure import Measure

    calls = []

    @dataclass(frozen=True)
    class MyLabel(Label):
        def apply(self, mask, partition):
            calls.append("label")
            return super().apply(mask, partition)

    @dataclass(frozen=True)
    class MyMeasure(Measure):
        def apply(self, image, labels, px_um, image_name=""):  # no slices= keyword
            calls.append("measure")
            return super().apply(image, labels, px_um, image_name)

    img = np.zeros((30, 30))
    img[5:12, 5:12] = img[18:25, 16:24] = 100.0
    r = Pipeline([create("stage", {"use": "otsu"}), MyLabel(), MyMeasure()]).run(img, 1.0)
    assert calls == ["label", "measure"] and len(r.table) == 2


def test_polarity_and_local_threshold():
    rng = np.random.default_rng(5)
    y, x, d, shape = grid_disks(rng, 4, 12.0, 40.0)
    img, _ = render(y, x, d, shape, rng, noise=0.5, tilt=0.3)
    for spec in ({"use": "otsu"}, {"use": "local", "block_px": 61, "offset_grey": 20.0, "polarity": "dark"}):
        r = pipe(spec, {"use": "label", "min_size_px": 5}, {"use": "measure"}).run(img, 1.0)
        assert len(r.table) == 16 and r.polarity == "dark"
    r = pipe({"use": "otsu", "polarity": "bright"}, {"use": "label"}, {"use": "measure"}).run(img, 1.0)
    assert len(r.table) == 1  # the background is one bright region


def test_bad_image_inputs():
    from katimage.errors import InputError

    with pytest.raises(InputError, match="2-D"):
        default_pipeline().run(np.zeros((2, 3, 4)), 1.0)
    with pytest.raises(InputError, match="NaN"):
        default_pipeline().run(np.full((8, 8), np.nan), 1.0)
    with pytest.raises(InputError, match="px_um"):
        default_pipeline().run(np.zeros((8, 8)), 0.0)


def test_split_distance_is_the_same_for_one_and_two_cv2_threads():
    """The watershed's distance map is bit-identical whatever OpenCV's thread count."""
    import cv2

    from katimage.plugins.stages.split import exact_distance

    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[:600, :600]
    mask = np.zeros((600, 600), bool)
    for _ in range(150):
        cy, cx, r = rng.uniform(0, 600, 2).tolist() + [rng.uniform(5, 30)]
        mask |= (yy - cy) ** 2 + (xx - cx) ** 2 < r * r
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        one = exact_distance(mask)
        cv2.setNumThreads(2)
        two = exact_distance(mask)
    finally:
        cv2.setNumThreads(before)
    assert np.array_equal(one, two)
    d2 = one.astype(np.float64) ** 2
    assert np.allclose(d2, np.rint(d2), atol=1e-3)  # squared distances are whole numbers
