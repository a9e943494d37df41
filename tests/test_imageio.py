"""Calibrated reading and writing: ImageJ, OME, TIFF resolution units, formats, errors."""

import numpy as np
import pytest
import tifffile

from katimage.errors import CalibrationError, ImageReadError
from katimage.imageio import atomic_write, read_calibration, read_micrographs, write_tiff


@pytest.fixture
def img():
    return (np.arange(40 * 50) % 251).astype(np.uint8).reshape(40, 50)


def test_imagej_round_trip_1e9(tmp_path, img):
    for px in (0.93, 1.05, 0.1, 0.0451):
        write_tiff(tmp_path / "a.tif", img, px)
        m = read_micrographs(tmp_path / "a.tif")[0]
        assert m.px_um == pytest.approx(px, rel=1e-9) and m.calibration_source == "ImageJ"
        np.testing.assert_array_equal(m.data, img)
        with tifffile.TiffFile(tmp_path / "a.tif") as tif:  # tifffile reads it too
            num, den = tif.pages[0].tags["XResolution"].value
            assert den / num == pytest.approx(px, rel=1e-9)
            assert tif.imagej_metadata["unit"] == "um"


def test_ome_calibration(tmp_path, img):
    tifffile.imwrite(tmp_path / "o.ome.tif", img, metadata={"PhysicalSizeX": 0.25, "PhysicalSizeXUnit": "nm"})
    px, src, _ = read_calibration(tmp_path / "o.ome.tif")
    assert src == "OME" and px == pytest.approx(0.25e-3)


def test_resolution_unit_cm_and_default_dpi(tmp_path, img):
    tifffile.imwrite(tmp_path / "cm.tif", img, resolution=(10000 / 0.5, 10000 / 0.5), resolutionunit="CENTIMETER")
    assert read_calibration(tmp_path / "cm.tif")[0] == pytest.approx(0.5)
    tifffile.imwrite(tmp_path / "dpi.tif", img, resolution=(72, 72), resolutionunit="INCH")
    px, _, notes = read_calibration(tmp_path / "dpi.tif")
    assert px is None and "72 dpi" in notes[0]
    with pytest.raises(CalibrationError, match="dpi.tif.*--px-um"):
        read_micrographs(tmp_path / "dpi.tif")


def test_override_and_missing_calibration(tmp_path, img):
    tifffile.imwrite(tmp_path / "n.tif", img)
    with pytest.raises(CalibrationError, match=r"n\.tif: no pixel size.*--px-um.*px_um"):
        read_micrographs(tmp_path / "n.tif")
    m = read_micrographs(tmp_path / "n.tif", px_um=2.0)[0]
    assert m.px_um == 2.0 and m.calibration_source == "override"
    with pytest.raises(CalibrationError, match="px_um"):
        read_micrographs(tmp_path / "n.tif", px_um=0.0)


def test_multipage_frames_and_zstack(tmp_path, img):
    write_tiff(tmp_path / "s.tif", np.stack([img, img + 1]), 1.0)
    frames = read_micrographs(tmp_path / "s.tif")
    assert [f.name for f in frames] == ["s.tif[0]", "s.tif[1]"]
    tifffile.imwrite(tmp_path / "z.tif", np.stack([img] * 3), imagej=True, metadata={"axes": "ZYX"})
    with pytest.raises(ImageReadError, match="z-stack"):
        read_micrographs(tmp_path / "z.tif", px_um=1)


def test_rgb_png_and_bad_files(tmp_path, img):
    import cv2

    rgb = np.dstack([img, img, img])
    cv2.imwrite(str(tmp_path / "c.png"), rgb)
    m = read_micrographs(tmp_path / "c.png", px_um=1.0)[0]
    assert m.data.shape == img.shape and "grey" in m.warnings[0]
    np.testing.assert_array_equal(m.data, img)
    (tmp_path / "empty.tif").write_bytes(b"")
    with pytest.raises(ImageReadError, match="empty"):
        read_micrographs(tmp_path / "empty.tif", px_um=1)
    (tmp_path / "bad.tif").write_bytes(b"II*\x00garbage" * 10)
    with pytest.raises(ImageReadError, match="bad.tif"):
        read_micrographs(tmp_path / "bad.tif", px_um=1)
    (tmp_path / "x.gif").write_bytes(b"GIF89a")
    with pytest.raises(ImageReadError, match="unsupported"):
        read_micrographs(tmp_path / "x.gif", px_um=1)


def test_atomic_write_leaves_nothing_on_error(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError):
        with atomic_write(target) as fh:
            fh.write("half")
            raise RuntimeError("boom")
    assert not target.exists() and list(tmp_path.iterdir()) == []


def test_palette_stack_is_streamed_page_by_page_with_the_budget_per_frame(tmp_path, monkeypatch):
    # the ISO TR 19672 stacks are palette TIFFs: they must be read frame by frame, not refused
    # by the whole-file pixel budget, and converted as read_micrographs converts them
    from katimage.imageio import iter_micrographs

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (3, 40, 50), dtype=np.uint8)
    levels = np.arange(256, dtype=np.uint16)[::-1] * 257  # a grey palette (inverted)
    path = tmp_path / "stack.tif"
    tifffile.imwrite(path, frames, photometric="palette", colormap=np.stack([levels] * 3))
    whole = read_micrographs(path, px_um=1.0)
    monkeypatch.setenv("KATIMAGE_MAX_PIXELS", str(2 * 40 * 50))  # one frame fits, the stack does not
    with pytest.raises(ImageReadError, match="pixel budget"):
        read_micrographs(path, px_um=1.0)
    got = list(iter_micrographs(path, px_um=1.0))
    assert len(got) == 3
    for g, w, f in zip(got, whole, frames):
        assert np.array_equal(g.data, w.data) and g.warnings == w.warnings
        assert np.array_equal(g.data, 255 - f)  # the palette's grey levels, not the indices
