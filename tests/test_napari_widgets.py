"""napari widgets with a real viewer (headless under Xvfb via pytest-xvfb): segmentation
equals ``katimage measure``, pipelines round-trip to the batch, RICM a0 on a synthetic
contact, the PSD / d_C dock equals the batch's detect(), and the labels are drawn."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("napari", reason="the napari extra is not installed (pip install katimage[test])")

from _napari_helpers import open_layer as _open  # noqa: E402
from _napari_helpers import run_and_wait as _run  # noqa: E402
from _napari_helpers import wait_idle as _wait  # noqa: E402
from katimage.imageio import read_micrographs, write_tiff  # noqa: E402
from katimage.table import read_csv  # noqa: E402

pytestmark = pytest.mark.napari


@pytest.fixture(scope="module")
def field_tif(tmp_path_factory):
    """The napari sample KAT field written as an ImageJ-calibrated TIFF (and its truth)."""
    from katimage.napari._sample_data import kat_field

    [(image, kwargs, _)] = kat_field()
    path = tmp_path_factory.mktemp("field") / "field.tif"
    write_tiff(path, image, kwargs["metadata"]["px_um"])
    return path


def _feats(layer):
    """The particle rows of a Labels layer's features (row k = label value k; row 0 is background)."""
    feats = layer.features
    assert feats["flag"].isna()[0] and np.isnan(feats["d_um"][0])  # background: empty
    return feats.iloc[1:].reset_index(drop=True)


def _same_column(a, b, name):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape, name
    if b.dtype == object and a.dtype.kind in "iub":
        b = b.astype(a.dtype)
    if a.dtype.kind == "f" or b.dtype.kind == "f":
        np.testing.assert_allclose(b.astype(float), a.astype(float), rtol=1e-9, atol=1e-12, err_msg=name)
    else:
        assert (a.astype(str) == b.astype(str)).all(), name


def test_segmentation_widget_equals_katimage_measure(make_napari_viewer, field_tif, tmp_path, qtbot):
    from katimage.cli.main import main
    from katimage.napari._segment_widget import SegmentationWidget
    from katimage.segment import default_pipeline

    viewer = make_napari_viewer()
    image_layer = _open(viewer, field_tif)
    widget = SegmentationWidget(viewer)
    viewer.window.add_dock_widget(widget)
    labels_layer = _run(qtbot, widget)
    assert labels_layer is not None and labels_layer.name == "field particles", widget.status.value

    csv = tmp_path / "particles.csv"
    assert main(["measure", str(field_tif), "--csv", str(csv)]) == 0
    measured = read_csv(csv)
    feats = _feats(labels_layer)
    assert len(measured) > 30 and len(feats) == len(measured)
    for name in measured.columns:  # column by column, every column of the CLI's table
        _same_column(measured[name], feats[name].to_numpy(), name)
    # napari maps label value k to features row k: no "index" column next to napari's "Index"
    assert "index" not in labels_layer.features.columns
    np.testing.assert_array_equal(np.arange(1, len(feats) + 1), measured["label"])

    # the labels are the pipeline's, and each row's area is its label's pixel count
    mg = read_micrographs(field_tif)[0]
    ref = default_pipeline().run(mg.data, mg.px_um, name=mg.name)
    np.testing.assert_array_equal(labels_layer.data, ref.labels)
    counts = np.bincount(labels_layer.data.ravel())[measured["label"]]
    np.testing.assert_allclose(counts * mg.px_um**2, measured["area_um2"], rtol=1e-9)
    # scaled in um like the image
    np.testing.assert_allclose(labels_layer.scale, image_layer.scale)
    np.testing.assert_allclose(labels_layer.scale, (1.05, 1.05))

    # flags: every flag colour appears; clicking a particle shows its row
    flags = set(feats["flag"])
    assert {"accepted", "edge"} <= flags, flags
    k = int(measured["label"][np.argmax(measured["d_um"])])
    text = widget.show_particle(labels_layer, k)
    assert f"label = {k}" in text and f"d_um = {measured['d_um'].max():.6g}" in text
    assert widget.row.value.endswith(text) and labels_layer.selected_label == k
    assert "field.tif" in widget.status.value  # the status names the image


def test_unresolved_particles_are_flagged_and_coloured(make_napari_viewer, field_tif, qtbot):
    from katimage.overlay import FLAG_COLOURS
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer()
    _open(viewer, field_tif)
    widget = SegmentationWidget(viewer)
    stages = widget.pipeline_dict()["stages"]
    stages[-1] = {**stages[-1], "min_px_per_d": 20.0}  # more particles below the resolution rule
    widget.set_pipeline({"stages": stages})
    layer = _run(qtbot, widget)
    feats = _feats(layer)
    unresolved = feats["px_per_d"].to_numpy() < 20.0
    assert unresolved.any()
    expected = np.where(feats["edge"], "edge", np.where(unresolved, "unresolved", "accepted"))
    assert (feats["flag"].to_numpy() == expected).all()
    lab = int(feats["label"][np.flatnonzero(expected == "unresolved")[0]])
    np.testing.assert_allclose(layer.colormap.map(lab)[:3], FLAG_COLOURS["unresolved"], atol=1e-6)
    assert "unresolved" in widget.status.value
    # the legend names each flag colour with its count
    n_unres = int(unresolved[~feats["edge"].to_numpy(bool)].sum())
    assert f"unresolved ({n_unres})" in widget.legend.value and "accepted (" in widget.legend.value


def test_pipeline_saved_by_the_widget_runs_in_the_batch(make_napari_viewer, field_tif, tmp_path):
    from katimage.batch.experiment import load_experiment
    from katimage.batch.runner import _resolve_pipeline
    from katimage.napari._segment_widget import SegmentationWidget
    from katimage.segment import Pipeline

    viewer = make_napari_viewer()
    widget = SegmentationWidget(viewer)
    widget.add_stage("median")  # goes among the filters, before the threshold
    names = [s["use"] for s in widget.pipeline_dict()["stages"]]
    assert names.index("median") < names.index("valley")
    row = widget.stages_box[names.index("gaussian")]
    row.form["sigma_px"].value = 1.5
    pipe_file = tmp_path / "exp" / "pipeline.toml"
    (tmp_path / "exp" / "before").mkdir(parents=True)
    (tmp_path / "exp" / "after").mkdir()
    for sub in ("before", "after"):
        (tmp_path / "exp" / sub / "field.tif").write_bytes(field_tif.read_bytes())
    widget.save_pipeline(pipe_file)
    assert "saved" in widget.status.value, widget.status.value
    (tmp_path / "exp" / "kat.toml").write_text(
        '[particle]\nmaterial = "316L"\n[substrate]\nmaterial = "UPVC"\n[before]\nimages = "before"\n'
        '[[impact]]\nname = "A"\nvelocity_m_s = 1.4\nimages = "after"\n[pipeline]\nfile = "pipeline.toml"\n'
    )
    batch_pipe = _resolve_pipeline(load_experiment(tmp_path / "exp"))
    assert batch_pipe == widget.pipeline()
    assert batch_pipe.stages[names.index("gaussian")].sigma_px == 1.5
    assert Pipeline.from_toml(pipe_file) == widget.pipeline()

    # and back: a fresh widget loads the file into its forms
    other = SegmentationWidget(viewer)
    other.load_pipeline(pipe_file)
    assert other.pipeline() == widget.pipeline()


def test_large_image_previews_the_tile_in_view_and_says_so(make_napari_viewer, tmp_path, qtbot):
    from katimage.napari import _segment_widget as sw

    img = np.full((1300, 1200), 200, np.uint8)
    yy, xx = np.mgrid[:1300, :1200]
    for cy in range(60, 1300, 120):
        for cx in range(60, 1200, 120):
            img[(yy - cy) ** 2 + (xx - cx) ** 2 <= 20**2] = 50
    path = tmp_path / "big.tif"
    write_tiff(path, img, 0.5)
    viewer = make_napari_viewer()
    _open(viewer, path)
    widget = sw.SegmentationWidget(viewer)
    layer = _run(qtbot, widget, "preview")
    assert layer is not None and layer.metadata["preview"] and layer.name == "big preview"
    assert layer.data.shape == (sw.PREVIEW_MAX_PX, sw.PREVIEW_MAX_PX)
    assert "preview of the tile" in widget.status.value
    # the tile sits where it belongs: its translate is its offset in um
    (r0, c0) = np.asarray(layer.translate) / 0.5
    assert (r0, c0) == (round(r0), round(c0))
    from katimage.segment import default_pipeline

    tile = img[int(r0):int(r0) + 1024, int(c0):int(c0) + 1024]
    np.testing.assert_array_equal(layer.data, default_pipeline().run(tile, 0.5).labels)
    full = _run(qtbot, widget)
    assert full.data.shape == img.shape and not full.metadata["preview"] and full.name == "big particles"
    # fault 7: a later preview goes to its own layer, never over the whole-image result
    whole = full.data.copy()
    again = _run(qtbot, widget, "preview")
    assert again is layer and again.metadata["preview"]
    assert viewer.layers["big particles"] is full and not full.metadata["preview"]
    np.testing.assert_array_equal(full.data, whole)


def test_live_preview_is_debounced(make_napari_viewer, field_tif, qtbot):
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer()
    _open(viewer, field_tif)
    widget = SegmentationWidget(viewer)
    calls = []
    widget._timer.timeout.connect(lambda: calls.append(1))
    widget.live.value = True
    for s in (1.1, 1.2, 1.3):  # three quick edits -> one preview
        widget.stages_box[1].form["sigma_px"].value = s  # the default's gaussian (after flatfield)
    qtbot.waitUntil(lambda: bool(calls), timeout=3000)
    qtbot.wait(100)
    assert calls == [1]
    _wait(qtbot, widget)
    assert "field preview" in viewer.layers and "field particles" not in viewer.layers


def test_screenshot_shows_the_labels(make_napari_viewer, field_tif, qtbot):
    """The labels are drawn: a share of the canvas carries the flag colours."""
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer(show=True)
    image_layer = _open(viewer, field_tif)
    widget = SegmentationWidget(viewer)
    labels = _run(qtbot, widget)
    viewer.reset_view()
    before = viewer.screenshot(canvas_only=True)
    labels.visible = False
    without = viewer.screenshot(canvas_only=True)
    labels.visible = True

    def coloured(shot):
        rgb = shot[..., :3].astype(int)
        return (rgb.max(-1) - rgb.min(-1)) > 60  # saturated pixels: grey image has none

    share = coloured(before).mean()
    image_px = np.prod(image_layer.data.shape)
    label_share = np.count_nonzero(labels.data) / image_px
    drawn = (before[..., :3] > 0).any(-1).mean()  # canvas share covered by the image
    assert coloured(without).mean() < 0.001
    assert share > 0.5 * label_share * drawn, (share, label_share, drawn)


def test_sample_data_opens_from_the_menu_contributions(make_napari_viewer):
    viewer = make_napari_viewer()
    layers = viewer.open_sample("katimage", "kat_field")
    assert layers[0].metadata["px_um"] == 1.05
    np.testing.assert_allclose(layers[0].scale, (1.05, 1.05))
    assert len(layers[0].metadata["truth"]) > 0


def test_ricm_widget_measures_a_synthetic_contact(make_napari_viewer, tmp_path, qtbot):
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.ricm.measure import measure_contacts

    viewer = make_napari_viewer()
    [image_layer] = viewer.open_sample("katimage", "ricm_contact")
    truth = image_layer.metadata["truth"]
    widget = RicmWidget(viewer)
    viewer.window.add_dock_widget(widget)
    widget.R_um.value = float(truth["R_um"][0])
    _run(qtbot, widget, "measure")
    table = widget.table
    assert table is not None, widget.status.value
    assert len(table) == 1 and table["status"][0] == "ok"
    a0, a0_true = float(table["a0_um"][0]), float(truth["a0_um"][0])
    assert abs(a0 / a0_true - 1) <= 0.03, (a0, a0_true)
    gamma_true = float(truth["gamma_J_m2"][0])
    assert abs(table["gamma_J_m2"][0] / gamma_true - 1) <= 3 * 0.03
    # the very same numbers as the API behind `katimage contact`
    api = measure_contacts(image_layer.data, 0.1, R_um=25.0, pair=widget.materials.pair(), optics=widget.optics(),
                           method="jkr_fit", image_name=table["image"][0])
    for name in ("a0_um", "a0_err_um", "gamma_J_m2", "y_um", "x_um"):
        np.testing.assert_allclose(table[name], api[name], rtol=1e-12, err_msg=name)

    # overlay: one closed polygon, centred on the contact, its vertices at radius a0, in the image's um scale
    from katimage.napari._ricm import OUTLINE_SEGMENTS

    edges = viewer.layers["synthetic RICM contact contacts"]
    assert edges.data.shape == (OUTLINE_SEGMENTS, 2, 2)
    np.testing.assert_allclose(edges.scale, (0.1, 0.1))
    start, step = edges.data[:, 0], edges.data[:, 1]
    np.testing.assert_allclose(start + step, np.roll(start, -1, axis=0), atol=1e-4)  # closed, segment to segment
    centre_um = (start.mean(0) + 0.5) * 0.1
    np.testing.assert_allclose(centre_um, (truth["y_um"][0], truth["x_um"][0]), atol=0.02)
    np.testing.assert_allclose(np.hypot(*(start - start.mean(0)).T) * 0.1, a0, rtol=1e-5)  # napari stores float32
    # radial profile plotted with a0 marked
    ax = widget.plot.figure.axes[0]
    assert any(abs(line.get_xdata()[0] - a0) < 1e-12 for line in ax.lines if len(line.get_xdata()) == 2)

    # accept / reject by hand, then export
    assert widget.accepted.tolist() == [True]
    assert "Gamma =" in widget.status.value and "synthetic RICM contact" in widget.status.value
    widget.set_accepted(0, False)
    assert widget.accepted.tolist() == [False] and "No accepted contact: no Gamma" in widget.status.value
    widget.set_accepted(0, True)
    out = tmp_path / "contacts.csv"
    widget.export(out)
    back = read_csv(out)
    assert back["accepted"].tolist() == [True]
    np.testing.assert_allclose(back["a0_um"], table["a0_um"], rtol=1e-9)


def _field(tmp_path, name, seed, max_um=None):
    """A rendered particle field (the sample scene with another seed / a truncated size range)."""
    from katimage.napari._sample_data import kat_field_tiff

    return kat_field_tiff(tmp_path / f"{name}.tif", seed=seed, count=120, max_um=max_um)


def test_dc_widget_gives_the_numbers_of_katimage_dc(make_napari_viewer, tmp_path, capsys, qtbot):
    import json

    from katimage.cli.main import main
    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer()
    seg = SegmentationWidget(viewer)
    before = [_field(tmp_path, f"b{i}", 11 + i) for i in range(2)]
    after = [_field(tmp_path, f"a{i}", 21 + i, max_um=24.0) for i in range(2)]
    layers = {}
    for p in before + after:
        _open(viewer, p)
        seg.source.layer_box.value = viewer.layers[p.stem]
        layers[p.stem] = _run(qtbot, seg)
    (tmp_path / "after").mkdir()
    for i, p in enumerate(after):  # the after set as a folder of `katimage measure` CSVs
        assert main(["measure", str(p), "--csv", str(tmp_path / "after" / f"a{i}.csv")]) == 0
    assert main(["measure", *map(str, before), "--csv", str(tmp_path / "before.csv")]) == 0
    assert main(["measure", *map(str, after), "--csv", str(tmp_path / "after.csv")]) == 0

    dock = DcWidget(viewer)
    dock.before.layers.value = [layers["b0"], layers["b1"]]
    dock.after.kind.value = "folder"
    dock.after.folder.value = tmp_path / "after"
    dock.velocity.value = 1.4
    dock.estimator_box.value = "removal_50"
    _run(qtbot, dock, "compute")
    res = dock.result
    assert res is not None, dock.result_box.value
    capsys.readouterr()
    assert main(["dc", str(tmp_path / "before.csv"), str(tmp_path / "after.csv"),
                 "--velocity", "1.4", "--particle", "316L", "--substrate", "UPVC", "--estimator", "removal_50",
                 "--json"]) in (0, 1)
    cli = json.loads(capsys.readouterr().out)
    # the after scenes hold as many particles as the before ones, all under 24 um: more small
    # particles per area after than before, which the d_C checks name (status "warning")
    assert res.status == cli["status"] and res.status in ("ok", "warning"), dock.result_box.value
    assert [f.code for f in res.findings] == [f["code"] for f in cli["findings"]]
    if res.ok:
        assert res.d_c_um == pytest.approx(cli["d_c_um"], rel=1e-9)
        assert res.gamma_J_m2 == pytest.approx(cli["gamma_J_m2"], rel=1e-9)
        assert "d_C =" in dock.result_box.value and "Gamma =" in dock.result_box.value
    assert (res.n_before, res.n_after) == (cli["n_before"], cli["n_after"])
    assert len(dock.plot.figure.axes) == 2 and dock.plot.figure.axes[0].lines
    _figure_fits(dock.plot)


def _figure_fits(box):
    """Every title inside the figure, no legend over the curves of its axes, and the picture
    as wide as its box (drawn for the dock's width, never wider)."""
    fig = box.figure
    fig.canvas.draw()
    assert (box._pixmap.width(), box._pixmap.height()) == (round(fig.bbox.width), round(fig.bbox.height))
    shown = box.picture.pixmap()
    assert shown.width() <= box.width_px(), (shown.width(), box.width_px())  # never cut at the right
    renderer = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    for ax in fig.axes:
        t = ax.title.get_window_extent(renderer)
        assert not ax.get_title() or t.x0 >= -1 and t.x1 <= W + 1 and t.y1 <= H + 1, ("title clipped", ax.get_title(), t, W, H)
        legend = ax.get_legend()
        if legend is not None:
            lb, ab = legend.get_window_extent(renderer), ax.get_window_extent(renderer)
            assert lb.x0 >= ab.x1 - 1 or lb.y1 <= ab.y0 + 1, ("legend over the axes", lb, ab)
            assert lb.x1 <= W + 1, ("legend clipped", lb, W)
