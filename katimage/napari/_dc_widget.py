"""PSD / d_C dock: a before set and an after set (segmented layers or folders), their Q0
and Q3 cumulative curves, the retention curve, d_C with its interval and Gamma (Eq. 12)
for the entered velocity and materials -- computed by :func:`katimage.dc.detect`, the
function behind ``katimage dc`` and the batch."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from magicgui import widgets

from katimage.errors import KatimageError
from katimage.napari._common import (
    BoundedFloat,
    FigureBox,
    MaterialsBox,
    Runner,
    notify,
    reveal,
    scrolled,
    wrapping_label,
)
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
        return [layer for layer in self.viewer.layers
                if "particle_table" in layer.metadata and not layer.metadata.get("preview")
                and not layer.metadata.get("stale")]

    def table(self, pipeline=None):
        if self.kind.value == "layers":
            return layers_table(self.layers.value, where=self.set_name)
        return folder_table(self.folder.value, pipeline=pipeline, where=self.set_name)


class DcWidget(widgets.Container):
    """napari dock widget: d_C and Gamma of one impact from particle sets before and after.

    Testable entry point: :meth:`compute` starts the worker and returns it (None when
    refused at once); the :class:`katimage.dc.DcResult` is in :attr:`result` once
    :attr:`busy` is False.
    """

    def __init__(self, napari_viewer: "napari.viewer.Viewer") -> None:
        from katimage.registry import available

        self.viewer = napari_viewer
        self.before = _SetBox(napari_viewer, "before")
        self.after = _SetBox(napari_viewer, "after")
        self.pipeline_file = widgets.FileEdit(label="pipeline (folders)", mode="r", filter="*.toml", value="",
                                              tooltip="pipeline TOML for folders of images (empty: default pipeline)")
        self.velocity = BoundedFloat("velocity_m_s", 1.4, 1e-3, 1e3, "m/s", tooltip="impact velocity")
        self.sigma_velocity = BoundedFloat("sigma_velocity_m_s", 0.0, 0.0, 1e3, "m/s",
                                           tooltip="standard uncertainty of the velocity")
        self.materials = MaterialsBox("316l", "upvc", label="materials")
        self.estimator_box = widgets.ComboBox(label="estimator", choices=list(available("estimator")),
                                              value="survival_fit")
        self.estimator_form = PluginForm("estimator", "survival_fit")
        self.form_holder = widgets.Container(widgets=[self.estimator_form], labels=False)
        self.confidence = BoundedFloat("confidence", 0.9, 0.5, 0.999, "-", decimals=3,
                                       tooltip="confidence level of the intervals")
        self.seed = widgets.SpinBox(label="seed [-]", value=0, min=0, max=2**31 - 1, tooltip="bootstrap seed")
        self.compute_button = widgets.PushButton(text="compute d_C and Gamma")
        self.compute_button.native.setText("compute d_C and Gamma")  # magicgui turns "_" into a space
        self.result_box = wrapping_label()
        self.runner = Runner(self.compute_button, self.result_box)
        self.plot = FigureBox(7.0)
        super().__init__(labels=False)
        self.body = scrolled(self, [
            self.before, self.after, self.pipeline_file, self.velocity, self.sigma_velocity, self.materials,
            self.estimator_box, self.form_holder, self.confidence, self.seed,
            widgets.Container(widgets=[self.compute_button, self.runner.cancel_button], layout="horizontal",
                              labels=False),
            self.result_box, self.plot,
        ])
        self.result = None
        self.estimator_box.changed.connect(self._new_estimator)
        self.compute_button.clicked.connect(self.compute)

    @property
    def busy(self) -> bool:
        return self.runner.busy

    def _new_estimator(self, name: str) -> None:
        self.form_holder.clear()
        self.estimator_form = PluginForm("estimator", name)
        self.form_holder.append(self.estimator_form)

    def _pipeline(self):
        from katimage.segment import Pipeline

        path = self.pipeline_file.value
        return Pipeline.from_toml(path) if path and str(path) not in ("", ".") and path.is_file() else None

    def compute(self, *_: Any):
        """Run :func:`katimage.dc.detect` on the two sets in a worker; then show the
        numbers, the verdict and the curves. Returns the worker."""
        from katimage.dc import detect, make_data

        try:
            pipe = self._pipeline()
            kwargs = dict(pair=self.materials.pair(), v_m_s=self.velocity.checked(),
                          sigma_v_m_s=self.sigma_velocity.checked(), estimator=self.estimator_form.plugin(),
                          confidence=self.confidence.checked(), seed=int(self.seed.value))
            # layer tables are read here (main thread); folders are read in the worker
            sets = [s.table(pipe) if s.kind.value == "layers" else s for s in (self.before, self.after)]
        except KatimageError as exc:
            self._failed(exc)
            return None

        width = self.plot.width_px()

        def work():
            tables = []
            for s in sets:
                yield f"reading the {getattr(s, 'set_name', 'layer')} set"
                tables.append(s if not isinstance(s, _SetBox) else s.table(pipe))
            yield "detecting d_C"
            data = make_data(*tables)
            res = detect(data, **kwargs)
            return res, self.plot.render(lambda fig: _draw_curves(fig, data, res), width)

        return self.runner.start(work, desc="d_C and Gamma", total=3, done=self._show, failed=self._failed)

    def _failed(self, exc: Exception) -> None:
        self.result = None
        self.plot.clear()
        self.result_box.value = f"error: {exc}"
        notify("error", f"katimage d_C: {exc}")
        reveal(self, self.result_box)

    def _show(self, out) -> None:
        res, picture = out
        self.result = res
        text = result_text(res)
        self.result_box.value = text
        self.plot.show(picture)
        if res.status != "ok" or res.warnings:
            notify("warning", f"katimage d_C: {text}")
        reveal(self, self.result_box, self.plot)


def _draw_curves(fig, data, res) -> None:
    """The batch's PSD and retention panels (:mod:`katimage.dc.plot`), laid out for a dock:
    legends under the axes, not over the curves, and titles that fit (drawn in a worker)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    from katimage.dc.plot import draw_psd, draw_retention

    ax1, ax2 = fig.subplots(2, 1)
    draw_psd(ax1, data, res)
    draw_retention(ax2, data, res)
    for ax in (ax1, ax2):
        if ax.get_legend() is not None:
            ax.get_legend().remove()
            ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=3, frameon=False,
                      borderaxespad=0.0, handlelength=1.5, columnspacing=1.0)
        if ax.get_xscale() == "log":  # plain 10, 20, 50 um labels that do not overlap
            ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
            ax.xaxis.set_minor_formatter(NullFormatter())
        title = ax.get_title()
        if len(title) > 40:
            ax.set_title(title.replace(", ", "\n", 1), fontsize=8)
