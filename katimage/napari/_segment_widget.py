"""Segmentation dock widget: the batch's pipeline, stage by stage, on the current image.

Stages are chosen from the registry and ordered (``filter* -> threshold -> split? ->
label -> measure``); each stage gets a form generated from its parameters
(:class:`~katimage.napari._forms.PluginForm`). A live preview (debounced) segments the
image, or for a large one the tile in view, and says so; "Run" segments the whole image.
The output is a Labels layer scaled in um whose ``features`` are the particle table,
coloured by flag (accepted / unresolved / edge) or outlined. Clicking a particle shows its
row. The pipeline loads from and saves to the batch's TOML (``[[stages]]`` tables).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from magicgui import widgets

from katimage.errors import KatimageError
from katimage.napari._common import ImageSource
from katimage.napari._forms import PluginForm
from katimage.napari._segmentation import (
    features_of,
    flag_colour_dict,
    flags_of,
    insert_position,
    preview_window,
    row_text,
    stage_kind_of,
)

if TYPE_CHECKING:  # pragma: no cover
    import napari

__all__ = ["SegmentationWidget"]

PREVIEW_MAX_PX = 1024
DEBOUNCE_MS = 400


class _StageRow(widgets.Container):
    """One stage: name chooser, move up/down, remove, and its parameter form."""

    def __init__(self, owner: "SegmentationWidget", spec: dict[str, Any]) -> None:
        from katimage.registry import available

        self.owner = owner
        params = dict(spec)
        name = params.pop("use")
        self.name_box = widgets.ComboBox(choices=list(available("stage")), value=name, label="stage",
                                         tooltip="stage plugin (katimage plugins stage -v lists them)")
        self.up = widgets.PushButton(text="↑", tooltip="move up")
        self.down = widgets.PushButton(text="↓", tooltip="move down")
        self.remove = widgets.PushButton(text="✕", tooltip="remove this stage")
        head = widgets.Container(widgets=[self.name_box, self.up, self.down, self.remove], layout="horizontal",
                                 labels=False)
        head.margins = (0, 0, 0, 0)
        self.form = PluginForm("stage", name, params)
        super().__init__(widgets=[head, self.form], labels=False)
        self.name_box.changed.connect(self._rename)
        self.up.clicked.connect(lambda: owner._move(self, -1))
        self.down.clicked.connect(lambda: owner._move(self, +1))
        self.remove.clicked.connect(lambda: owner._remove(self))
        self.form.changed.connect(lambda *_: owner._edited())

    def _rename(self, name: str) -> None:
        del self[-1]  # the old form
        self.form = PluginForm("stage", name)
        self.form.changed.connect(lambda *_: self.owner._edited())
        self.append(self.form)
        self.owner._edited()

    def to_dict(self) -> dict[str, Any]:
        return self.form.to_dict()


class SegmentationWidget(widgets.Container):
    """napari dock widget running a katimage segmentation pipeline on an image layer.

    Parameters
    ----------
    napari_viewer : napari.viewer.Viewer

    Notes
    -----
    Testable entry points: :meth:`pipeline`, :meth:`set_pipeline`, :meth:`run`
    (whole image), :meth:`preview` (tile), :meth:`save_pipeline`, :meth:`load_pipeline`.
    """

    def __init__(self, napari_viewer: "napari.viewer.Viewer") -> None:
        from qtpy.QtCore import QTimer

        from katimage.registry import available

        self.viewer = napari_viewer
        self.source = ImageSource(napari_viewer)
        self.stages_box = widgets.Container(labels=False)
        self.add_box = widgets.ComboBox(label="add stage", choices=list(available("stage")))
        self.add_button = widgets.PushButton(text="add")
        add_row = widgets.Container(widgets=[self.add_box, self.add_button], layout="horizontal", labels=False)
        self.pipeline_file = widgets.FileEdit(label="pipeline", mode="w", filter="*.toml",
                                              tooltip="pipeline TOML ([[stages]] tables, as the batch reads)")
        self.load_button = widgets.PushButton(text="load pipeline")
        self.save_button = widgets.PushButton(text="save pipeline")
        self.default_button = widgets.PushButton(text="default pipeline")
        file_row = widgets.Container(widgets=[self.load_button, self.save_button, self.default_button],
                                     layout="horizontal", labels=False)
        self.live = widgets.CheckBox(value=False, text="live preview",
                                     tooltip=f"re-segment {DEBOUNCE_MS} ms after an edit (large images: the tile in view)")
        self.outline = widgets.CheckBox(value=False, text="outline particles", tooltip="contours instead of filled labels")
        self.run_button = widgets.PushButton(text="run on the whole image")
        self.status = widgets.Label(value="")
        self.row = widgets.TextEdit(value="", tooltip="particle-table row of the clicked particle")
        self.row.native.setReadOnly(True)
        super().__init__(widgets=[
            self.source, self.stages_box, add_row, self.pipeline_file, file_row,
            widgets.Container(widgets=[self.live, self.outline], layout="horizontal", labels=False),
            self.run_button, self.status, self.row,
        ])
        self._timer = QTimer()
        self._timer.setSingleShot(True)
        self._timer.setInterval(DEBOUNCE_MS)
        self._timer.timeout.connect(self.preview)
        self.add_button.clicked.connect(lambda: self.add_stage(self.add_box.value))
        self.load_button.clicked.connect(lambda: self.load_pipeline(self.pipeline_file.value))
        self.save_button.clicked.connect(lambda: self.save_pipeline(self.pipeline_file.value))
        self.default_button.clicked.connect(self.set_default_pipeline)
        self.run_button.clicked.connect(self.run)
        self.outline.changed.connect(self._restyle)
        self.source.changed.connect(self._edited)
        self.live.changed.connect(self._edited)
        self.set_default_pipeline()

    # -- stages ---------------------------------------------------------------------
    def _rows(self) -> list[_StageRow]:
        return list(self.stages_box)

    def pipeline_dict(self) -> dict[str, Any]:
        """The pipeline as the batch's TOML tables: ``{"stages": [...]}``."""
        return {"stages": [row.to_dict() for row in self._rows()]}

    def pipeline(self):
        """The :class:`katimage.segment.Pipeline` the forms describe (ConfigError if invalid)."""
        from katimage.segment import Pipeline

        return Pipeline.from_dict(self.pipeline_dict(), where="segmentation widget")

    def set_pipeline(self, pipeline) -> None:
        """Show ``pipeline`` (a Pipeline or its ``{"stages": [...]}`` dict) in the forms."""
        tables = pipeline.to_dict()["stages"] if hasattr(pipeline, "to_dict") else pipeline["stages"]
        with self.changed.blocked():
            self.stages_box.clear()
            for spec in tables:
                self.stages_box.append(_StageRow(self, dict(spec)))
        self._edited()

    def set_default_pipeline(self) -> None:
        from katimage.segment import default_pipeline

        self.set_pipeline(default_pipeline())

    def add_stage(self, name: str) -> None:
        kinds = [stage_kind_of(r.name_box.value) for r in self._rows()]
        self.stages_box.insert(insert_position(kinds, stage_kind_of(name)), _StageRow(self, {"use": name}))
        self._edited()

    def _move(self, row: _StageRow, step: int) -> None:
        rows = self._rows()
        i = rows.index(row)
        j = i + step
        if 0 <= j < len(rows):
            specs = [r.to_dict() for r in rows]
            specs[i], specs[j] = specs[j], specs[i]
            self.set_pipeline({"stages": specs})

    def _remove(self, row: _StageRow) -> None:
        self.set_pipeline({"stages": [r.to_dict() for r in self._rows() if r is not row]})

    def load_pipeline(self, path) -> None:
        """Load a pipeline TOML file (the batch's ``[[stages]]`` format)."""
        from katimage.segment import Pipeline

        try:
            self.set_pipeline(Pipeline.from_toml(path))
            self.status.value = f"loaded {Path(path).name}"
        except KatimageError as exc:
            self._error(exc)

    def save_pipeline(self, path) -> None:
        """Save the pipeline as TOML that ``katimage measure --pipeline`` and ``kat.toml`` read."""
        try:
            self.pipeline().to_toml(path)
            self.status.value = f"saved {Path(path).name}"
        except KatimageError as exc:
            self._error(exc)

    # -- running --------------------------------------------------------------------
    def _edited(self, *_: Any) -> None:
        if self.live.value:
            self._timer.start()

    def _error(self, exc: Exception) -> None:
        self.status.value = f"error: {exc}"

    def run(self, *_: Any):
        """Segment the whole current image; returns the Labels layer (None on error)."""
        return self._segment(tile=False)

    def preview(self, *_: Any):
        """Segment the current image, or its tile in view when it is large."""
        return self._segment(tile=True)

    def _segment(self, tile: bool):
        try:
            pipe = self.pipeline()
            layer, image, px, name, frame = self.source.current()
            window = None
            if tile:
                camera = self.viewer.scene.camera if hasattr(self.viewer, "scene") else self.viewer.camera  # napari >= 0.9
                centre = layer.world_to_data(camera.center)[-2:]
                window = preview_window(image.shape, centre, PREVIEW_MAX_PX)
            sub = image if window is None else image[window]
            res = pipe.run(sub, px, name=name, keep_intermediates=False)
        except KatimageError as exc:
            self._error(exc)
            return None
        offset = (0, 0) if window is None else (window[0].start, window[1].start)
        labels_layer = self._show(layer, res, px, offset, name, preview=tile, frame=frame)
        n = len(res.table)
        flags = flags_of(res.table)
        counts = ", ".join(f"{int(np.sum(flags == f))} {f}" for f in ("accepted", "unresolved", "edge"))
        where = "" if window is None else (
            f" - preview of the tile rows {window[0].start}:{window[0].stop}, cols "
            f"{window[1].start}:{window[1].stop} of {image.shape[0]}x{image.shape[1]} px (run for the whole image)")
        self.status.value = f"{n} particles ({counts}) at {px:g} um/px{where}"
        return labels_layer

    def _show(self, image_layer, res, px_um: float, offset, name: str, *, preview: bool, frame):
        from napari.utils.colormaps import DirectLabelColormap

        layer_name = f"{image_layer.name} particles"
        scale = (px_um, px_um)
        translate = tuple(np.asarray(image_layer.translate[-2:]) + np.asarray(offset) * px_um)
        meta = {"particle_table": res.table, "px_um": px_um, "image": name, "preview": preview, "frame": frame,
                "pipeline": self.pipeline_dict(), "source": image_layer.metadata.get("path")}
        colormap = DirectLabelColormap(color_dict=flag_colour_dict(res.table))
        if layer_name in self.viewer.layers:
            out = self.viewer.layers[layer_name]
            out.data = res.labels
            out.scale, out.translate = scale, translate
            out.metadata = meta
            out.features = features_of(res.table)
            out.colormap = colormap
        else:
            out = self.viewer.add_labels(res.labels, name=layer_name, scale=scale, translate=translate,
                                         units=("um", "um"), features=features_of(res.table), metadata=meta,
                                         colormap=colormap, opacity=0.6)
            out.mouse_drag_callbacks.append(self._clicked)
        out.contour = 2 if self.outline.value else 0
        return out

    def _restyle(self, *_: Any) -> None:
        for layer in self.viewer.layers:
            if "particle_table" in layer.metadata and hasattr(layer, "contour"):
                layer.contour = 2 if self.outline.value else 0

    def show_particle(self, layer, label: int) -> str:
        """Show (and return) the particle-table row of ``label`` of a particles layer."""
        text = row_text(layer.metadata["particle_table"], int(label or 0))
        self.row.value = text
        if label:
            layer.selected_label = int(label)
        return text

    def _clicked(self, layer, event) -> None:
        value = layer.get_value(event.position, world=True)
        if value is not None:
            self.show_particle(layer, int(value))
