"""PSD / d_C dock: a before set and an after set (segmented layers or folders), their Q0
and Q3 cumulative curves, the retention curve, d_C with its interval and Gamma (Eq. 12)
for the entered velocity and materials -- computed by :func:`katimage.dc.detect`, the
function behind ``katimage dc`` and the batch."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from magicgui import widgets

from katimage.errors import KatimageError
from katimage.napari._common import FigureBox, MaterialsBox
from katimage.napari._dc import folder_table, layers_table, result_text
from katimage.napari._forms import PluginForm

if TYPE_CHECKING:  # pragma: no cover
    import napari

__all__ = ["DcWidget"]


class _SetBox(widgets.Container):
    """One particle set: segmented layers, or a folder (particle CSVs or images)."""

    def __init__(self, viewer, name: str) -> None:
        self.viewer, self.set_name = viewer, name
        self.kind = widgets.RadioButtons(choices=["layers", "folder"], value="layers", orientation="horizontal",
                                         label=f"{name} from")
        self.layers = widgets.Select(choices=self._particle_layers, label=f"{name} layers",
                                     tooltip="layers made by the segmentation widget ('run on the whole image')")
        self.folder = widgets.FileEdit(mode="d", label=f"{name} folder",
                                       tooltip="particle CSVs of 'katimage measure', or images (measured with the "
                                               "default pipeline or the pipeline file below)")
        super().__init__(widgets=[self.kind, self.layers, self.folder])
        self.margins = (0, 0, 0, 0)
        for ev in (viewer.layers.events.inserted, viewer.layers.events.removed):
            ev.connect(lambda *_: self.layers.reset_choices())

    def _particle_layers(self, *_: Any) -> list:
        return [layer for layer in self.viewer.layers if "particle_table" in layer.metadata]

    def table(self, pipeline=None):
        if self.kind.value == "layers":
            return layers_table(self.layers.value, where=self.set_name)
        return folder_table(self.folder.value, pipeline=pipeline, where=self.set_name)


class DcWidget(widgets.Container):
    """napari dock widget: d_C and Gamma of one impact from particle sets before and after.

    Testable entry point: :meth:`compute` (returns the :class:`katimage.dc.DcResult`).
    """

    def __init__(self, napari_viewer: "napari.viewer.Viewer") -> None:
        from katimage.registry import available

        self.viewer = napari_viewer
        self.before = _SetBox(napari_viewer, "before")
        self.after = _SetBox(napari_viewer, "after")
        self.pipeline_file = widgets.FileEdit(label="pipeline (folders)", mode="r", filter="*.toml", value="",
                                              tooltip="pipeline TOML for folders of images (empty: default pipeline)")
        self.velocity = widgets.FloatSpinBox(label="velocity_m_s", value=1.4, min=1e-3, max=1e3, step=0.01,
                                             tooltip="impact velocity [m/s]")
        self.velocity.native.setDecimals(4)
        self.sigma_velocity = widgets.FloatSpinBox(label="sigma_velocity_m_s", value=0.0, min=0.0, max=1e3,
                                                   step=0.01, tooltip="standard uncertainty of the velocity [m/s]")
        self.sigma_velocity.native.setDecimals(4)
        self.materials = MaterialsBox("316l", "upvc", label="materials")
        self.estimator_box = widgets.ComboBox(label="estimator", choices=list(available("estimator")),
                                              value="survival_fit")
        self.estimator_form = PluginForm("estimator", "survival_fit")
        self.form_holder = widgets.Container(widgets=[self.estimator_form], labels=False)
        self.confidence = widgets.FloatSpinBox(label="confidence", value=0.9, min=0.5, max=0.999, step=0.01)
        self.seed = widgets.SpinBox(label="seed", value=0, min=0, max=2**31 - 1, tooltip="bootstrap seed")
        self.compute_button = widgets.PushButton(text="compute d_C and Gamma")
        self.result_box = widgets.TextEdit(value="")
        self.result_box.native.setReadOnly(True)
        self.plot = FigureBox(3.2)
        super().__init__(widgets=[
            self.before, self.after, self.pipeline_file, self.velocity, self.sigma_velocity, self.materials,
            self.estimator_box, self.form_holder, self.confidence, self.seed, self.compute_button,
            self.result_box, self.plot,
        ])
        self.result = None
        self.estimator_box.changed.connect(self._new_estimator)
        self.compute_button.clicked.connect(self.compute)

    def _new_estimator(self, name: str) -> None:
        self.form_holder.clear()
        self.estimator_form = PluginForm("estimator", name)
        self.form_holder.append(self.estimator_form)

    def _pipeline(self):
        from katimage.segment import Pipeline

        path = self.pipeline_file.value
        return Pipeline.from_toml(path) if path and str(path) not in ("", ".") and path.is_file() else None

    def compute(self, *_: Any):
        """Run :func:`katimage.dc.detect` on the two sets; show the numbers and the curves."""
        from katimage.dc import detect, make_data
        from katimage.dc.plot import draw_psd, draw_retention

        try:
            pipe = self._pipeline()
            before, after = self.before.table(pipe), self.after.table(pipe)
            data = make_data(before, after)
            res = detect(data, pair=self.materials.pair(), v_m_s=self.velocity.value,
                         sigma_v_m_s=self.sigma_velocity.value, estimator=self.estimator_form.plugin(),
                         confidence=self.confidence.value, seed=int(self.seed.value))
        except KatimageError as exc:
            self.result_box.value = f"error: {exc}"
            return None
        self.result = res
        self.result_box.value = result_text(res)
        fig = self.plot.figure
        fig.clear()
        ax1, ax2 = fig.subplots(1, 2)
        draw_psd(ax1, data, res)
        draw_retention(ax2, data, res)
        self.plot.draw()
        return res
