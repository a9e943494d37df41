"""Screenshots of the katimage napari widgets after a run (docs/napari/*.png).

Run from the repository root with a display (Xvfb is enough)::

    xvfb-run -a -s "-screen 0 1920x1080x24" python docs/napari/make_screenshots.py

Each shot is the whole napari window (canvas and dock) grabbed by Qt, after the widget's
worker has delivered its result, at 1920 x 1080 px (a full-HD screen: the docks scroll). Scenes: the built-in synthetic KAT field and RICM
contact (``katimage.napari._sample_data``), before/after fields of the same scene with
other seeds, and a 3-frame stack of it.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parent
SIZE = (1920, 1080)


def _settle(app, seconds: float = 0.5) -> None:
    import time

    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        app.processEvents()
        time.sleep(0.01)


def _wait(app, widget) -> None:
    from qtpy.QtCore import QThreadPool

    plot = getattr(widget, "plot", None)
    while widget.busy or (plot is not None and plot.busy):
        app.processEvents()
    QThreadPool.globalInstance().waitForDone()
    _settle(app)


def _shot(app, viewer, name: str, widget=None) -> Path:
    _settle(app, 0.8)
    if widget is not None:  # a figure re-drawn for the dock's final width
        _wait(app, widget)
    path = OUT / name
    viewer.window._qt_window.grab().save(str(path), "PNG")
    size_kb = path.stat().st_size / 1024
    print(f"{path.name}: {size_kb:.0f} KB")
    if size_kb > 500:
        raise SystemExit(f"{path} is {size_kb:.0f} KB (> 500 KB)")
    return path


def _field(tmp: Path, name: str, seed: int, max_um: float | None = None, count: int = 120) -> Path:
    from katimage.napari._sample_data import kat_field_tiff

    return kat_field_tiff(tmp / f"{name}.tif", seed=seed, count=count, max_um=max_um)


def main() -> int:
    import napari

    from katimage.napari._dc_widget import DcWidget
    from katimage.napari._ricm_widget import RicmWidget
    from katimage.napari._sample_data import ricm_contact
    from katimage.napari._segment_widget import SegmentationWidget

    tmp = Path(tempfile.mkdtemp(prefix="katimage-shots-"))
    app = napari.qt.get_qapp()

    # 1. segmentation of a field, one particle clicked
    viewer = napari.Viewer()
    viewer.window._qt_window.resize(*SIZE)
    [image] = viewer.open(str(_field(tmp, "field", 7, count=60)), plugin="katimage")
    seg = SegmentationWidget(viewer)
    viewer.window.add_dock_widget(seg, name="Segmentation")
    seg.run()
    _wait(app, seg)
    layer = seg.last_layer
    table = layer.metadata["particle_table"]
    seg.show_particle(layer, int(table["label"][int(np.argmax(table["d_um"]))]))
    viewer.reset_view()
    _shot(app, viewer, "segmentation.png")

    # 2. a stack: one label plane per frame, the frame in view shown
    frames = []
    for i in range(3):
        from katimage.imageio import read_micrographs

        frames.append(read_micrographs(_field(tmp, f"f{i}", 30 + i, count=40 + 20 * i))[0].data)
    from katimage.imageio import write_tiff

    stack = tmp / "stack.tif"
    write_tiff(stack, np.stack(frames), 1.05)
    viewer.layers.clear()
    viewer.open(str(stack), plugin="katimage")
    viewer.dims.set_current_step(0, 2)
    seg.run()
    _wait(app, seg)
    viewer.reset_view()
    _shot(app, viewer, "segmentation_stack.png")

    # 2b. a failed run: the error in the status line and as a notification, the stale
    #     result hidden (out-of-range sigma_px typed in the gaussian form)
    box = next(row.form for row in seg.stages_box if row.form.plugin_name == "gaussian")["sigma_px"]
    box.value = 500.0
    seg.run()
    _settle(app, 0.5)
    _shot(app, viewer, "segmentation_error.png")
    viewer.close()

    # 3. d_C from two segmented before fields and two after fields
    viewer = napari.Viewer()
    viewer.window._qt_window.resize(*SIZE)
    seg = SegmentationWidget(viewer)
    layers = []
    for name, seed, max_um in (("b0", 11, None), ("b1", 12, None), ("a0", 21, 24.0), ("a1", 22, 24.0)):
        [img] = viewer.open(str(_field(tmp, name, seed, max_um)), plugin="katimage")
        seg.source.layer_box.value = img
        seg.run()
        _wait(app, seg)
        layers.append(seg.last_layer)
    dock = DcWidget(viewer)
    viewer.window.add_dock_widget(dock, name="PSD and d_C")
    dock.before.layers.value = layers[:2]
    dock.after.layers.value = layers[2:]
    dock.estimator_box.value = "removal_50"
    dock.compute()
    _wait(app, dock)
    for lay in viewer.layers:
        lay.visible = lay.name in ("a0", "a0 particles")
    viewer.reset_view()
    _shot(app, viewer, "dc.png", dock)
    viewer.close()

    # 4. RICM: two contacts, the second one's window cut by the image border (flagged)
    viewer = napari.Viewer()
    viewer.window._qt_window.resize(*SIZE)
    [(data, kwargs, _)] = ricm_contact()
    two = np.concatenate([data, data[:, :200]], axis=1)
    viewer.add_image(two, **{**kwargs, "name": "RICM field"})
    ricm = RicmWidget(viewer)
    viewer.window.add_dock_widget(ricm, name="RICM contacts")
    ricm.measure()
    _wait(app, ricm)
    viewer.reset_view()
    _shot(app, viewer, "ricm.png", ricm)

    # 5. an error (a0_max_um out of range): status line, napari notification, stale result cleared
    ricm.a0_max_um.value = -1.0
    ricm.measure()
    _settle(app, 0.5)
    _shot(app, viewer, "ricm_error.png")
    viewer.close()

    # 5b. RICM on a particle micrograph (no RICM image): every candidate flagged or not
    #     resolvable, and the verdict instead of a Gamma
    from katimage.napari._sample_data import kat_field

    viewer = napari.Viewer()
    viewer.window._qt_window.resize(*SIZE)
    [(field, field_kwargs, _)] = kat_field()
    viewer.add_image(field, **field_kwargs)
    ricm = RicmWidget(viewer)
    viewer.window.add_dock_widget(ricm, name="RICM contacts")
    ricm.measure()
    _wait(app, ricm)
    _shot(app, viewer, "ricm_particles.png")
    viewer.close()

    # 6. the three docks together on a 1920 x 1080 window, after a run: each scrolls
    viewer = napari.Viewer()
    viewer.window._qt_window.resize(*SIZE)
    [image] = viewer.open(str(_field(tmp, "field", 7, count=60)), plugin="katimage")
    seg = SegmentationWidget(viewer)
    docks = [seg, RicmWidget(viewer), DcWidget(viewer)]
    for w, name in zip(docks, ("Segmentation", "RICM contacts", "PSD and d_C")):
        viewer.window.add_dock_widget(w, name=name)
    seg.run()
    _wait(app, seg)
    viewer.reset_view()
    _shot(app, viewer, "all_docks.png")
    viewer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
