"""Tiled measurement of mosaics (katimage.mosaic, ``katimage mosaic``): tiled == whole."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.spatial import cKDTree

from katimage.cli.main import main
from katimage.errors import ConfigError
from katimage.mosaic import create_ome_zarr, measure_mosaic, stage_reach_px
from katimage.registry import create
from katimage.segment import Pipeline, default_pipeline
from katimage.table import read_csv

from _mosaic_scene import place_discs, render

PX_UM = 0.5
SHAPE = (900, 1000)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    rng = np.random.default_rng(7)
    # 4 px between discs: cv2.distanceTransform (DIST_MASK_PRECISE) in the watershed split
    # differs run to run in the last bits, which flips borderline necks of touching pairs
    # between two runs of the same image (a core issue, reported; not a tiling effect)
    ys, xs, ds = place_discs(SHAPE, 700, rng, gap_px=4.0)
    img = render(SHAPE, ys, xs, ds, seed=7)
    path = tmp_path_factory.mktemp("mosaic") / "scan.zarr"
    arr = create_ome_zarr(path, SHAPE, np.uint8, PX_UM, chunk_px=128)
    for y0 in range(0, SHAPE[0], 300):  # written block by block, as a large mosaic would be
        arr[y0 : y0 + 300] = img[y0 : y0 + 300]
    return path, img, (ys, xs, ds)


def whole_table(img, level, polarity):
    """The whole image measured by the mosaic's pipeline (the default, tile-invariant) at its one threshold level."""
    from katimage.mosaic import tile_invariant

    p, _ = tile_invariant(default_pipeline())
    th = create("stage", {"use": "manual", "level_grey": level, "polarity": polarity})
    return Pipeline([th if s is p.threshold else s for s in p.stages]).run(img, PX_UM, keep_intermediates=False).table


def match(tiled, whole):
    tree = cKDTree(np.c_[tiled["y_um"], tiled["x_um"]])
    dist, idx = tree.query(np.c_[whole["y_um"], whole["x_um"]])
    return dist, idx


@pytest.mark.parametrize("scheduler", [None, "threads"])
def test_tiled_equals_whole(scene, scheduler):
    path, img, (ys, xs, ds) = scene
    res = measure_mosaic(path, tile_px=256, halo_px=48, scheduler=scheduler)
    t = res.table
    assert res.n_tiles == 16 and res.n_cut == 0
    assert [f.code for f in res.findings] == ["global_stage_skipped"]  # the default's flatfield
    assert res.polarity == "bright" and 40 < res.level < 190
    whole = whole_table(img, res.level, res.polarity)
    # every particle once
    assert len(t) == len(whole)
    dist, idx = match(t, whole)
    assert dist.max() < 1e-6 * PX_UM, dist.max()
    assert len(set(idx.tolist())) == len(idx)
    rel = np.abs(t["d_um"][idx] / whole["d_um"] - 1.0)
    assert rel.max() < 1e-6
    # mosaic frame: edge flags, Miles-Lantuejoul weights, size columns
    for c in ("edge", "resolved", "bbox_w_px", "bbox_h_px", "image_h_px", "image_w_px"):
        np.testing.assert_array_equal(t[c][idx], whole[c], err_msg=c)
    np.testing.assert_allclose(t["ml_weight"][idx], whole["ml_weight"], rtol=1e-12)
    assert np.all(t["image_h_px"] == SHAPE[0]) and t["edge"].sum() > 0
    np.testing.assert_array_equal(t["label"], np.arange(1, len(t) + 1))
    # recall against the drawn scene (discs not cut by the mosaic border)
    inside = (ys - ds / 2 > 1) & (ys + ds / 2 < SHAPE[0] - 1) & (xs - ds / 2 > 1) & (xs + ds / 2 < SHAPE[1] - 1)
    d2, j = cKDTree(np.c_[t["y_um"], t["x_um"]] / PX_UM - 0.5).query(np.c_[ys, xs][inside])
    assert np.mean(d2 < 1.0) > 0.99
    np.testing.assert_allclose(np.median(t["d_um"][j] / PX_UM / ds[inside]), 1.0, atol=0.01)


def test_same_table_from_tiff_and_stage_tiles(scene, tmp_path):
    import tifffile

    path, img, _ = scene
    ref = measure_mosaic(path, tile_px=256, halo_px=48).table
    tif = tmp_path / "scan.tif"
    tifffile.imwrite(tif, img, tile=(128, 128))
    tt = measure_mosaic(tif, PX_UM, tile_px=256, halo_px=48).table
    # stage tiles of 400 x 400 px overlapping by 100 px
    rows = []
    for y0 in range(0, SHAPE[0], 300):
        for x0 in range(0, SHAPE[1], 300):
            f = f"t_{y0}_{x0}.tif"
            tifffile.imwrite(tmp_path / f, img[y0 : y0 + 400, x0 : x0 + 400])
            rows.append({"file": f, "x_px": x0, "y_px": y0})
    with open(tmp_path / "positions.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, ["file", "x_px", "y_px"])
        w.writeheader()
        w.writerows(rows)
    st = measure_mosaic(tmp_path / "positions.csv", PX_UM, tile_px=256, halo_px=48).table
    for other in (tt, st):
        assert len(other) == len(ref)
        np.testing.assert_allclose(other["d_um"], ref["d_um"], rtol=1e-12)
        np.testing.assert_array_equal(other["x_um"], ref["x_um"])


def test_small_halo_is_flagged_and_says_what_it_needs(scene):
    path, _, _ = scene
    reach = stage_reach_px(default_pipeline())
    res = measure_mosaic(path, tile_px=256, halo_px=reach + 4)
    assert res.n_cut > 0
    f = [f for f in res.findings if f.code == "halo_too_small"]
    assert f and "--halo-px >=" in f[0].fix
    cut_free = res.table
    assert np.all(cut_free["ml_weight"][cut_free["edge"]] == 0)
    with pytest.raises(ConfigError, match="halo_px"):
        measure_mosaic(path, tile_px=256, halo_px=2)


def test_halo_from_max_d_and_measured(scene):
    path, _, _ = scene
    a = measure_mosaic(path, tile_px=256, max_d_um=30 * PX_UM)
    b = measure_mosaic(path, tile_px=256)
    assert a.halo_px == 30 + stage_reach_px(default_pipeline()) and a.halo_from == "declared"
    assert b.halo_from.startswith("measured") and b.halo_px >= 26
    assert a.n_cut == b.n_cut == 0
    np.testing.assert_array_equal(a.table["d_um"], b.table["d_um"])


def test_cli_mosaic(scene, tmp_path, capsys):
    path, _, _ = scene
    out = tmp_path / "p.csv"
    rc = main(["mosaic", str(path), "--tile-px", "256", "--halo-px", "48", "--csv", str(out)])
    cap = capsys.readouterr()
    assert rc == 0 and "16 tiles" in cap.out
    t = read_csv(out, required=["image", "label", "y_um", "x_um", "d_um", "edge", "ml_weight", "image_h_px"])
    assert len(t) == len(measure_mosaic(path, tile_px=256, halo_px=48).table) and np.all(t["image_w_px"] == SHAPE[1])
    rc = main(["mosaic", str(tmp_path / "nope.zarr"), "--csv", str(out)])
    assert rc == 2 and "nope.zarr" in capsys.readouterr().err


def test_reads_an_ome_zarr_written_by_ome_zarr(scene, tmp_path):
    ome_writer = pytest.importorskip("ome_zarr.writer", reason="ome-zarr not installed (pip install 'katimage[dask]')")
    import zarr

    from katimage.mosaic import open_mosaic

    _, img, _ = scene
    root = zarr.open_group(str(tmp_path / "ome.zarr"), mode="w")
    try:
        ome_writer.write_image(img[:, None, :].transpose(1, 0, 2), group=root, axes="cyx",
                               scale={"c": 1.0, "y": PX_UM, "x": PX_UM}, axes_units={"y": "micrometer", "x": "micrometer"})
    except TypeError:
        pytest.skip("this ome-zarr version has no scale=/axes_units= (ome-zarr < 0.12)")
    src = open_mosaic(tmp_path / "ome.zarr")
    assert src.shape == SHAPE and src.px_um == PX_UM
    np.testing.assert_array_equal(src.read(100, 400, 50, 300), img[100:400, 50:300])
    ref = measure_mosaic(img, PX_UM, tile_px=256, halo_px=48).table
    np.testing.assert_array_equal(measure_mosaic(src, tile_px=256, halo_px=48).table["d_um"], ref["d_um"])
