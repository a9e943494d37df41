"""Pieces shared by the katimage dock widgets: the image-layer choice and its pixel size,
long work in a napari ``thread_worker`` (progress, cancel, busy state), messages that reach
napari's notifications, spin boxes that refuse instead of clamping, materials and an
embedded matplotlib figure."""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np
from magicgui import widgets

from katimage.errors import CalibrationError, ConfigError, KatimageError
from katimage.napari._segmentation import image_name, layer_px_um

__all__ = ["BoundedFloat", "FigureBox", "ImageSource", "MaterialsBox", "Runner", "Source", "notify",
           "collapsible", "render_figure", "reveal", "scrolled", "wrapping_label"]

#: Relative difference above which a typed pixel size disagrees with the file's.
PX_UM_RTOL = 1e-6

#: ``calibration_source`` of a layer whose pixel size was typed in a katimage widget.
TYPED = "typed in a katimage widget"


def notify(severity: str, message: str) -> None:
    """Show ``message`` as a napari notification (``"error"``, ``"warning"`` or ``"info"``)."""
    from napari.utils import notifications

    {"error": notifications.show_error, "warning": notifications.show_warning,
     "info": notifications.show_info}[severity](message)


def wrapping_label(value: str = "") -> widgets.Label:
    """A label whose text wraps at the dock width (a long message never widens the window)."""
    from qtpy.QtWidgets import QSizePolicy

    label = widgets.Label(value=value)
    label.native.setWordWrap(True)
    label.native.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
    label.native.setMinimumWidth(50)
    label.native.setTextInteractionFlags(label.native.textInteractionFlags()
                                         | _qt_flag("TextSelectableByMouse"))
    return label


def scrolled(outer: widgets.Container, items: list) -> widgets.Container:
    """Put ``items`` in a body container inside a vertical scroll area of ``outer`` (a dock
    widget): the dock is never taller than the screen, whatever its contents; returns the
    body. The area stays as wide as the body needs (no horizontal scrolling), and
    :func:`reveal` scrolls a result into view."""
    from qtpy.QtCore import QEvent, QObject, Qt
    from qtpy.QtWidgets import QFrame, QScrollArea

    body = widgets.Container(widgets=items)
    outer.append(body)
    layout = outer.native.layout()
    layout.removeWidget(body.native)
    area = QScrollArea()
    area.setWidgetResizable(True)
    area.setFrameShape(QFrame.Shape.NoFrame)
    area.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
    area.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAsNeeded)
    area.setWidget(body.native)
    area.setMinimumHeight(120)

    def fit_width() -> None:
        area.setMinimumWidth(body.native.minimumSizeHint().width() + area.verticalScrollBar().sizeHint().width() + 4)

    class _FitWidth(QObject):  # the body's minimum width changes with its forms (stages, methods)
        def eventFilter(self, obj, event) -> bool:  # noqa: N802 (Qt's name)
            if event.type() == QEvent.Type.LayoutRequest:
                fit_width()
            return False

    area._fit_width = _FitWidth(area)
    body.native.installEventFilter(area._fit_width)
    fit_width()
    layout.addWidget(area)
    outer.margins = (0, 0, 0, 0)
    outer.scroll_area = area
    return body


def collapsible(inner: widgets.Widget, title: str, *, expanded: bool = False):
    """Put ``inner`` (already in a container) into a collapsible section titled ``title``,
    in its place; returns the section (superqt ``QCollapsible``: ``setText`` renames it)."""
    from superqt import QCollapsible

    w = inner.native
    layout = w.parentWidget().layout()
    index = layout.indexOf(w)
    section = QCollapsible(title)
    layout.insertWidget(index, section)
    section.addWidget(w)
    if expanded:
        section.expand(animate=False)
    else:
        section.collapse(animate=False)
    return section


def reveal(outer: widgets.Container, *shown: widgets.Widget) -> None:
    """Scroll ``outer``'s dock (see :func:`scrolled`) so that ``shown`` are in view; the
    first one wins when they do not all fit."""
    from qtpy.QtCore import QTimer

    area = getattr(outer, "scroll_area", None)
    if area is None:
        return

    def scroll() -> None:  # after the layout has taken the new text
        try:
            for w in reversed(shown):
                area.ensureWidgetVisible(w.native, 0, 8)
        except RuntimeError:  # the dock was closed meanwhile
            pass

    QTimer.singleShot(0, scroll)


def _qt_flag(name: str):
    from qtpy.QtCore import Qt

    return getattr(Qt.TextInteractionFlag, name)


class BoundedFloat(widgets.FloatSpinBox):
    """A float spin box that keeps what is typed: a value outside ``[lo, hi]`` is marked red
    and :meth:`checked` refuses it with a one-line :class:`ConfigError` (no silent clamping).

    Parameters
    ----------
    name : str
        The parameter name (with its unit in the name, e.g. ``R_um``).
    value : float
    lo, hi : float or None
        The valid range (None: unbounded).
    unit : str
        Shown as suffix and in the label (``"um"``, ``"m/s"``, ``"-"`` for dimensionless).
    """

    def __init__(self, name: str, value: float, lo: float | None, hi: float | None, unit: str, *,
                 step: float = 0.01, decimals: int = 4, tooltip: str = "", **kwargs: Any) -> None:
        self.lo, self.hi, self.unit = lo, hi, unit
        rng = f"valid {'-inf' if lo is None else f'{lo:g}'} .. {'inf' if hi is None else f'{hi:g}'}"
        super().__init__(label=f"{name} [{unit}]", value=value, min=-1e12, max=1e12, step=step,
                         tooltip=f"{tooltip} [{unit}] ({rng})".strip(), name=name, **kwargs)
        self.native.setDecimals(decimals)
        self.value = value
        if unit not in ("", "-"):
            self.native.setSuffix(f" {unit}")
        self.changed.connect(self._mark)

    def in_range(self) -> bool:
        v = self.value
        return (self.lo is None or v >= self.lo) and (self.hi is None or v <= self.hi)

    def _mark(self, *_: Any) -> None:
        self.native.setStyleSheet("" if self.in_range() else "QDoubleSpinBox { border: 2px solid #d62728; }")

    def checked(self) -> float:
        """The value, or :class:`ConfigError` when it is out of range."""
        if not self.in_range():
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            raise ConfigError(f"{self.name} = {self.value:g} {self.unit} is outside {lo} .. {hi}; "
                              f"enter a value in that range")
        return float(self.value)


@dataclass
class Source:
    """What a run works on, resolved on the main thread before the work starts.

    Attributes
    ----------
    layer : napari Image layer
    data : (M, N) or (F, M, N) array
        The layer's data (not copied).
    px_um : float
        Pixel size [um/px] (the layer's scale carries it too).
    frame : int or None
        The frame in view (None for a 2-D image).
    n_frames : int
        1 for a 2-D image.
    """

    layer: Any
    data: Any
    px_um: float
    frame: int | None
    n_frames: int

    def name(self, frame: int | None = None) -> str:
        """The ``image`` column value of a frame, as ``katimage measure`` writes it."""
        return image_name(self.layer.metadata, self.layer.name, frame, self.n_frames)

    def plane(self, frame: int | None) -> np.ndarray:
        """The 2-D image of ``frame`` (the image itself when 2-D)."""
        return np.asarray(self.data if frame is None else self.data[frame])

    @property
    def label(self) -> str:
        """Image name for messages: the file name (and the frame in view of a stack)."""
        base = self.name(None)
        return base if self.frame is None else f"{base} (frame {self.frame} of {self.n_frames})"


class ImageSource(widgets.Container):
    """The image a widget works on, chosen explicitly, and its pixel size.

    The chooser lists the image layers; a newly opened image becomes the choice, output
    layers (labels, shapes) never change it, and the selected layer plays no part: a
    re-run works on the image shown in the chooser. ``px_um`` (0 = the file's
    calibration) typed for an uncalibrated image also sets that layer's scale, so the
    image and every overlay are drawn in the same micrometres; a typed value that
    disagrees with the file's calibration is refused.
    """

    def __init__(self, viewer, **kwargs: Any) -> None:
        self.viewer = viewer
        self.layer_box = widgets.ComboBox(label="image", choices=self._image_layers, nullable=False,
                                          tooltip="the image layer to work on (runs always use this one)")
        self.px_um = BoundedFloat("px_um", 0.0, 0.0, None, "um/px", decimals=6,
                                  tooltip="pixel size; 0 = from the file (uncalibrated image: sets its scale)")
        super().__init__(widgets=[self.layer_box, self.px_um], **kwargs)
        self.margins = (0, 0, 0, 0)
        images = self._image_layers()
        active = viewer.layers.selection.active
        if images:  # at start: the selected image, else the image opened last
            self.layer_box.value = active if active in images else images[-1]
        viewer.layers.events.inserted.connect(self._inserted)
        viewer.layers.events.removed.connect(lambda *_: self.layer_box.reset_choices())

    def _image_layers(self, *_: Any) -> list:
        from napari.layers import Image

        return [layer for layer in self.viewer.layers if isinstance(layer, Image) and not layer.rgb]

    def _inserted(self, event) -> None:
        from napari.layers import Image

        self.layer_box.reset_choices()
        new = getattr(event, "value", None)
        if isinstance(new, Image) and new in self._image_layers():
            self.layer_box.value = new

    def layer(self):
        """The chosen image layer (KatimageError when there is none)."""
        self.layer_box.reset_choices()
        layer = self.layer_box.value
        if layer is None:
            raise KatimageError("no image layer: open a micrograph first (File > Open, katimage reader)")
        return layer

    def resolve(self) -> Source:
        """The chosen layer, its pixel size and frame, with a typed ``px_um`` applied to the
        layer's scale (main thread; raises :class:`CalibrationError` on a disagreement)."""
        layer = self.layer()
        data = layer.data
        if data.ndim not in (2, 3):
            raise KatimageError(f"layer {layer.name!r} has shape {data.shape}; expected a 2-D image or a stack "
                                f"of 2-D frames")
        frame = None
        if data.ndim == 3:
            step = self.viewer.dims.current_step
            axis = self.viewer.dims.ndim - 3
            frame = min(max(int(step[axis]) if len(step) >= 3 else 0, 0), data.shape[0] - 1)
        typed = self.px_um.checked()
        if typed > 0:
            self._apply_typed(layer, typed)
        px = layer_px_um(layer.metadata, tuple(layer.scale), tuple(layer.units), None)
        return Source(layer, data, px, frame, data.shape[0] if data.ndim == 3 else 1)

    def _apply_typed(self, layer, typed: float) -> None:
        meta = layer.metadata
        name = image_name(meta, layer.name)
        file_px = meta.get("px_um")
        if file_px is not None and meta.get("calibration_source") != TYPED:
            if abs(typed / file_px - 1) > PX_UM_RTOL:
                raise CalibrationError(
                    f"{name}: px_um = {typed:g} um/px typed, but the file gives {file_px:g} um/px "
                    f"({meta.get('calibration_source') or 'file calibration'}); set px_um to 0 to use the file's, "
                    f"or correct the file")
            return
        unit = str(layer.units[-1]) if len(layer.units) else ""
        if file_px is None and unit in ("micrometer", "um", "µm") and abs(layer.scale[-1] / typed - 1) > PX_UM_RTOL:
            raise CalibrationError(
                f"{name}: px_um = {typed:g} um/px typed, but the layer is scaled {layer.scale[-1]:g} um/px; "
                f"set px_um to 0 to use the layer's scale, or change the layer's scale")
        if file_px == typed and tuple(layer.scale[-2:]) == (typed, typed):
            return
        changed = tuple(layer.scale[-2:]) != (typed, typed)
        layer.scale = (*tuple(layer.scale[:-2]), typed, typed)
        layer.units = (*tuple(layer.units[:-2]), "um", "um")
        layer.metadata = {**meta, "px_um": typed, "calibration_source": TYPED}
        if changed:
            self.viewer.reset_view()


class Runner:
    """Runs a widget's long work in a napari ``thread_worker``: napari's progress bar, a
    cancel button, the run button disabled while busy, results applied on the main thread.

    Parameters
    ----------
    run_button : magicgui PushButton
        Disabled while the work runs.
    status : magicgui Label
        Shows what runs, the step in progress, then the outcome.

    Notes
    -----
    ``work`` is a generator function: each ``yield "message"`` is a step (the progress bar
    advances, the status shows the message, and a cancel takes effect there) and its
    return value goes to ``done`` on the main thread. A :class:`KatimageError` raised in
    the work goes to ``failed`` (status line and a napari error notification); any other
    exception also reaches napari's error notification with its traceback. A cancelled or
    superseded run never applies its result.
    """

    def __init__(self, run_button, status) -> None:
        self.run_button = run_button
        self.status = status
        self.cancel_button = widgets.PushButton(text="cancel", enabled=False, tooltip="stop the run in progress")
        self.cancel_button.clicked.connect(self.cancel)
        self.worker = None
        self._token = 0

    @property
    def busy(self) -> bool:
        return self.worker is not None

    def start(self, work: Callable[[], Iterator[str]], *, desc: str, total: int,
              done: Callable[[Any], None], failed: Callable[[Exception], None], progress: bool = True):
        """Start ``work`` (see Notes); returns the worker."""
        from napari.qt.threading import thread_worker

        self.cancel()
        self._token += 1
        token = self._token

        def guarded():
            try:
                result = yield from work()
            except KatimageError as exc:
                return exc
            return result

        worker = thread_worker(guarded, progress={"total": total, "desc": desc} if progress else None,
                               ignore_errors=True)()
        worker.yielded.connect(lambda msg: self._step(token, desc, msg))
        worker.returned.connect(lambda res: self._returned(token, res, done, failed))
        worker.errored.connect(lambda exc: self._errored(token, exc, failed))
        worker.finished.connect(lambda: self._finished(token))
        self.worker = worker
        self.run_button.enabled = False
        self.cancel_button.enabled = True
        self.status.value = f"{desc}..."
        worker.start()
        return worker

    def _current(self, token: int) -> bool:
        return token == self._token and self.worker is not None and self._alive()

    def _alive(self) -> bool:
        """False once the dock was closed (its Qt widgets deleted): a late result is dropped."""
        try:
            self.run_button.native.isEnabled()
        except RuntimeError:
            if self.worker is not None:
                self.worker.quit()
            self.worker = None
            return False
        return True

    def _step(self, token: int, desc: str, msg: Any) -> None:
        if self._current(token) and msg:
            self.status.value = f"{desc}: {msg}"

    def _returned(self, token: int, res: Any, done, failed) -> None:
        if not self._current(token):
            return
        self._idle()
        if isinstance(res, KatimageError):
            failed(res)
        else:
            done(res)

    def _errored(self, token: int, exc: Exception, failed) -> None:
        if self._current(token):
            self._idle()
            failed(exc)

    def _finished(self, token: int) -> None:
        if self._current(token):
            self._idle()

    def _idle(self) -> None:
        self.worker = None
        self.run_button.enabled = True
        self.cancel_button.enabled = False

    def cancel(self, *_: Any) -> bool:
        """Stop the run in progress (True if there was one): its result is never applied,
        the widget is free at once, and the worker stops at its next step."""
        if self.worker is None:
            return False
        self.worker.quit()
        self._token += 1
        self._idle()
        self.status.value = "cancelled"
        return True


class MaterialsBox(widgets.Container):
    """Particle and substrate materials (the built-in Table 1) -> a ContactPair."""

    def __init__(self, particle: str = "316l", substrate: str = "upvc", **kwargs: Any) -> None:
        from katimage.physics.materials import BUILTIN

        names = list(BUILTIN)
        self.particle = widgets.ComboBox(label="particle", choices=names, value=particle,
                                         tooltip="particle material (Table 1 of the paper)")
        self.substrate = widgets.ComboBox(label="substrate", choices=names, value=substrate,
                                          tooltip="substrate material (Table 1 of the paper)")
        super().__init__(widgets=[self.particle, self.substrate], **kwargs)
        self.margins = (0, 0, 0, 0)

    def pair(self):
        """The :class:`katimage.physics.ContactPair` of the chosen materials."""
        from katimage.physics import ContactPair, material

        return ContactPair(material(self.particle.value), material(self.substrate.value))


#: One matplotlib render at a time (Agg is not meant for concurrent use across threads).
_RENDER_LOCK = threading.Lock()


def render_figure(draw: Callable[[Any], None], width_px: int, height_px: int, dpi: float = 90.0):
    """Draw a figure with matplotlib's Agg renderer, off the main thread if called there.

    Parameters
    ----------
    draw : callable
        ``draw(figure)`` adds the axes and artists to a fresh ``matplotlib.figure.Figure``.
    width_px, height_px : int
        Size of the picture [px].
    dpi : float

    Returns
    -------
    figure : matplotlib.figure.Figure
        The drawn figure (its axes can be inspected).
    rgba : (height_px, width_px, 4) uint8 ndarray
        The picture.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with _RENDER_LOCK:
        fig = Figure(figsize=(max(width_px, 50) / dpi, max(height_px, 50) / dpi), dpi=dpi, layout="constrained")
        FigureCanvasAgg(fig)
        draw(fig)
        fig.canvas.draw()
        rgba = np.array(fig.canvas.buffer_rgba(), dtype=np.uint8, copy=True)
    return fig, rgba


class FigureBox(widgets.Container):
    """A matplotlib figure in a dock, drawn off the main thread.

    The figure is rendered by matplotlib's Agg backend in a worker (:func:`render_figure`)
    and shown as a picture, so a redraw never holds the event loop. The picture follows
    the dock width (it never widens the window; a resize re-renders it, debounced) and
    keeps a fixed height.

    Attributes
    ----------
    figure : matplotlib.figure.Figure or None
        The figure shown (None when empty).
    """

    def __init__(self, height_in: float = 3.0, **kwargs: Any) -> None:
        from qtpy.QtCore import QTimer
        from qtpy.QtWidgets import QLabel, QSizePolicy

        box = self

        class _Picture(QLabel):
            def resizeEvent(self, event) -> None:  # noqa: N802 (Qt's name)
                super().resizeEvent(event)
                box._resized()

        super().__init__(labels=False, **kwargs)
        self.dpi = 90.0
        self.height_px = int(height_in * self.dpi)
        self.figure = None
        self.picture = _Picture()
        self.picture.setMinimumHeight(self.height_px)
        self.picture.setMinimumWidth(200)
        self.picture.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)
        self.native.layout().addWidget(self.picture)
        self._draw_fn = None
        self._pixmap = None
        self._token = 0
        self._worker = None
        self._timer = QTimer(self.picture)  # dies with the picture: no re-render of a closed dock
        self._timer.setSingleShot(True)
        self._timer.setInterval(250)
        self._timer.timeout.connect(self._rerender)

    @property
    def busy(self) -> bool:
        """True while a render runs."""
        return self._worker is not None

    def width_px(self) -> int:
        """Width of the picture to render [px] (the box's width, main thread)."""
        from qtpy.QtWidgets import QScrollArea

        width = int(self.picture.width())
        parent = self.picture.parentWidget()
        while parent is not None and not isinstance(parent, QScrollArea):
            parent = parent.parentWidget()
        if parent is not None and parent.viewport().width() > 200:  # a dock not laid out yet: its viewport
            width = min(width, parent.viewport().width() - 16)
        return max(width, 200)

    def render(self, draw: Callable[[Any], None], width_px: int | None = None):
        """Render ``draw`` now, in the calling thread (a worker); returns what :meth:`show` takes."""
        fig, rgba = render_figure(draw, width_px or 400, self.height_px, self.dpi)
        return draw, fig, rgba

    def show(self, rendered) -> None:
        """Show a picture made by :meth:`render` (main thread; a few ms)."""
        from qtpy.QtGui import QImage, QPixmap

        self._draw_fn, self.figure, rgba = rendered
        h, w = rgba.shape[:2]
        image = QImage(rgba.data, w, h, 4 * w, QImage.Format.Format_RGBA8888).copy()
        self._pixmap = QPixmap.fromImage(image)
        self._fit()

    def _fit(self) -> None:
        """Show the picture at the box's width: as drawn when it was drawn for this width,
        else scaled to it (never cut) until the re-render for the new width arrives."""
        from qtpy.QtCore import Qt

        pix = getattr(self, "_pixmap", None)
        if pix is None or pix.isNull():
            return
        width = self.width_px()
        if abs(pix.width() - width) > 8:
            pix = pix.scaledToWidth(width, Qt.TransformationMode.SmoothTransformation)
            self._timer.start()
        self.picture.setPixmap(pix)

    def draw_async(self, draw: Callable[[Any], None]):
        """Render ``draw`` in a worker and show it when done (stale renders are dropped)."""
        from napari.qt.threading import thread_worker

        self._token += 1
        token, width = self._token, self.width_px()
        worker = thread_worker(lambda: self.render(draw, width), ignore_errors=True)()

        def done(rendered) -> None:
            if token == self._token:
                self._worker = None
                try:
                    self.show(rendered)
                except RuntimeError:  # the dock was closed meanwhile
                    pass

        def failed(exc) -> None:
            if token == self._token:
                self._worker = None
                notify("error", f"katimage figure: {exc}")

        worker.returned.connect(done)
        worker.errored.connect(failed)
        self._worker = worker
        worker.start()
        return worker

    def clear(self) -> None:
        self._token += 1
        self._worker = None
        self._draw_fn = None
        self._pixmap = None
        self.figure = None
        self.picture.clear()

    def _resized(self) -> None:
        shown = self.picture.pixmap()
        if self._draw_fn is not None and shown is not None and not shown.isNull() \
                and abs(shown.width() - self.width_px()) > 8:
            self._fit()

    def _rerender(self) -> None:
        pix = getattr(self, "_pixmap", None)
        if self._draw_fn is not None and pix is not None and abs(pix.width() - self.width_px()) > 8:
            self.draw_async(self._draw_fn)
