"""Stability of image reading, tables and the plugin registry on degenerate input.

Every case ends in a usable result or a :class:`KatimageError` subclass whose message
names the file; output files never contain NaN or inf.
"""

import math
import warnings

import cv2
import numpy as np
import pytest
import tifffile

from katimage import registry
from katimage.errors import ConfigError, ImageReadError, InputError, KatimageError
from katimage.imageio import read_micrographs, write_tiff
from katimage.table import Table, read_csv
from katimage.tomlio import dumps_toml, loads_toml

# ---------------------------------------------------------------- images


def _shapes_and_contents():
    rng = np.random.default_rng(0)
    yield "constant", np.full((32, 32), 77, np.uint8)
    yield "saturated8", np.full((32, 32), 255, np.uint8)
    yield "saturated16", np.full((32, 32), 65535, np.uint16)
    yield "1x1", np.array([[9]], np.uint16)
    yield "1xN", np.arange(257, dtype=np.uint16)[None, :]
    yield "Nx1", np.arange(257, dtype=np.uint16)[:, None]
    yield "5000x3", (rng.integers(0, 4096, (5000, 3))).astype(np.uint16)
    yield "12bit_in_16", rng.integers(0, 4096, (64, 48)).astype(np.uint16)
    yield "float01", rng.random((40, 30)).astype(np.float32)
    yield "float65535", (rng.random((40, 30)) * 65535).astype(np.float32)
    yield "negative_float", (rng.random((8, 8)) - 0.5).astype(np.float32)


@pytest.mark.parametrize("name,arr", list(_shapes_and_contents()), ids=[n for n, _ in _shapes_and_contents()])
def test_degenerate_images_round_trip_exactly(tmp_path, name, arr):
    path = tmp_path / f"{name}.tif"
    write_tiff(path, arr, 0.93)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        (m,) = read_micrographs(path)
    assert len(caught) == 0, [str(w.message) for w in caught]
    assert m.data.shape == arr.shape and m.data.dtype == arr.dtype
    np.testing.assert_array_equal(m.data, arr)
    assert m.px_um == pytest.approx(0.93, rel=1e-9)
    assert m.warnings == []


def test_nan_and_inf_pixels_are_read_as_stored(tmp_path):
    """The reader keeps the values; refusing or masking them is the segmentation's job."""
    arr = np.ones((16, 16), np.float32)
    arr[3, 4], arr[5, 6], arr[7, 8] = np.nan, np.inf, -np.inf
    tifffile.imwrite(tmp_path / "nan.tif", arr)
    (m,) = read_micrographs(tmp_path / "nan.tif", px_um=1.0)
    assert np.isnan(m.data[3, 4]) and np.isposinf(m.data[5, 6]) and np.isneginf(m.data[7, 8])



def test_write_tiff_refuses_nan(tmp_path):
    arr = np.ones((4, 4), np.float32)
    arr[0, 0] = np.nan
    with pytest.raises(KatimageError, match="NaN"):
        write_tiff(tmp_path / "out.tif", arr, 1.0)
    assert not (tmp_path / "out.tif").exists()


@pytest.mark.parametrize("suffix", [".tif", ".png"])
def test_rgb_and_rgba_become_grey_with_a_note(tmp_path, suffix):
    rng = np.random.default_rng(1)
    for channels in (3, 4):
        arr = rng.integers(0, 256, (20, 30, channels)).astype(np.uint8)
        path = tmp_path / f"c{channels}{suffix}"
        if suffix == ".png":
            cv2.imwrite(str(path), arr)
        else:
            tifffile.imwrite(path, arr, photometric="rgb")
        (m,) = read_micrographs(path, px_um=1.0)
        assert m.data.shape == (20, 30) and m.data.dtype == np.uint8
        assert any("grey" in w for w in m.warnings)


def test_multipage_gives_one_micrograph_per_frame(tmp_path):
    stack = np.stack([np.full((10, 12), i, np.uint16) for i in range(5)])
    write_tiff(tmp_path / "mp.tif", stack, 1.05)
    frames = read_micrographs(tmp_path / "mp.tif")
    assert [int(f.data[0, 0]) for f in frames] == list(range(5))
    assert {f.name for f in frames} == {f"mp.tif[{i}]" for i in range(5)}


def _corrupt_files(tmp_path):
    good = tmp_path / "good.tif"
    write_tiff(good, np.arange(4000, dtype=np.uint16).reshape(40, 100), 1.0)
    raw = good.read_bytes()
    cases = {
        "empty.tif": b"",
        "header_only.tif": raw[:8],
        "truncated.tif": raw[: len(raw) // 2],
        "garbage.tif": b"II*\x00" + bytes(range(256)) * 4,
        "text.png": b"this is not a png",
        "zeros.bmp": bytes(100),
    }
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
    return list(cases)


def test_empty_and_corrupt_files_are_image_read_errors(tmp_path):
    for name in _corrupt_files(tmp_path):
        with pytest.raises(ImageReadError) as info:
            read_micrographs(tmp_path / name, px_um=1.0)
        msg = str(info.value)
        assert name in msg and "\n" not in msg, msg


def test_zero_size_tiff_and_unknown_suffix(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tifffile warns about writing a zero-size array
        tifffile.imwrite(tmp_path / "z.tif", np.zeros((0, 5), np.uint8))
    with pytest.raises(ImageReadError, match="z.tif"):
        read_micrographs(tmp_path / "z.tif", px_um=1.0)
    (tmp_path / "a.gif").write_bytes(b"GIF89a")
    with pytest.raises(ImageReadError, match="unsupported"):
        read_micrographs(tmp_path / "a.gif", px_um=1.0)
    with pytest.raises(ImageReadError, match="no such file"):
        read_micrographs(tmp_path / "missing.tif", px_um=1.0)


@pytest.mark.parametrize("px", [0.0, -1.0, math.nan, math.inf])
def test_invalid_pixel_size_is_a_calibration_error(tmp_path, px):
    write_tiff(tmp_path / "a.tif", np.zeros((4, 4), np.uint8), 1.0)
    with pytest.raises(KatimageError, match="px_um"):
        read_micrographs(tmp_path / "a.tif", px_um=px)
    with pytest.raises(KatimageError, match="px_um"):
        write_tiff(tmp_path / "b.tif", np.zeros((4, 4), np.uint8), px)
    assert not (tmp_path / "b.tif").exists()


def test_extreme_pixel_sizes_round_trip(tmp_path):
    for px in (1e-4, 1e4):
        write_tiff(tmp_path / "a.tif", np.zeros((4, 4), np.uint8), px)
        assert read_micrographs(tmp_path / "a.tif")[0].px_um == pytest.approx(px, rel=1e-6)


# ---------------------------------------------------------------- tables


def test_empty_table_round_trips(tmp_path):
    t = Table({"d_um": np.array([], float), "edge": np.array([], bool)})
    t.to_csv(tmp_path / "e.csv")
    back = read_csv(tmp_path / "e.csv", required=["d_um"])
    assert len(back) == 0 and back.columns == ["d_um", "edge"]
    assert len(Table.concat([back, back])) == 0


def test_extreme_floats_and_awkward_strings_round_trip(tmp_path):
    t = Table(
        {
            "image": ["a,b.tif", 'q"uote.tif', "ünï.tif"],
            "d_um": [1e-300, 1.7e308, 0.1],
        }
    )
    t.to_csv(tmp_path / "x.csv")
    back = read_csv(tmp_path / "x.csv")
    assert list(back["image"]) == list(t["image"])
    np.testing.assert_allclose(back["d_um"], t["d_um"], rtol=1e-9)



def test_float_column_of_whole_numbers_stays_float(tmp_path):
    Table({"d_um": [1.0, 2.0]}).to_csv(tmp_path / "w.csv")
    assert read_csv(tmp_path / "w.csv")["d_um"].dtype.kind == "f"


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_tables_never_store_nan_or_inf(tmp_path, bad):
    with pytest.raises(InputError, match="d_um"):
        Table({"d_um": [1.0, bad]}).to_csv(tmp_path / "n.csv")
    assert not (tmp_path / "n.csv").exists()
    text = "nan" if np.isnan(bad) else ("inf" if bad > 0 else "-inf")
    (tmp_path / "in.csv").write_text(f"d_um\n1.0\n{text}\n")
    with pytest.raises(InputError, match="in.csv"):
        read_csv(tmp_path / "in.csv")


def test_broken_csv_files_are_input_errors(tmp_path):
    cases = {"empty.csv": b"", "binary.csv": b"\xff\xfe\x00\x01", "ragged.csv": b"a,b\n1,2\n3\n"}
    for name, content in cases.items():
        (tmp_path / name).write_bytes(content)
        with pytest.raises(InputError, match=name):
            read_csv(tmp_path / name)


# ---------------------------------------------------------------- every registered plugin


def _all_plugins():
    out = []
    for kind in registry.KINDS:
        try:
            plugins = registry.available(kind)
        except ModuleNotFoundError:  # a built-in module not written yet
            registry._LOADED.discard(kind)
            continue
        out += [(kind, name, cls) for name, cls in plugins.items()]
    return out


def test_every_plugin_builds_round_trips_and_refuses_non_finite_numbers():
    plugins = _all_plugins()
    if not plugins:
        pytest.skip("no built-in plugins registered yet")
    for kind, name, cls in plugins:
        specs = cls.param_specs()
        if any(s.required for s in specs):
            continue
        p = cls()
        back = registry.create(kind, loads_toml(dumps_toml(p.to_dict())))
        assert back == p, (kind, name)
        for s in specs:
            if registry._origin(s.type) is float:
                for bad in (math.nan, math.inf):
                    with pytest.raises(ConfigError, match=s.name):
                        cls(**{s.name: bad})
