"""RICM dock widget: detect the contacts of the current image, a0 by an edge method
(default ``jkr_fit``), R and Gamma by Eq. 14 per contact; the fitted contact edges as a
Shapes layer of ellipses, the radial profile of the chosen contact, accept/reject by hand
and CSV export (the ``katimage contact`` table plus the ``accepted`` column)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from magicgui import widgets

from katimage.errors import KatimageError
from katimage.napari._common import BoundedFloat, FigureBox, ImageSource, MaterialsBox, Runner, notify, wrapping_label
from katimage.napari._forms import PluginForm
from katimage.napari._ricm import accepted_default, contact_ellipses, nearest_contact, summary_text, with_accepted

if TYPE_CHECKING:  # pragma: no cover
    import napari

__all__ = ["RicmWidget"]

_SHOWN = ("contact", "status", "a0_um", "a0_err_um", "R_um", "gamma_J_m2", "gamma_err_J_m2")
_EDGE = {True: "lime", False: "red"}
TABLE_ROWS = 6  # rows of the contact table visible without scrolling


def _short(text: str, n: int = 60) -> str:
    return text if len(text) <= n else text[: n - 3] + "..."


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
        super().__init__(widgets=[
            self.source, self.R_um, self.materials, self.wavelength_um, self.n_substrate, self.n_medium,
            self.n_sphere, self.ina, self.a0_max_um, self.method_box, self.method_holder,
            widgets.Container(widgets=[self.measure_button, self.runner.cancel_button], layout="horizontal",
                              labels=False),
            self.status, self.results, widgets.Container(widgets=[self.contact, self.accept], layout="horizontal"),
            self.plot, widgets.Container(widgets=[self.csv, self.export_button], layout="horizontal"),
        ])
        self.table = None
        self.accepted = np.zeros(0, bool)
        self.px_um_used = None
        self._image = None
        self._layer = None
        self.shapes = None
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

        def work():
            yield "detecting and measuring"
            table = measure_contacts(image, src.px_um, **kwargs)
            yield "drawing"
            return table

        return self.runner.start(work, desc=f"RICM contacts of {src.label}", total=2,
                                 done=lambda table: self._show(src, image, table), failed=self._failed)

    def _clear(self) -> None:
        """Remove the previous result (table, overlay, plot): nothing stale stays on screen."""
        if self.shapes is not None and self.shapes in self.viewer.layers:
            self.shapes.data = []  # emptied, not removed: the layer keeps its place and settings
            self.shapes.metadata = {**self.shapes.metadata, "contact_table": None}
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

    def _show(self, src, image, table) -> None:
        self._clear()
        self.table, self.px_um_used, self._image, self._layer = table, src.px_um, image, src.layer
        self._frame, self._name = src.frame, src.name(src.frame)
        self.accepted = accepted_default(table)
        self._draw_shapes()
        self._fill_table()
        self.contact.max = max(len(table) - 1, 0)
        self.select(0)
        if not self.accepted.all():
            notify("warning", f"katimage RICM, {self.status.value}")
        return table

    def _draw_shapes(self) -> None:
        """Draw the contact edges in the layer '<image> contacts', on the image's scale,
        translate and frame (the layer is updated in place when it exists)."""
        layer = self._layer
        name = f"{layer.name} contacts"
        ellipses = contact_ellipses(self.table, self.px_um_used)
        if self._frame is not None:  # on the measured frame of a stack only
            ellipses = [np.column_stack([np.full(len(e), float(self._frame)), e]) for e in ellipses]
        colours = [_EDGE[bool(a)] for a in self.accepted]
        width = max(2.0, min(layer.data.shape[-2:]) / 250)  # [px of the image]: visible at any zoom-out
        meta = {"contact_table": self.table, "source_layer": layer.name}
        shapes = self.viewer.layers[name] if name in self.viewer.layers else None
        if shapes is not None and shapes.ndim != layer.ndim:
            self.viewer.layers.remove(shapes)
            shapes = None
        if shapes is None:
            shapes = self.viewer.add_shapes(ndim=layer.ndim, name=name, scale=tuple(layer.scale),
                                            translate=tuple(layer.translate), units=tuple(layer.units),
                                            face_color="transparent", metadata=meta)
            shapes.mouse_drag_callbacks.append(self._clicked)
        else:
            shapes.data = []
            shapes.scale, shapes.translate, shapes.units = tuple(layer.scale), tuple(layer.translate), tuple(layer.units)
            shapes.metadata = meta
        if ellipses:
            shapes.add_ellipses(ellipses, edge_width=width, edge_color=colours, face_color="transparent")
        self.shapes = shapes

    def _fill_table(self) -> None:
        t = self.table
        cols = {c: [f"{v:.4g}" if isinstance(v, float) else v for v in t[c].tolist()] for c in _SHOWN}
        cols = {"contact": cols.pop("contact"), "accepted": self.accepted.tolist(), **cols}
        self.results.value = cols
        self.status.value = f"{self._name}: {summary_text(self.table, self.accepted)}"

    def select(self, i: int) -> None:
        """Show contact ``i``: its radial profile with a0 (and r1) marked."""
        if self.table is None or not len(self.table) or not 0 <= i < len(self.table):
            return
        with self.contact.changed.blocked(), self.accept.changed.blocked():
            self.contact.value = i
            self.accept.value = bool(self.accepted[i])
        self._plot_profile(i)

    def _plot_profile(self, i: int) -> None:
        from katimage.ricm.measure import window_radius_um
        from katimage.ricm.optics import first_ring_radius_um
        from katimage.ricm.profile import radial_profile

        row = next(self.table.filter([i]).rows())
        px = self.px_um_used
        R = row["R_um"] or (self.R_um.value or 25.0)
        centre = (row["y_um"] / px - 0.5, row["x_um"] / px - 0.5)
        prof = radial_profile(self._image, centre, px, window_radius_um(R, self.a0_max_um.value))
        fig = self.plot.figure
        fig.clear()
        ax = fig.add_subplot()
        ax.errorbar(prof.r_um, prof.mean, yerr=prof.sem, fmt=".", ms=3, lw=0.6, color="0.2", label="radial profile")
        if row["a0_um"] > 0:
            ax.axvspan(row["a0_um"] - row["a0_err_um"], row["a0_um"] + row["a0_err_um"], color="tab:green", alpha=0.25)
            ax.axvline(row["a0_um"], color="tab:green", label=f"a0 = {row['a0_um']:.3f} um ({row['method']})")
        if R:
            ax.axvline(float(first_ring_radius_um(R, self.optics())), color="tab:orange", ls="--",
                       label="r1 (first bright ring, rigid sphere)")
        ax.set_xlabel("r [um]")
        ax.set_ylabel("intensity")
        g = f", Gamma = {row['gamma_J_m2']:.3g} J/m2" if row["gamma_J_m2"] > 0 else ""
        ax.set_title(f"contact {row['contact']}: R = {R:.3g} um{g}\n{_short(row['status'])}", fontsize=8)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2, frameon=False)
        self.plot.draw()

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
        self.shapes.edge_color = [_EDGE[bool(a)] for a in self.accepted]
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
