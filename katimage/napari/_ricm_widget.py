"""RICM dock widget: detect the contacts of the current image, a0 by an edge method
(default ``jkr_fit``), R and Gamma by Eq. 14 per contact; the fitted contact edges as a
Vectors layer (a polygon per contact), the radial profile of the chosen contact, accept/reject by hand
and CSV export (the ``katimage contact`` table plus the ``accepted`` column)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from magicgui import widgets

from katimage.errors import KatimageError
from katimage.napari._common import (
    BoundedFloat,
    FigureBox,
    ImageSource,
    MaterialsBox,
    Runner,
    collapsible,
    notify,
    reveal,
    scrolled,
    wrapping_label,
)
from katimage.napari._forms import PluginForm
from katimage.napari._ricm import (
    OUTLINE_SEGMENTS,
    accepted_default,
    contact_outlines,
    nearest_contact,
    summary_text,
    with_accepted,
)

if TYPE_CHECKING:  # pragma: no cover
    import napari

__all__ = ["RicmWidget"]

_SHOWN = ("contact", "status", "a0_um", "a0_err_um", "R_um", "gamma_J_m2", "gamma_err_J_m2")
_EDGE = {True: "lime", False: "red"}
TABLE_ROWS = 6  # rows of the contact table visible without scrolling


def _short(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


def _profile_drawer(table, i: int, image: np.ndarray, px_um: float, optics, a0_max_um: float, R_default: float):
    """``draw(figure)`` of contact ``i``'s radial profile with a0 (and r1) marked; the
    profile is computed when the figure is drawn (in a worker)."""
    row = next(table.filter([i]).rows())

    def draw(fig) -> None:
        from katimage.ricm.measure import A0_INTERVAL_LEVEL, window_radius_um
        from katimage.ricm.optics import first_ring_radius_um
        from katimage.ricm.profile import radial_profile

        R = row["R_um"] or R_default
        centre = (row["y_um"] / px_um - 0.5, row["x_um"] / px_um - 0.5)
        prof = radial_profile(image, centre, px_um, window_radius_um(R, a0_max_um))
        ax = fig.add_subplot()
        ax.errorbar(prof.r_um, prof.mean, yerr=prof.sem, fmt=".", ms=3, lw=0.6, color="0.2", label="radial profile")
        if row["a0_um"] > 0:
            ax.axvspan(row["a0_p05_um"], row["a0_p95_um"], color="tab:green", alpha=0.25,
                       label=f"{100 * A0_INTERVAL_LEVEL:.0f} % interval of a0")
            ax.axvline(row["a0_um"], color="tab:green", label=f"a0 = {row['a0_um']:.3f} um ({row['method']})")
        if R:
            ax.axvline(float(first_ring_radius_um(R, optics)), color="tab:orange", ls="--",
                       label="r1 (first bright ring, rigid sphere)")
        ax.set_xlabel("r [um]")
        ax.set_ylabel("intensity")
        g = f", Gamma = {row['gamma_J_m2']:.3g} J/m2" if row["gamma_J_m2"] > 0 else ""
        ax.set_title(f"contact {row['contact']}: R = {R:.3g} um{g}\n{_short(row['status'])}", fontsize=8)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2, frameon=False)

    return draw


class RicmWidget(widgets.Container):
    """napari dock widget measuring RICM contacts with :func:`katimage.ricm.measure.measure_contacts`.

    Testable entry points: :meth:`measure` (starts the worker and returns it; the contact
    table is in :attr:`table` once :attr:`busy` is False), :meth:`set_accepted`,
    :meth:`select`, :meth:`export`; :attr:`table` and :attr:`accepted` hold the state.
    By default only contacts of status ``ok`` are accepted.
    """

    def __init__(self, napari_viewer: "napari.viewer.Viewer") -> None:
        from katimage.registry import available

        self.viewer = napari_viewer
        self.source = ImageSource(napari_viewer)
        self.R_um = BoundedFloat("R_um", 25.0, 0.0, 1e4, "um", step=0.1, decimals=3,
                                 tooltip="sphere radius R (0 = none: the method must fit R)")
        self.materials = MaterialsBox("borosilicate", "borosilicate", label="materials")
        self.wavelength_um = BoundedFloat("wavelength_um", 0.546, 0.2, 2.0, "um", step=0.001,
                                          tooltip="vacuum wavelength")
        self.n_substrate = BoundedFloat("n_substrate", 1.52, 1.0, 4.0, "-", step=0.01,
                                        tooltip="refractive index of the substrate")
        self.n_medium = BoundedFloat("n_medium", 1.0, 1.0, 4.0, "-", step=0.001,
                                     tooltip="refractive index of the gap medium: air 1.0, water 1.333")
        self.n_sphere = widgets.LineEdit(label="n_sphere [-]", value="1.51",
                                         tooltip="sphere index: 1.51 (glass), 316L or 2.7+3.7j (steel)")
        self.ina = BoundedFloat("ina", 0.5, 0.0, 1.5, "-", step=0.01,
                                tooltip="illumination numerical aperture (0 = plane wave)")
        self.a0_max_um = BoundedFloat("a0_max_um", 8.0, 0.1, 100.0, "um", step=0.1,
                                      tooltip="largest contact radius searched")
        self.method_box = widgets.ComboBox(label="edge method", choices=list(available("edge_method")),
                                           value="jkr_fit")
        self.method_form = PluginForm("edge_method", "jkr_fit")
        self.measure_button = widgets.PushButton(text="detect and measure contacts")
        self.contact = widgets.SpinBox(label="contact", value=0, min=0, max=0, tooltip="contact shown in the plot")
        self.accept = widgets.CheckBox(text="accepted", value=False,
                                       tooltip="use this contact in the summary (default: status ok only)")
        self.csv = widgets.FileEdit(label="export", mode="w", filter="*.csv")
        self.export_button = widgets.PushButton(text="export CSV")
        self.results = widgets.Table(value={c: [] for c in _SHOWN})
        rows = self.results.native
        rows.setMinimumHeight(rows.horizontalHeader().sizeHint().height()
                              + TABLE_ROWS * rows.verticalHeader().defaultSectionSize() + 6)
        self.status = wrapping_label()
        self.runner = Runner(self.measure_button, self.status)
        self.plot = FigureBox(3.6)
        self.method_holder = widgets.Container(widgets=[self.method_form], labels=False)
        super().__init__(labels=False)
        self.body = scrolled(self, [
            self.source, self.R_um, self.materials, self.wavelength_um, self.n_substrate, self.n_medium,
            self.n_sphere, self.ina, self.a0_max_um, self.method_box, self.method_holder,
            widgets.Container(widgets=[self.measure_button, self.runner.cancel_button], layout="horizontal",
                              labels=False),
            self.status, self.results, widgets.Container(widgets=[self.contact, self.accept], layout="horizontal"),
            self.plot, widgets.Container(widgets=[self.csv, self.export_button], layout="horizontal"),
        ])
        self.method_section = collapsible(self.method_holder, self._method_title())
        self.table = None
        self.accepted = np.zeros(0, bool)
        self.px_um_used = None
        self._image = None
        self._layer = None
        self.edges = None
        self.method_box.changed.connect(self._new_method)
        self.measure_button.clicked.connect(self.measure)
        self.contact.changed.connect(lambda i: self.select(int(i)))
        self.accept.changed.connect(lambda v: self.set_accepted(int(self.contact.value), bool(v)))
        self.export_button.clicked.connect(lambda: self.export(self.csv.value))

    @property
    def busy(self) -> bool:
        return self.runner.busy

    def _new_method(self, name: str) -> None:
        self.method_holder.clear()
        self.method_form = PluginForm("edge_method", name)
        self.method_holder.append(self.method_form)
        self.method_section.setText(self._method_title())

    def _method_title(self) -> str:
        return f"{self.method_form.plugin_name} parameters ({len(self.method_form.specs)}; click to show)"

    def optics(self):
        from katimage.ricm.optics import Optics

        return Optics(self.wavelength_um.checked(), self.n_substrate.checked(), self.n_medium.checked(),
                      self.n_sphere.value.strip(), self.ina.checked())

    # -- measuring ------------------------------------------------------------------
    def measure(self, *_: Any):
        """Detect and measure the contacts of the frame in view of the chosen image in a
        worker; returns the worker (None when refused at once)."""
        from katimage.ricm.measure import measure_contacts

        try:
            src = self.source.resolve()
            R = self.R_um.checked() or None
            kwargs = dict(R_um=R, pair=self.materials.pair(), optics=self.optics(), method=self.method_form.plugin(),
                          image_name=src.name(src.frame), a0_max_um=self.a0_max_um.checked())
        except KatimageError as exc:
            self._failed(exc)
            return None
        image = src.plane(src.frame)
        width = self.plot.width_px()
        R_default = self.R_um.value or 25.0

        def work():
            yield "detecting and measuring"
            table = measure_contacts(image, src.px_um, **kwargs)
            yield "drawing"
            return self._prepare(src, image, table, kwargs["optics"], kwargs["a0_max_um"], R_default, width)

        return self.runner.start(work, desc=f"RICM contacts of {src.label}", total=2,
                                 done=lambda ready: self._show(src, image, ready), failed=self._failed)

    def _prepare(self, src, image, table, optics, a0_max_um, R_default, width):
        """Everything the result needs, made in the worker: the default acceptance, the
        contact ellipses, the summary and the profile plot of the first contact. The main
        thread then only assigns them (a few ms)."""
        import pandas  # noqa: F401  (napari's layers import it: not on the main thread)

        accepted = accepted_default(table)
        vectors = contact_outlines(table, src.px_um).reshape(-1, 2, 2)
        if src.frame is not None:  # on the measured frame of a stack only
            frame = np.zeros((len(vectors), 2, 1))
            frame[:, 0, 0] = src.frame
            vectors = np.concatenate([frame, vectors], axis=2)
        summary = summary_text(table, accepted)
        plot = None
        if len(table):
            draw = _profile_drawer(table, 0, image, src.px_um, optics, a0_max_um, R_default)
            plot = self.plot.render(draw, width)
        return table, accepted, vectors, summary, plot

    def _clear(self) -> None:
        """Remove the previous result (table, overlay, plot): nothing stale stays on screen."""
        if self.edges is not None and self.edges in self.viewer.layers:
            self.edges.data = np.zeros((0, 2, self.edges.ndim))  # emptied, not removed: it keeps its place
            self.edges.metadata = {**self.edges.metadata, "contact_table": None}
        self.table = None
        self.accepted = np.zeros(0, bool)
        self.results.value = {c: [] for c in _SHOWN}
        self.plot.clear()
        with self.accept.changed.blocked():
            self.accept.value = False

    def _failed(self, exc: Exception) -> None:
        self._clear()
        self.status.value = f"error: {exc}"
        notify("error", f"katimage RICM: {exc}")
        reveal(self, self.status)

    def _show(self, src, image, ready) -> None:
        table, accepted, vectors, summary, plot = ready
        self._clear()
        self.table, self.px_um_used, self._image, self._layer = table, src.px_um, image, src.layer
        self._frame, self._name = src.frame, src.name(src.frame)
        self.accepted = accepted
        self._draw_edges(vectors)
        self._fill_table(summary)
        self.contact.max = max(len(table) - 1, 0)
        if plot is not None:
            with self.contact.changed.blocked(), self.accept.changed.blocked():
                self.contact.value = 0
                self.accept.value = bool(self.accepted[0])
            self.plot.show(plot)
        if not self.accepted.all():
            notify("warning", f"katimage RICM, {self.status.value}")
        reveal(self, self.status, self.results, self.plot)
        return table

    def _edge_colours(self) -> np.ndarray:
        from napari.utils.colormaps.standardize_color import transform_color

        return np.repeat(transform_color([_EDGE[bool(a)] for a in self.accepted] or ["red"]),
                         OUTLINE_SEGMENTS, axis=0)[: len(self.accepted) * OUTLINE_SEGMENTS]

    def _draw_edges(self, vectors: np.ndarray) -> None:
        """Draw the contact edges (a polygon per contact, green accepted / red not) in the
        Vectors layer '<image> contacts', on the image's scale, translate and frame (the
        layer is updated in place when it exists). A Vectors layer draws no text: napari
        then builds no font atlas on the main thread, as a Shapes layer does."""
        layer = self._layer
        name = f"{layer.name} contacts"
        width = max(2.0, min(layer.data.shape[-2:]) / 250)  # [px of the image]: visible at any zoom-out
        meta = {"contact_table": self.table, "source_layer": layer.name}
        edges = self.viewer.layers[name] if name in self.viewer.layers else None
        if edges is not None and (edges.ndim != layer.ndim or "contact_table" not in edges.metadata
                                  or not hasattr(edges, "vector_style")):
            self.viewer.layers.remove(edges)
            edges = None
        colours = self._edge_colours()
        if edges is None:
            edges = self.viewer.add_vectors(vectors, ndim=layer.ndim, name=name, scale=tuple(layer.scale),
                                            translate=tuple(layer.translate), units=tuple(layer.units),
                                            edge_width=width, edge_color=colours if len(vectors) else "red",
                                            vector_style="line", length=1.0, metadata=meta)
            edges.mouse_drag_callbacks.append(self._clicked)
        else:
            edges.scale, edges.translate, edges.units = tuple(layer.scale), tuple(layer.translate), tuple(layer.units)
            edges.edge_width = width
            edges.metadata = meta
            edges.data = vectors
            if len(vectors):
                edges.edge_color = colours
        self.edges = edges

    def _fill_table(self, summary: str | None = None) -> None:
        t = self.table
        cols = {c: [f"{v:.4g}" if isinstance(v, float) else v for v in t[c].tolist()] for c in _SHOWN}
        cols = {"contact": cols.pop("contact"), "accepted": self.accepted.tolist(), **cols}
        self.results.value = cols
        summary = summary_text(self.table, self.accepted) if summary is None else summary
        self.status.value = f"{self._name}: {summary}"

    def select(self, i: int):
        """Show contact ``i``: its radial profile with a0 (and r1) marked, drawn in a
        worker (returned; None when there is no such contact)."""
        if self.table is None or not len(self.table) or not 0 <= i < len(self.table):
            return None
        with self.contact.changed.blocked(), self.accept.changed.blocked():
            self.contact.value = i
            self.accept.value = bool(self.accepted[i])
        try:
            optics = self.optics()
        except KatimageError as exc:
            self.status.value = f"error: {exc}"
            return None
        return self.plot.draw_async(_profile_drawer(self.table, i, self._image, self.px_um_used, optics,
                                                    self.a0_max_um.value, self.R_um.value or 25.0))

    def set_accepted(self, i: int, accepted: bool) -> None:
        """Accept or reject contact ``i`` by hand (a contact without a0 cannot be accepted)."""
        if self.table is None or not 0 <= i < len(self.table):
            return
        if accepted and float(self.table["a0_um"][i]) <= 0:
            self.status.value = f"contact {i} has no a0 ({self.table['status'][i]}); it cannot be accepted"
            with self.accept.changed.blocked():
                self.accept.value = False
            return
        self.accepted[i] = accepted
        self.edges.edge_color = self._edge_colours()
        self._fill_table()

    def accepted_table(self):
        """The contact table with the ``accepted`` column."""
        if self.table is None:
            raise KatimageError("no contacts measured yet: press 'detect and measure contacts'")
        return with_accepted(self.table, self.accepted)

    def export(self, path) -> None:
        """Write the contact table (+ ``accepted``) as CSV."""
        try:
            self.accepted_table().to_csv(path)
            self.status.value = f"wrote {Path(path).name}"
        except KatimageError as exc:
            self.status.value = f"error: {exc}"
            notify("error", f"katimage RICM export: {exc}")

    def _clicked(self, layer, event) -> None:
        if self.table is None or self._layer is None:
            return
        y, x = (np.asarray(self._layer.world_to_data(event.position))[-2:] + 0.5) * self.px_um_used
        i = nearest_contact(self.table, float(y), float(x))
        if i is not None:
            self.select(i)
