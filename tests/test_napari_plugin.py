"""napari plugin: manifest, reader and the forms generated from plugin parameters."""

from __future__ import annotations

import subprocess
import sys
import warnings
from dataclasses import MISSING
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("napari", reason="the napari extra is not installed (pip install katimage[test])")

from katimage.imageio import write_tiff  # noqa: E402
from katimage.napari._reader import get_reader  # noqa: E402
from katimage.registry import KINDS, ParamSpec, available  # noqa: E402

MANIFEST = Path(__file__).resolve().parents[1] / "katimage" / "napari" / "napari.yaml"


# -- manifest ------------------------------------------------------------------
def test_npe2_validate_with_imports():
    """`npe2 validate --imports` imports every python_name of the manifest."""
    proc = subprocess.run(
        [sys.executable, "-m", "npe2", "validate", str(MANIFEST), "--imports"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "valid" in proc.stdout.lower()


def test_manifest_is_the_installed_entry_point():
    from importlib.metadata import entry_points

    eps = [ep for ep in entry_points(group="napari.manifest") if ep.name == "katimage"]
    assert [ep.value for ep in eps] == ["katimage.napari:napari.yaml"]


# -- reader (no viewer needed) ---------------------------------------------------
def _calibrated_tiff(tmp_path, px_um=0.37, shape=(40, 52)):
    img = (np.arange(np.prod(shape)) % 251).astype(np.uint8).reshape(shape)
    path = tmp_path / "cal.tif"
    write_tiff(path, img, px_um)
    return path, img


def test_reader_keeps_imagej_calibration(tmp_path):
    path, img = _calibrated_tiff(tmp_path)
    reader = get_reader(str(path))
    assert callable(reader)
    [(data, kwargs, kind)] = reader(str(path))
    assert kind == "image"
    np.testing.assert_array_equal(data, img)
    assert kwargs["scale"] == pytest.approx((0.37, 0.37), rel=1e-12)
    assert kwargs["units"] == ("um", "um")
    assert kwargs["metadata"]["px_um"] == pytest.approx(0.37, rel=1e-12)
    assert kwargs["metadata"]["calibration_source"] == "ImageJ"


def test_reader_keeps_ome_calibration(tmp_path):
    import tifffile

    path = tmp_path / "ome.ome.tif"
    tifffile.imwrite(path, np.zeros((16, 20), np.uint16), ome=True,
                     metadata={"PhysicalSizeX": 250.0, "PhysicalSizeXUnit": "nm",
                               "PhysicalSizeY": 250.0, "PhysicalSizeYUnit": "nm"})
    [(_, kwargs, _)] = get_reader(str(path))(str(path))
    assert kwargs["scale"] == pytest.approx((0.25, 0.25), rel=1e-12)
    assert kwargs["metadata"]["calibration_source"] == "OME"


def test_reader_multipage_stack_has_frame_axis(tmp_path):
    path = tmp_path / "stack.tif"
    write_tiff(path, np.zeros((3, 10, 12), np.uint8), 1.05)
    [(data, kwargs, _)] = get_reader(str(path))(str(path))
    assert data.shape == (3, 10, 12)
    assert kwargs["scale"] == pytest.approx((1.0, 1.05, 1.05))


def test_reader_uncalibrated_png_opens_in_pixels_with_a_warning(tmp_path):
    import cv2

    path = tmp_path / "plain.png"
    cv2.imwrite(str(path), np.full((8, 9), 7, np.uint8))
    reader = get_reader(str(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        [(data, kwargs, _)] = reader(str(path))
    assert data.shape == (8, 9)
    assert kwargs["scale"] == (1.0, 1.0) and kwargs["units"] == ("pixel", "pixel")
    assert kwargs["metadata"]["px_um"] is None
    assert any("px_um" in str(w.message) for w in caught)


@pytest.mark.parametrize("make", ["corrupt", "empty", "folder", "other_suffix", "list", "missing", "3d"])
def test_reader_returns_none_and_never_raises(tmp_path, make):
    target = tmp_path / "x.tif"
    if make == "corrupt":
        target.write_bytes(b"II*\x00garbage")
    elif make == "empty":
        target.write_bytes(b"")
    elif make == "folder":
        target = tmp_path / "dir.tif"
        target.mkdir()
    elif make == "other_suffix":
        target = tmp_path / "x.czi"
        target.write_bytes(b"data")
    elif make == "3d":
        import tifffile

        tifffile.imwrite(target, np.zeros((4, 5, 6), np.uint8), imagej=True, metadata={"axes": "ZYX"})
    arg = [str(target)] if make == "list" else str(target)
    assert get_reader(arg) is None


def test_viewer_opens_calibrated_tiff_with_um_scale(make_napari_viewer, tmp_path):
    path, img = _calibrated_tiff(tmp_path, px_um=0.93)
    viewer = make_napari_viewer()
    [layer] = viewer.open(str(path), plugin="katimage")
    np.testing.assert_allclose(layer.scale, (0.93, 0.93), rtol=1e-12)
    assert [str(u) for u in layer.units] == ["micrometer", "micrometer"]
    assert layer.metadata["px_um"] == pytest.approx(0.93)
    np.testing.assert_array_equal(layer.data, img)


# -- forms from param_specs -------------------------------------------------------
def test_widget_options_pure():
    from katimage.napari._forms import decimals_for, parse_list, widget_options

    kind, o = widget_options(ParamSpec("sigma_px", float, 1.5, unit="px", min=0.0, max=20.0, help="blur"))
    assert kind == "FloatSpinBox"
    assert (o["min"], o["max"], o["value"], o["suffix"], o["tooltip"]) == (0.0, 20.0, 1.5, " px", "blur [px]")
    kind, o = widget_options(ParamSpec("block_px", int, 51, unit="px", min=3))
    assert kind == "SpinBox" and o["min"] == 3 and o["value"] == 51
    kind, o = widget_options(ParamSpec("polarity", str, "auto", choices=("auto", "dark", "bright")))
    assert kind == "ComboBox" and o["choices"] == ["auto", "dark", "bright"] and o["value"] == "auto"
    assert widget_options(ParamSpec("fill_holes", bool, True))[0] == "CheckBox"
    kind, o = widget_options(ParamSpec("edges_um", tuple[float, ...], (1.0, 2.5)))
    assert kind == "LineEdit" and parse_list(o["value"]) == (1.0, 2.5)
    # decimals keep a default exactly (a rounded default would be another pipeline)
    assert round(0.0125, decimals_for(0.0125, 0.001)) == 0.0125
    assert decimals_for(1.0, 0.1) == 2


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_every_registered_plugin_gets_a_form_that_round_trips(qtbot, kind):
    """Form of each plugin with its defaults rebuilds the very same plugin via registry.create."""
    from katimage.napari._forms import PluginForm

    try:
        plugins = available(kind)
    except ModuleNotFoundError as exc:  # pragma: no cover - only while a built-in module is missing
        pytest.fail(f"built-in {kind} plugins are not importable: {exc}")
    assert plugins, f"no {kind} plugins registered"
    for name, cls in plugins.items():
        form = PluginForm(kind, name)
        required = [s for s in cls.param_specs() if s.default is MISSING]
        if required:
            continue
        assert form.plugin() == cls(), name
        assert form.to_dict() == cls().to_dict(), name


def test_form_edit_changes_the_plugin_and_validates(qtbot):
    from katimage.errors import ConfigError
    from katimage.napari._forms import PluginForm

    specs = {s.name: s for s in available("stage")["gaussian"].param_specs()}
    assert "sigma_px" in specs
    form = PluginForm("stage", "gaussian", {"sigma_px": 2.25})
    assert form.plugin().sigma_px == 2.25
    seen = []
    form.changed.connect(lambda *_: seen.append(1))
    form["sigma_px"].value = 0.75
    assert form.plugin().sigma_px == 0.75 and seen
    with pytest.raises(ConfigError, match="no parameter"):
        PluginForm("stage", "gaussian", {"sigma_um": 1.0})
