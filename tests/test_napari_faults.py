"""The faults of issue 18, each driven as a user would in a visible napari viewer (pytest-qt
under Xvfb): overlays tied to their image, the chosen image as the run's target, a
responsive event loop with cancel, a window that fits the screen, RICM summaries without
flagged contacts, stacks per frame, errors as notifications, and the smaller points."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("napari", reason="the napari extra is not installed (pip install katimage[test])")

from _napari_helpers import open_layer as _open  # noqa: E402
from _napari_helpers import run_and_wait as _run  # noqa: E402
from _napari_helpers import wait_idle as _wait  # noqa: E402
from katimage.imageio import write_tiff  # noqa: E402

pytestmark = pytest.mark.napari


# -- helpers ---------------------------------------------------------------------
def _discs(shape, n, r_px, seed, bright=200, dark=60, noise=8.0):
    """Dark discs at random places on a bright, noisy background (drawn here, not with katimage)."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, float(bright), np.float32)
    yy, xx = np.ogrid[: shape[0], : shape[1]]
    for y, x, r in zip(rng.uniform(0, shape[0], n), rng.uniform(0, shape[1], n), rng.uniform(*r_px, n)):
        y0, y1 = int(max(y - r - 1, 0)), int(min(y + r + 2, shape[0]))
        x0, x1 = int(max(x - r - 1, 0)), int(min(x + r + 2, shape[1]))
        disc = (yy[y0:y1] - y) ** 2 + (xx[:, x0:x1] - x) ** 2 <= r * r
        img[y0:y1, x0:x1][disc] = dark
    img += rng.normal(0.0, noise, shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture
def notes():
    """Every napari notification emitted during the test: (severity, message)."""
    from napari.utils.notifications import notification_manager

    got = []

    def keep(n):
        got.append((str(n.severity), str(n.message)))

    notification_manager.notification_ready.connect(keep)
    yield got
    notification_manager.notification_ready.disconnect(keep)


@pytest.fixture(scope="module")
def field_tif(tmp_path_factory):
    path = tmp_path_factory.mktemp("faults") / "field.tif"
    write_tiff(path, _discs((400, 420), 60, (6, 14), seed=1), 1.05)
    return path


# -- 1: overlays tied to their image -----------------------------------------------
def test_overlay_world_extent_equals_the_image_from_file_and_typed(make_napari_viewer, field_tif, tmp_path,
                                                                    qtbot, notes):
    import tifffile

    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer(show=True)
    image = _open(viewer, field_tif)
    image.translate = (12.6, -4.2)  # a layer moved in the world: the overlay follows it
    seg = SegmentationWidget(viewer)
    viewer.window.add_dock_widget(seg)
    out = _run(qtbot, seg)
    np.testing.assert_allclose(out.extent.world, image.extent.world, rtol=0, atol=1e-9)
    np.testing.assert_allclose(out.scale, (1.05, 1.05))

    # an uncalibrated TIFF opened by napari's own reader (scale 1, pixels), px_um typed
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, tifffile.imread(field_tif))
    raw = _open(viewer, plain, plugin="napari")
    assert seg.source.layer_box.value is raw and tuple(raw.scale) == (1.0, 1.0)
    seg.source.px_um.value = 1.05
    typed = _run(qtbot, seg)
    assert typed.name == "plain particles"
    np.testing.assert_allclose(raw.scale, (1.05, 1.05))  # the image is rescaled with its overlay
    np.testing.assert_allclose(typed.extent.world, raw.extent.world, rtol=0, atol=1e-9)
    assert [str(u) for u in raw.units] == ["micrometer", "micrometer"]
    # the same particles (the file's 1.05 is 1.05 to 15 digits: a pixel or two may differ)
    assert typed.data.max() == out.data.max() and np.mean(typed.data != out.data) < 1e-4

    # a typed px_um that disagrees with the file is refused, and says so
    seg.source.layer_box.value = image
    seg.source.px_um.value = 1.10
    before = out.data.copy()
    assert seg.run() is None
    assert "1.1" in seg.status.value and "1.05" in seg.status.value and "field.tif" in seg.status.value
    assert any(sev == "error" and "px_um" in msg for sev, msg in notes)
    np.testing.assert_allclose(image.scale, (1.05, 1.05))
    np.testing.assert_array_equal(out.data, before)

    # the RICM overlay too: same scale and translate as its image
    from katimage.napari._ricm import OUTLINE_SEGMENTS
    from katimage.napari._sample_data import ricm_contact

    [(data, kwargs, _)] = ricm_contact()
    ricm_image = viewer.add_image(data, **kwargs)
    ricm_image.translate = (3.0, 5.0)
    ricm = RicmWidget(viewer)
    ricm.source.layer_box.value = ricm_image
    _run(qtbot, ricm, "measure")
    edges = ricm.edges
    np.testing.assert_allclose(edges.scale, ricm_image.scale)
    np.testing.assert_allclose(edges.translate, ricm_image.translate)
    truth = ricm_image.metadata["truth"]
    centre_world = edges.data_to_world(edges.data[:OUTLINE_SEGMENTS, 0].mean(0))
    np.testing.assert_allclose(centre_world, ricm_image.data_to_world(
        (float(truth["y_um"][0]) / 0.1 - 0.5, float(truth["x_um"][0]) / 0.1 - 0.5)), atol=0.02)


# -- 2: the chosen image is the target -------------------------------------------
def test_rerun_targets_the_chosen_image_not_the_selected_layer(make_napari_viewer, field_tif, tmp_path, qtbot):
    from katimage.napari._segment_widget import SegmentationWidget

    other = tmp_path / "other.tif"
    write_tiff(other, _discs((300, 300), 30, (5, 10), seed=2), 0.8)
    viewer = make_napari_viewer(show=True)
    a = _open(viewer, field_tif)
    b = _open(viewer, other)
    seg = SegmentationWidget(viewer)
    assert seg.source.layer_box.value is b  # the image opened last is the choice, visibly
    seg.source.layer_box.value = a
    first = _run(qtbot, seg)
    assert first.name == "field particles" and seg.status.value.startswith("field.tif:")
    assert viewer.layers.selection.active is first  # napari selected the new labels layer
    second = _run(qtbot, seg)  # the re-run
    assert second is first and "other particles" not in viewer.layers
    viewer.layers.selection.active = b  # selecting another layer does not change the target
    _run(qtbot, seg)
    assert "other particles" not in viewer.layers and seg.status.value.startswith("field.tif:")
    seg.source.layer_box.value = b
    third = _run(qtbot, seg)
    assert third.name == "other particles" and seg.status.value.startswith("other.tif:")
    np.testing.assert_allclose(third.scale, (0.8, 0.8))
    assert viewer.layers["field particles"].metadata["image"] == "field.tif"


# -- 3: responsive, with progress and cancel --------------------------------------
def _napari_progress_bar(qtbot):
    """Show one of napari's own progress bars (what a run's progress costs napari)."""
    from napari.utils import progress

    with progress(total=2, desc="probe") as bar:
        bar.update(1)
        qtbot.wait(50)
        bar.update(1)


def _largest_gap(qtbot, start, done, tick_ms=10):
    """Largest interval between QTimer ticks (every ``tick_ms``) from ``start()`` until
    ``done()``: ``(wall [s], main-thread CPU [s], duration [s])``. The CPU figure is the
    work the main thread did without returning to the event loop; unlike the wall figure
    it does not grow when other processes take the cores."""
    from qtpy.QtCore import QTimer

    ticks, cpu = [], []

    def tick():
        ticks.append(time.perf_counter())
        cpu.append(time.thread_time())

    timer = QTimer()
    timer.setInterval(tick_ms)
    timer.timeout.connect(tick)
    timer.start()
    t0, c0 = time.perf_counter(), time.thread_time()
    start()
    qtbot.waitUntil(done, timeout=300_000)
    qtbot.wait(200)  # and the repaints that follow
    timer.stop()
    wall = np.diff([t0, *ticks, time.perf_counter()]).max()
    busy = np.diff([c0, *cpu, time.thread_time()]).max()
    return float(wall), float(busy), time.perf_counter() - t0


def test_3000px_run_keeps_the_event_loop_responsive_and_cancel_works(make_napari_viewer, qtbot):
    """The event loop never stops for more than 0.2 s during a run on a 3000 x 3000 px field
    of about 2000 particles, and cancel frees the widget at once without applying anything.

    Two figures per run: the largest wall-clock gap between 10 ms QTimer ticks, and the
    largest main-thread CPU time between two ticks (the work done without returning to the
    event loop). The CPU figure must stay under 0.2 s plus the largest of napari's own
    costs in one event-loop turn, measured in the same way in the same test: a refresh of
    the image layer (re-slice and repaint of the same 3000^2 canvas) and one of napari's
    progress bars, before the runs; for the first run, which creates the layer, also
    napari's ``add_labels`` of an empty layer of the same size, scale and units, measured
    after the runs (so that it warms nothing up for the first run). The re-run, into the
    same layer, gets no allowance for adding a layer. The wall figure is held to the same
    bounds unless the machine is overloaded (load average above 1.5 per core), where
    wall-clock gaps measure the other processes; it is printed either way.
    """
    import os

    from napari.utils import progress

    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer(show=True)
    img = _discs((3000, 3000), 2500, (6, 20), seed=3)
    image = viewer.add_image(img, name="big", scale=(0.5, 0.5), units=("um", "um"),
                             metadata={"px_um": 0.5, "calibration_source": "test"})
    seg = SegmentationWidget(viewer)
    viewer.window.add_dock_widget(seg)
    qtbot.wait(300)

    def napari_progress_bar():
        _napari_progress_bar(qtbot)

    base = [_largest_gap(qtbot, image.refresh, lambda: True), _largest_gap(qtbot, napari_progress_bar, lambda: True)]
    base_wall, base_cpu = max(b[0] for b in base), max(b[1] for b in base)

    def start():
        worker = seg.run()
        assert worker is not None and seg.busy
        assert not seg.run_button.enabled and seg.runner.cancel_button.enabled
        assert any(p.desc.startswith("segmenting big") for p in progress._all_instances)  # napari's progress

    first = _largest_gap(qtbot, start, lambda: not seg.busy)
    layer = viewer.layers["big particles"]
    n = int(layer.data.max())
    stages = seg.pipeline_dict()["stages"]
    stages[-1] = {**stages[-1], "min_px_per_d": 12.0}
    seg.set_pipeline({"stages": stages})
    rerun = _largest_gap(qtbot, start, lambda: not seg.busy)
    probe = []
    add = _largest_gap(qtbot, lambda: probe.append(viewer.add_labels(np.zeros(img.shape, np.uint16), name="probe",
                                                                     scale=(0.5, 0.5), units=("um", "um"))),
                       lambda: True)
    viewer.layers.remove(probe[0])
    load = os.getloadavg()[0] / (os.cpu_count() or 1)
    print(f"\n3000^2 px, {n} particles, load {load:.1f}/core: largest event-loop gap wall / main-thread CPU "
          f"{first[0] * 1000:.0f} / {first[1] * 1000:.0f} ms (first run, {first[2]:.1f} s), "
          f"{rerun[0] * 1000:.0f} / {rerun[1] * 1000:.0f} ms (re-run, {rerun[2]:.1f} s); napari alone: image "
          f"refresh or progress bar {base_wall * 1000:.0f} / {base_cpu * 1000:.0f} ms, add_labels (3000^2, empty) "
          f"{add[0] * 1000:.0f} / {add[1] * 1000:.0f} ms")
    assert n > 1500 and viewer.layers["big particles"] is layer
    assert layer.metadata["pipeline"]["stages"][-1]["min_px_per_d"] == 12.0
    assert seg.run_button.enabled and not seg.runner.cancel_button.enabled
    assert rerun[1] < 0.2 + base_cpu, (rerun, base_cpu)
    assert first[1] < 0.2 + max(base_cpu, add[1]), (first, base_cpu, add)
    if load <= 1.5:
        assert rerun[0] < 0.2 + base_wall, (rerun, base_wall)
        assert first[0] < 0.2 + max(base_wall, add[0]), (first, base_wall, add)

    # cancel: the widget is free at once and the run's result is never applied
    shown = layer.metadata["pipeline"]
    stages[-1] = {**stages[-1], "min_px_per_d": 30.0}
    seg.set_pipeline({"stages": stages})
    assert seg.run() is not None
    qtbot.wait(30)
    seg.runner.cancel_button.clicked()
    assert not seg.busy and seg.run_button.enabled and seg.status.value == "cancelled"
    _wait(qtbot, seg)
    qtbot.wait(200)
    assert viewer.layers["big particles"].metadata["pipeline"] == shown
    assert image.name == "big"


def test_ricm_fit_R_and_dc_from_folders_keep_the_event_loop_responsive(make_napari_viewer, tmp_path, qtbot):
    """RICM with fit_R and d_C from folders of images (the other two freezes of the issue)
    run in workers, their figures drawn there too: the main thread never works more than
    0.2 s without returning to the event loop (main-thread CPU between 10 ms QTimer ticks;
    the wall figure is printed, and held to the same bound on a machine that is not
    overloaded, on a second run where the first is over it), beyond what a napari progress
    bar costs by itself, measured in the same test. The RICM run is the first overlay of the
    viewer: its layer is created then."""
    import os

    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._sample_data import kat_field_tiff, ricm_contact

    viewer = make_napari_viewer(show=True)
    [(data, kwargs, _)] = ricm_contact()
    viewer.add_image(data, **kwargs)
    ricm = RicmWidget(viewer)
    viewer.window.add_dock_widget(ricm)
    qtbot.wait(200)

    def napari_progress_bar():
        _napari_progress_bar(qtbot)

    napari_wall, napari_cpu, _ = _largest_gap(qtbot, napari_progress_bar, lambda: True)
    ricm.method_form["fit_R"].value = True
    ricm_gap = _largest_gap(qtbot, ricm.measure, lambda: not ricm.busy)
    assert ricm.table is not None and len(ricm.table) == 1, ricm.status.value
    assert ricm.plot.figure is not None and ricm.plot.figure.axes  # the profile is shown
    assert not ricm.plot.picture.pixmap().isNull()

    for sub, seeds, max_um in (("before", (11, 12), None), ("after", (21, 22), 24.0)):
        (tmp_path / sub).mkdir()
        for seed in seeds:
            kat_field_tiff(tmp_path / sub / f"{seed}.tif", seed=seed, count=120, max_um=max_um)
    dc = DcWidget(viewer)
    viewer.window.add_dock_widget(dc)
    for box, sub in ((dc.before, "before"), (dc.after, "after")):
        box.kind.value = "folder"
        box.folder.value = tmp_path / sub
    dc.estimator_box.value = "removal_50"
    dc_gap = _largest_gap(qtbot, dc.compute, lambda: not dc.busy)
    assert dc.result is not None and dc.result.n_before > 100, dc.result_box.value
    assert len(dc.plot.figure.axes) == 2 and not dc.plot.picture.pixmap().isNull()
    load = os.getloadavg()[0] / (os.cpu_count() or 1)
    print(f"\nload {load:.1f}/core: largest event-loop gap wall / main-thread CPU: RICM fit_R "
          f"{ricm_gap[0] * 1000:.0f} / {ricm_gap[1] * 1000:.0f} ms ({ricm_gap[2]:.1f} s), d_C from folders "
          f"{dc_gap[0] * 1000:.0f} / {dc_gap[1] * 1000:.0f} ms ({dc_gap[2]:.1f} s); napari progress bar alone "
          f"{napari_wall * 1000:.0f} / {napari_cpu * 1000:.0f} ms")
    assert ricm_gap[1] < 0.2 + napari_cpu, (ricm_gap, napari_cpu)
    assert dc_gap[1] < 0.2 + napari_cpu, (dc_gap, napari_cpu)
    if load <= 1.5:
        # a wall gap over the bound is measured once more, and the second run is held to it:
        # a wait of the main thread for a lock, a result or the GIL in every run comes back;
        # a first run's one-time wait, or another process taking the core, does not. Seen:
        # this test alone in a fresh process, d_C 647 ms wall for 71 ms of main-thread CPU
        # (stack samples: the main thread inside Qt's event loop, no Python frame, the worker
        # loading an extension module at one sample, in the pipeline at another; the same
        # imports in a plain process leave no gap over 0.1 s), the second run under the
        # bound; in the suite, RICM 260 ms wall for 194 ms. The CPU bounds above hold the
        # first runs, layer creation included.
        for gap, again, busy in ((ricm_gap, ricm.measure, lambda: not ricm.busy),
                                 (dc_gap, dc.compute, lambda: not dc.busy)):
            if gap[0] >= 0.2 + napari_wall:
                gap = _largest_gap(qtbot, again, busy)
            assert gap[0] < 0.2 + napari_wall, (gap, napari_wall)


# -- 4: the window fits the screen -----------------------------------------------------
def test_window_width_never_exceeds_the_screen(make_napari_viewer, field_tif, qtbot):
    from qtpy.QtWidgets import QApplication

    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer(show=True)
    win = viewer.window._qt_window
    screen = QApplication.primaryScreen().availableGeometry()
    image = _open(viewer, field_tif)
    docks = [SegmentationWidget(viewer), RicmWidget(viewer), DcWidget(viewer)]
    for w in docks:
        viewer.window.add_dock_widget(w, name=type(w).__name__)
    win.resize(screen.width(), screen.height())
    qtbot.wait(100)
    assert win.frameGeometry().width() <= screen.width()
    hints = [w.native.minimumSizeHint().width() for w in docks]
    seg = docks[0]
    _run(qtbot, seg)
    long = "a long message that does not fit on one line of the dock " * 12
    seg.status.value = long
    docks[1].status.value = "error: " + long
    docks[2].result_box.value = long
    image.metadata = {**image.metadata, "path": "/" + "very_long_folder_name/" * 20 + "field.tif"}
    seg.source.px_um.value = 9.99  # refused: the error names the (long) file
    assert seg.run() is None
    qtbot.wait(200)
    assert win.frameGeometry().width() <= screen.width(), (win.frameGeometry().width(), screen.width())
    assert [w.native.minimumSizeHint().width() for w in docks] == hints  # long text wraps, never widens
    for w in docks:
        label = w.result_box if isinstance(w, DcWidget) else w.status
        assert label.native.wordWrap()


def test_docks_fit_a_1920x1080_screen(make_napari_viewer, field_tif, qtbot):
    """Each dock scrolls inside a scroll area: on a 1920 x 1080 screen the window with all
    three docks (after a run, with the stage forms open) fits, in width and height, and a
    dock's content taller than its share of the screen is reachable by scrolling."""
    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer(show=True)
    win = viewer.window._qt_window
    _open(viewer, field_tif)
    docks = [SegmentationWidget(viewer), RicmWidget(viewer), DcWidget(viewer)]
    for w in docks:
        viewer.window.add_dock_widget(w, name=type(w).__name__)
    _run(qtbot, docks[0])
    win.resize(1920, 1080)
    qtbot.wait(300)
    content = [w.body.native.minimumSizeHint().height() for w in docks]
    needed = [w.native.minimumSizeHint().height() for w in docks]
    print(f"\ndock contents {content} px tall; docks need {needed} px; window "
          f"{win.frameGeometry().width()} x {win.frameGeometry().height()} px")
    assert max(content) > 1080 / 3  # the contents do not fit stacked without scrolling ...
    assert sum(needed) < 1080 - 200  # ... the docks do, with their title bars
    assert win.frameGeometry().width() <= 1920 and win.frameGeometry().height() <= 1080
    for w in docks:
        assert w.scroll_area.widget() is w.body.native
        if w.body.native.height() > w.scroll_area.viewport().height():
            assert w.scroll_area.verticalScrollBar().maximum() > 0


# -- 5: RICM summary without flagged contacts --------------------------------------------
def test_ricm_summary_excludes_flagged_contacts_and_says_why(make_napari_viewer, qtbot, notes):
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._sample_data import ricm_contact
    from katimage.ricm.measure import summarize

    [(data, kwargs, _)] = ricm_contact()
    two = np.concatenate([data, data[:, :200]], axis=1)  # a second contact, its window cut by the border
    viewer = make_napari_viewer(show=True)
    viewer.add_image(two, **{**kwargs, "metadata": {**kwargs["metadata"], "truth": None}})
    ricm = RicmWidget(viewer)
    viewer.window.add_dock_widget(ricm)
    _run(qtbot, ricm, "measure")
    table = ricm.table
    status = list(table["status"])
    assert len(table) == 2 and status[0] == "ok" and status[1].startswith("flagged: window cut"), status
    assert ricm.accepted.tolist() == [True, False]  # only ok contacts by default
    ok = summarize(table.filter(np.array([True, False])))
    both = float(np.mean(table["gamma_J_m2"]))
    text = ricm.status.value
    assert f"Gamma = {ok['mean']:.4g} +-" in text
    if f"{both:.4g}" != f"{ok['mean']:.4g}":  # the flagged contact may measure the same Gamma; n = 1 below decides
        assert f"Gamma = {both:.4g} +-" not in text
    assert "n = 1" in text and "1 flagged (1 window cut by the image border)" in text, text
    assert any(sev == "warning" and "flagged" in msg for sev, msg in notes)
    from katimage.napari._ricm import OUTLINE_SEGMENTS

    colours = ricm.edges.edge_color  # one polygon per contact: green accepted, red flagged
    assert colours.shape[0] == 2 * OUTLINE_SEGMENTS
    np.testing.assert_allclose(colours[0], (0, 1, 0, 1))
    np.testing.assert_allclose(colours[-1], (1, 0, 0, 1))
    # accepted by hand, the flagged contact counts, and the summary says so
    ricm.set_accepted(1, True)
    assert "2 accepted, 1 of them flagged and accepted by hand" in ricm.status.value
    # none accepted: a verdict, not a number
    ricm.set_accepted(0, False)
    ricm.set_accepted(1, False)
    assert "no Gamma reported" in ricm.status.value and "Gamma =" not in ricm.status.value

    # a particle micrograph is no RICM image (most candidates without fringes, as measured on
    # the synthetic KAT field: 29 of 45): the batch's verdict stands, whatever is accepted
    from katimage.napari._ricm import summary_text
    from katimage.table import Table

    statuses = ["flagged: no fringes beyond the first ring"] * 6 + ["flagged: poor fit (reduced chi2 = 9)", "ok"]
    fake = Table({"status": np.array(statuses), "gamma_J_m2": np.linspace(50.0, 400.0, len(statuses))})
    for acc in (fake["status"] == "ok", np.ones(len(statuses), bool)):  # default, then all accepted by hand
        text = summary_text(fake, np.asarray(acc))
        assert "does not look like an RICM contact image" in text and "Gamma =" not in text, text
        assert text.startswith("8 contacts: 1 ok, 7 flagged (6 no fringes beyond the first ring, 1 poor fit)"), text


# -- 6: stacks per frame ---------------------------------------------------------------
def test_stack_gives_one_label_plane_per_frame(make_napari_viewer, tmp_path, qtbot):
    from katimage.napari._segment_widget import SegmentationWidget
    from katimage.segment import default_pipeline

    frames = np.stack([_discs((200, 240), 12 + 6 * i, (5, 10), seed=10 + i) for i in range(3)])
    path = tmp_path / "stack.tif"
    write_tiff(path, frames, 0.7)
    viewer = make_napari_viewer(show=True)
    image = _open(viewer, path)
    assert image.data.shape == (3, 200, 240)
    seg = SegmentationWidget(viewer)
    viewer.dims.set_current_step(0, 1)
    out = _run(qtbot, seg)
    assert out.data.shape == frames.shape
    np.testing.assert_allclose(out.extent.world, image.extent.world, atol=1e-9)
    table = out.metadata["particle_table"]
    offset = 0
    for f in range(3):
        ref = default_pipeline().run(frames[f], 0.7)
        plane = out.data[f]
        np.testing.assert_array_equal(plane > 0, ref.labels > 0)
        np.testing.assert_array_equal(plane[ref.labels > 0] - offset, ref.labels[ref.labels > 0])
        rows = np.asarray(table["image"]) == f"stack.tif[{f}]"
        assert rows.sum() == len(ref.table)
        np.testing.assert_allclose(np.asarray(table["d_um"])[rows], ref.table["d_um"])
        offset += int(ref.labels.max())
    # napari's label -> features row: the feature row of a label of frame 2 is that particle
    k = int(out.data[2][out.data[2] > 0][0])
    assert out.features["image"][k] == "stack.tif[2]"
    assert "3 frames" in seg.status.value

    # a preview of the frame in view is drawn on that frame only, in its own layer
    prev = _run(qtbot, seg, "preview")
    assert prev.name == "stack preview" and prev.data.shape == (1, 200, 240)
    assert prev.metadata["frame"] == 1 and prev.metadata["image"] == "stack.tif[1]"
    np.testing.assert_allclose(prev.data_to_world((0, 0, 0)), image.data_to_world((1, 0, 0)))
    ref1 = default_pipeline().run(frames[1], 0.7)
    np.testing.assert_array_equal(prev.data[0], ref1.labels)
    np.testing.assert_array_equal(viewer.layers["stack particles"].data, out.data)


# -- 8: errors reach napari's notifications -----------------------------------------
def test_errors_reach_napari_notifications_and_clear_stale_results(make_napari_viewer, tmp_path, qtbot, notes):
    import tifffile

    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._reader import get_reader
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._segment_widget import SegmentationWidget

    viewer = make_napari_viewer(show=True)
    seg = SegmentationWidget(viewer)
    assert seg.run() is None  # no image at all
    assert "no image layer" in seg.status.value
    assert any(sev == "error" and "no image layer" in msg for sev, msg in notes)
    qtbot.wait(300)

    # image verdicts (SegmentationResult.findings) go to the status line and to notifications
    from katimage.verdict import Finding

    found = Finding("warning", "specks", "62 % of the objects are below 10 px per diameter", "check the threshold")
    text = seg._verdicts([("x.tif", "warning", [found])])
    assert text == f"x.tif: {found.line()}"
    assert ("warning", f"x.tif: {found.line()}") in notes

    # RICM: a good run, then a failing one -> the stale table, overlay and plot are gone
    from katimage.napari._sample_data import ricm_contact

    [(data, kwargs, _)] = ricm_contact()
    viewer.add_image(data, **kwargs)
    ricm = RicmWidget(viewer)
    _run(qtbot, ricm, "measure")
    assert ricm.table is not None and "synthetic RICM contact contacts" in viewer.layers
    ricm.a0_max_um.value = -1.0  # out of range: kept as typed, then refused
    assert ricm.a0_max_um.value == -1.0
    assert ricm.measure() is None
    assert ricm.table is None and len(viewer.layers["synthetic RICM contact contacts"].data) == 0
    assert ricm.plot.figure is None and ricm.results.data.to_list() == []
    assert "a0_max_um = -1" in ricm.status.value
    assert any(sev == "error" and "a0_max_um = -1" in msg for sev, msg in notes)

    # an error raised inside the worker (d_C of a folder without images) also reaches them
    dc = DcWidget(viewer)
    (tmp_path / "empty").mkdir()
    for box in (dc.before, dc.after):
        box.kind.value = "folder"
        box.folder.value = tmp_path / "empty"
    _run(qtbot, dc, "compute")
    assert dc.result is None and "no particle CSV and no image" in dc.result_box.value
    assert any(sev == "error" and "no particle CSV and no image" in msg for sev, msg in notes)

    # a z-stack refused by the katimage reader: its message is not lost
    z = tmp_path / "z.tif"
    tifffile.imwrite(z, np.zeros((4, 5, 6), np.uint8), imagej=True, metadata={"axes": "ZYX"})
    assert get_reader(str(z)) is None
    assert any(sev == "warning" and "z-stack" in msg and "z.tif" in msg for sev, msg in notes), notes


def test_failed_segmentation_hides_and_marks_the_stale_result(make_napari_viewer, field_tif, qtbot, notes,
                                                              monkeypatch):
    """A run that fails (refused at once, or inside the worker) leaves no result that could
    be taken for the current settings': the image's particles layer is hidden and marked
    stale, the status and a notification say so, the d_C dock refuses it, and the next
    good run replaces it."""
    from katimage.errors import InputError, KatimageError
    from katimage.napari._dc import layers_table
    from katimage.napari._segment_widget import SegmentationWidget
    from katimage.segment import Pipeline

    viewer = make_napari_viewer(show=True)
    _open(viewer, field_tif)
    seg = SegmentationWidget(viewer)
    viewer.window.add_dock_widget(seg)
    good = _run(qtbot, seg)
    n = len(good.metadata["particle_table"])
    assert good.visible and n > 20

    # refused at once: an out-of-range parameter
    box = next(row.form for row in seg.stages_box if row.form.plugin_name == "gaussian")["sigma_px"]
    box.value = 500.0
    assert seg.run() is None
    assert not good.visible and "sigma_px" in good.metadata["stale"]
    assert "'field particles' is hidden and marked stale" in seg.status.value
    assert any(sev == "error" and "marked stale" in msg for sev, msg in notes)
    with pytest.raises(InputError, match="stale"):
        layers_table([good], where="before")
    box.value = 1.0

    # a good run replaces it
    again = _run(qtbot, seg)
    assert again is good and good.visible and "stale" not in good.metadata

    # failing inside the worker
    def fails(self, *args, **kwargs):
        raise KatimageError("simulated failure of a stage")

    monkeypatch.setattr(Pipeline, "run", fails)
    notes.clear()
    assert seg.run() is not None
    _wait(qtbot, seg)
    assert not good.visible and "simulated failure" in good.metadata["stale"]
    assert seg.status.value.startswith("error: field.tif: simulated failure") and "marked stale" in seg.status.value
    assert any(sev == "error" and "simulated failure" in msg for sev, msg in notes)
    assert seg.legend.value == "" and seg.last_layer is None


# -- 9: the smaller points -------------------------------------------------------------
def test_smaller_points_legend_row_box_stage_add_spin_boxes_units(make_napari_viewer, field_tif, tmp_path, qtbot):
    from katimage.errors import ConfigError
    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._ricm_widget import TABLE_ROWS, RicmWidget
    from katimage.napari._segment_widget import ROW_LINES, SegmentationWidget

    viewer = make_napari_viewer(show=True)
    a = _open(viewer, field_tif)
    other = tmp_path / "other.tif"
    write_tiff(other, _discs((300, 300), 30, (5, 10), seed=2), 0.8)
    b = _open(viewer, other)
    seg = SegmentationWidget(viewer)
    viewer.window.add_dock_widget(seg)
    seg.source.layer_box.value = a
    la = _run(qtbot, seg)
    seg.source.layer_box.value = b
    lb = _run(qtbot, seg)
    # legend: each flag colour named, with its count
    for flag in ("accepted", "unresolved", "edge"):
        assert f"{flag} (" in seg.legend.value
    # row box: a full row readable (ROW_LINES lines), and it follows the chosen image
    assert seg.row.native.height() >= (ROW_LINES - 1) * seg.row.native.fontMetrics().lineSpacing()
    seg.show_particle(lb, 3)
    assert seg.row.value.startswith("other particles") and "image = other.tif" in seg.row.value
    seg.source.layer_box.value = a
    assert "other.tif" not in seg.row.value
    seg.show_particle(la, 2)
    assert "image = field.tif" in seg.row.value
    # features: napari's Index is the label; no second index column
    assert "index" not in la.features.columns and la.features["label"][5] == 5

    # "add" of a second threshold replaces the first; filters add up
    from katimage.segment import default_pipeline

    th = default_pipeline().threshold.name
    names = [s["use"] for s in seg.pipeline_dict()["stages"]]
    assert names.count(th) == 1
    seg.add_stage("li")
    names = [s["use"] for s in seg.pipeline_dict()["stages"]]
    assert th not in names and names.count("li") == 1 and "replaced" in seg.status.value
    seg.pipeline()  # valid: no stage-order error
    n = len(names)
    seg.add_stage("median")
    assert len(seg.pipeline_dict()["stages"]) == n + 1

    # spin boxes keep an out-of-range value, mark it, and the run refuses it in one line
    box = next(row.form for row in seg.stages_box if row.form.plugin_name == "gaussian")["sigma_px"]
    box.value = 500.0  # the gaussian allows 0 .. 100 px
    assert box.value == 500.0 and "d62728" in box.native.styleSheet()
    with pytest.raises(ConfigError, match="sigma_px"):
        seg.pipeline()
    assert seg.run() is None and "sigma_px" in seg.status.value

    # units in every label of a number
    ricm, dc = RicmWidget(viewer), DcWidget(viewer)
    for w in (seg, ricm, dc):
        viewer.window.add_dock_widget(w, name=type(w).__name__ + str(id(w)))
    from magicgui.widgets import FloatSpinBox, SpinBox

    def numbers(container):
        for child in container:
            if isinstance(child, (FloatSpinBox, SpinBox)):
                yield child
            elif hasattr(child, "__iter__") and not isinstance(child, str):
                yield from numbers(child)

    labels = [s.label for w in (seg, ricm, dc) for s in numbers(w) if s.label not in ("", "contact")]
    assert labels and all("[" in lab and lab.endswith("]") for lab in labels), labels
    # RICM table: several rows visible
    rows = ricm.results.native
    assert rows.height() >= rows.horizontalHeader().height() + TABLE_ROWS * rows.verticalHeader().defaultSectionSize()
