"""Helpers of the napari viewer tests: open a file with a reader, run a widget's worker and
wait for its result."""

from __future__ import annotations


def open_layer(viewer, path, plugin="katimage"):
    """Open ``path`` with ``plugin``'s reader; the one layer it gives."""
    [layer] = viewer.open(str(path), plugin=plugin)
    return layer


def wait_idle(qtbot, widget, timeout=180_000):
    """Until the widget's worker has delivered its result (and its thread has ended)."""
    from qtpy.QtCore import QThreadPool

    qtbot.waitUntil(lambda: not widget.busy, timeout=timeout)
    QThreadPool.globalInstance().waitForDone(timeout)
    qtbot.wait(10)


def run_and_wait(qtbot, widget, method="run"):
    """Start ``widget.<method>()`` (a worker), wait for it; the layer it drew, if any."""
    worker = getattr(widget, method)()
    assert worker is not None, getattr(widget, "status", getattr(widget, "result_box", None)).value
    wait_idle(qtbot, widget)
    return getattr(widget, "last_layer", None)
