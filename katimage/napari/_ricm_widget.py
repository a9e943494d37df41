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
from katimage.napari._common import FigureBox, ImageSource, MaterialsBox
from katimage.napari._forms import PluginForm
from katimage.napari._ricm import accepted_default, contact_ellipses, nearest_contact, summary_text, with_accepted

if TYPE_CHECKING:  # pragma: no cover
    import napari

__all__ = ["RicmWidget"]

_SHOWN = ("contact", "a0_um", "a0_err_um", "R_um", "gamma_J_m2", "gamma_err_J_m2", "status")
_EDGE = {True: "lime", False: "red"}


class RicmWidget(widgets.Container):
    """napari dock widget measuring RICM contacts with :func:`katimage.ricm.measure.measure_contacts`.

    Testable entry points: :meth:`measure` (returns the contact table), :meth:`set_accepted`,
    :meth:`select`, :meth:`export`; :attr:`table` and :attr:`accepted` hold the state.
    """

    def __init__(self, napari_viewer: "napari.viewer.Viewer") -> None:
        from katimage.registry import available

        self.viewer = napari_viewer
        self.source = ImageSource(napari_viewer)
        self.R_um = widgets.FloatSpinBox(label="R_um", value=25.0, min=0.0, max=1e4, step=0.1,
                                         tooltip="sphere radius R [um] (0 = none: the method must fit R)")
        self.R_um.native.setSuffix(" um")
        self.materials = MaterialsBox("borosilicate", "borosilicate", label="materials")
        self.wavelength_um = widgets.FloatSpinBox(label="wavelength_um", value=0.546, min=0.2, max=2.0, step=0.001,
                                                  tooltip="vacuum wavelength [um]")
        self.wavelength_um.native.setDecimals(4)
        self.n_substrate = widgets.FloatSpinBox(label="n_substrate", value=1.52, min=1.0, max=4.0, step=0.01)
        self.n_medium = widgets.FloatSpinBox(label="n_medium", value=1.0, min=1.0, max=4.0, step=0.001,
                                             tooltip="gap medium: air 1.0, water 1.333")
        self.n_medium.native.setDecimals(4)
        self.n_sphere = widgets.LineEdit(label="n_sphere", value="1.51",
                                         tooltip="sphere index: 1.51 (glass), 316L or 2.7+3.7j (steel)")
        self.ina = widgets.FloatSpinBox(label="ina", value=0.5, min=0.0, max=1.5, step=0.01,
                                        tooltip="illumination numerical aperture (0 = plane wave)")
        self.a0_max_um = widgets.FloatSpinBox(label="a0_max_um", value=8.0, min=0.1, max=100.0, step=0.1,
                                              tooltip="largest contact radius searched [um]")
        self.method_box = widgets.ComboBox(label="edge method", choices=list(available("edge_method")),
                                           value="jkr_fit")
        self.method_form = PluginForm("edge_method", "jkr_fit")
        self.measure_button = widgets.PushButton(text="detect and measure contacts")
        self.contact = widgets.SpinBox(label="contact", value=0, min=0, max=0, tooltip="contact shown in the plot")
        self.accept = widgets.CheckBox(text="accepted", value=True, tooltip="use this contact in the summary")
        self.csv = widgets.FileEdit(label="export", mode="w", filter="*.csv")
        self.export_button = widgets.PushButton(text="export CSV")
        self.results = widgets.Table(value={c: [] for c in _SHOWN})
        self.status = widgets.Label(value="")
        self.plot = FigureBox(3.0)
        self.method_holder = widgets.Container(widgets=[self.method_form], labels=False)
        super().__init__(widgets=[
            self.source, self.R_um, self.materials, self.wavelength_um, self.n_substrate, self.n_medium,
            self.n_sphere, self.ina, self.a0_max_um, self.method_box, self.method_holder, self.measure_button,
            self.results, widgets.Container(widgets=[self.contact, self.accept], layout="horizontal"),
            self.plot, widgets.Container(widgets=[self.csv, self.export_button], layout="horizontal"), self.status,
        ])
        self.table = None
        self.accepted = np.zeros(0, bool)
        self.px_um_used = None
        self._image = None
        self.method_box.changed.connect(self._new_method)
        self.measure_button.clicked.connect(self.measure)
        self.contact.changed.connect(lambda i: self.select(int(i)))
        self.accept.changed.connect(lambda v: self.set_accepted(int(self.contact.value), bool(v)))
        self.export_button.clicked.connect(lambda: self.export(self.csv.value))

    def _new_method(self, name: str) -> None:
        self.method_holder.clear()
        self.method_form = PluginForm("edge_method", name)
        self.method_holder.append(self.method_form)

    def optics(self):
        from katimage.ricm.optics import Optics

        return Optics(self.wavelength_um.value, self.n_substrate.value, self.n_medium.value,
                      self.n_sphere.value.strip(), self.ina.value)

    # -- measuring ------------------------------------------------------------------
    def measure(self, *_: Any):
        """Detect and measure the contacts of the current image; returns the contact table."""
        from katimage.ricm.measure import measure_contacts

        try:
            layer, image, px, name, _ = self.source.current()
            R = self.R_um.value or None
            table = measure_contacts(image, px, R_um=R, pair=self.materials.pair(), optics=self.optics(),
                                     method=self.method_form.plugin(), image_name=name,
                                     a0_max_um=self.a0_max_um.value)
        except KatimageError as exc:
            self.status.value = f"error: {exc}"
            return None
        self.table, self.px_um_used, self._image, self._layer = table, px, image, layer
        self.accepted = accepted_default(table)
        self._draw_shapes()
        self._fill_table()
        self.contact.max = max(len(table) - 1, 0)
        self.select(0)
        return table

    def _draw_shapes(self) -> None:
        name = f"{self._layer.name} contacts"
        ellipses = contact_ellipses(self.table, self.px_um_used)
        colours = [_EDGE[bool(a)] for a in self.accepted]
        translate = tuple(self._layer.translate[-2:])
        if name in self.viewer.layers:
            self.viewer.layers.remove(name)
        layer = self.viewer.add_shapes(ellipses, shape_type="ellipse", name=name, edge_color=colours or "lime",
                                       face_color="transparent", edge_width=max(0.5, 0.1 * self.px_um_used),
                                       scale=(self.px_um_used, self.px_um_used), translate=translate,
                                       units=("um", "um"), metadata={"contact_table": self.table})
        layer.mouse_drag_callbacks.append(self._clicked)
        self.shapes = layer

    def _fill_table(self) -> None:
        t = self.table
        cols = {c: [f"{v:.4g}" if isinstance(v, float) else v for v in t[c].tolist()] for c in _SHOWN}
        cols["accepted"] = self.accepted.tolist()
        self.results.value = cols
        self.status.value = summary_text(self.table, self.accepted)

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
        ax.set_title(f"contact {row['contact']}: R = {R:.3g} um{g}\n{row['status']}", fontsize=8)
        ax.legend(fontsize=7)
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

    def _clicked(self, layer, event) -> None:
        if self.table is None:
            return
        y, x = np.asarray(event.position)[-2:]
        i = nearest_contact(self.table, float(y), float(x))
        if i is not None:
            self.select(i)
