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
from katimage.napari._common import ImageSource, Runner, notify, reveal, scrolled, wrapping_label
from katimage.napari._forms import PluginForm
from katimage.napari._segmentation import (
    add_position,
    combine_results,
    features_of,
    flag_colour_dict,
    flag_counts,
    legend_html,
    preview_window,
    row_text,
    stage_kind_of,
)

if TYPE_CHECKING:  # pragma: no cover
    import napari

__all__ = ["SegmentationWidget"]

PREVIEW_MAX_PX = 1024
DEBOUNCE_MS = 400
ROW_LINES = 14  # lines of the clicked-particle box

def _layer_pieces(labels: np.ndarray, table, index):
    """What a Labels layer needs, built in the worker so the main thread only assigns it:
    the labels (uint16 when they fit: napari then draws them without remapping every
    pixel), the features and the flag colour map (with its lookup table built)."""
    from napari.utils.colormaps import DirectLabelColormap

    if labels.size and int(labels.max()) < 2**16:
        labels = labels.astype(np.uint16)
    colormap = DirectLabelColormap(color_dict=flag_colour_dict(table, index=index))
    colormap.map(np.zeros(1, labels.dtype))  # napari caches the value -> colour map of this dtype: build it here
    _warm_vispy_lines()
    return labels, features_of(table, index), colormap


def _warm_vispy_lines() -> None:
    """Fill vispy's cache of line dash patterns (pure numpy), which the first Labels layer
    of a session builds on the main thread (its polygon overlay's lines): about 0.3 s."""
    try:
        from vispy.visuals.line.dash_atlas import DashAtlas
    except ImportError:  # pragma: no cover (another vispy layout: napari builds it then)
        return
    DashAtlas()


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
    Testable entry points: :meth:`pipeline`, :meth:`set_pipeline`, :meth:`run` (whole
    image, every frame of a stack) and :meth:`preview` (the tile in view of the frame in
    view) start a worker and return it (None when refused at once); :attr:`busy` is
    False again when the result is on screen, in :attr:`last_layer`.
    :meth:`save_pipeline`, :meth:`load_pipeline`, :meth:`show_particle`.
    """

    def __init__(self, napari_viewer: "napari.viewer.Viewer") -> None:
        from qtpy.QtCore import QTimer

        from katimage.registry import available

        self.viewer = napari_viewer
        self.source = ImageSource(napari_viewer)
        self.stages_box = widgets.Container(labels=False)
        self.add_box = widgets.ComboBox(label="add stage", choices=list(available("stage")),
                                        tooltip="a threshold, split, label or measure stage replaces the one "
                                                "of its kind; filters add up")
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
                                     tooltip=f"re-segment {DEBOUNCE_MS} ms after an edit, into the layer "
                                             f"'<image> preview' (large images: the tile in view)")
        self.outline = widgets.CheckBox(value=False, text="outline particles", tooltip="contours instead of filled labels")
        self.run_button = widgets.PushButton(text="run on the whole image",
                                             tooltip="segment the chosen image (every frame of a stack)")
        self.status = wrapping_label()
        self.runner = Runner(self.run_button, self.status)
        self.legend = wrapping_label()
        self.legend.tooltip = ("flag colours: accepted (used for the PSD), unresolved (below the resolution "
                               "rule min_px_per_d), edge (cut by the image border)")
        self.row = widgets.TextEdit(value="", tooltip="particle-table row of the clicked particle")
        self.row.native.setReadOnly(True)
        self.row.native.setPlaceholderText("click a particle of a '... particles' layer to see its row")
        self.row.native.setMinimumHeight(int(self.row.native.fontMetrics().lineSpacing() * ROW_LINES) + 12)
        run_row = widgets.Container(widgets=[self.run_button, self.runner.cancel_button], layout="horizontal",
                                    labels=False)
        super().__init__(labels=False)
        self.body = scrolled(self, [
            self.source, self.stages_box, add_row, self.pipeline_file, file_row,
            widgets.Container(widgets=[self.live, self.outline], layout="horizontal", labels=False),
            run_row, self.status, self.legend, self.row,
        ])
        self.last_layer = None
        self._kind = None  # "run" or "preview" while the runner is busy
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
        self.source.layer_box.changed.connect(self._image_switched)
        self.live.changed.connect(self._edited)
        self.set_default_pipeline()

    @property
    def busy(self) -> bool:
        """True while a run or a preview is in progress."""
        return self.runner.busy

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
        """Add stage ``name``: it replaces the stage of its kind (threshold, split, label,
        measure), or goes after the last filter (filters add up)."""
        kinds = [stage_kind_of(r.name_box.value) for r in self._rows()]
        kind = stage_kind_of(name)
        pos, replace = add_position(kinds, kind)
        if replace:
            specs = [r.to_dict() if i != pos else {"use": name} for i, r in enumerate(self._rows())]
            self.set_pipeline({"stages": specs})
            self.status.value = f"'{name}' replaced the {kind} stage"
            return
        self.stages_box.insert(pos, _StageRow(self, {"use": name}))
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

    def _error(self, exc: Exception, image: str = "", stale: str | None = None) -> None:
        """An error: status line and napari notification; the legend and the row box are
        cleared, and the result layer ``stale`` (of the image that failed) is marked stale
        and hidden: what stays on screen is never taken for the result of these settings."""
        where = f"{image}: " if image and image not in str(exc) else ""
        hidden = self._mark_stale(stale, f"{where}{exc}")
        tail = (f"\nthe previous result '{hidden}' is hidden and marked stale (it is not the result of these "
                f"settings); a successful run replaces it") if hidden else ""
        self.status.value = f"error: {where}{exc}{tail}"
        notify("error", f"katimage segmentation: {where}{exc}{tail}")
        self.legend.value = ""
        self.row.value = ""
        reveal(self, self.status)

    def _mark_stale(self, name: str | None, why: str) -> str | None:
        """Hide the result layer ``name`` and mark it stale (``metadata["stale"]``, which the
        d_C dock refuses); its name, or None when there is no such layer."""
        if not name or name not in self.viewer.layers:
            return None
        layer = self.viewer.layers[name]
        if "particle_table" not in layer.metadata:
            return None
        layer.metadata = {**layer.metadata, "stale": why}
        layer.visible = False
        if self.last_layer is layer:
            self.last_layer = None
        return name

    def _chosen_result(self, suffix: str) -> str | None:
        """Name of the result layer of the chosen image (``'<image> particles'`` or ``preview``)."""
        layer = self.source.layer_box.value
        return None if layer is None else f"{layer.name} {suffix}"

    def _resolve(self):
        pipe = self.pipeline()
        return pipe, self.source.resolve()

    def run(self, *_: Any):
        """Segment the whole chosen image (every frame of a stack) in a worker; returns it."""
        try:
            pipe, src = self._resolve()
        except KatimageError as exc:
            self._error(exc, stale=self._chosen_result("particles"))
            return None
        frames = [None] if src.frame is None else list(range(src.n_frames))
        names = [src.name(f) for f in frames]
        data, px = src.data, src.px_um

        def work():
            results = []
            for k, f in enumerate(frames):
                yield "" if f is None else f"frame {f + 1} of {len(frames)}"
                results.append(pipe.run(np.asarray(data if f is None else data[f]), px, name=names[k],
                                        keep_intermediates=False))
            yield "drawing"
            out = combine_results(results, names, stacked=frames[0] is not None)
            return out, _layer_pieces(out.labels, out.table, out.index)

        self._kind = "run"
        return self.runner.start(work, desc=f"segmenting {src.name(None)}", total=len(frames) + 1,
                                 done=lambda got: self._show_run(src, *got, pipe),
                                 failed=lambda exc: self._error(exc, src.name(None), f"{src.layer.name} particles"))

    def preview(self, *_: Any):
        """Segment the frame in view of the chosen image, or its tile in view when it is
        large, into the layer '<image> preview' (never the whole-image result); returns
        the worker (None when a whole-image run is in progress)."""
        if self.runner.busy and self._kind == "run":
            return None
        try:
            pipe, src = self._resolve()
        except KatimageError as exc:
            self._error(exc, stale=self._chosen_result("preview"))
            return None
        image = src.plane(src.frame)
        camera = self.viewer.scene.camera if hasattr(self.viewer, "scene") else self.viewer.camera  # napari >= 0.9
        point = list(self.viewer.dims.point)
        point[-2:] = list(camera.center)[-2:]
        centre = src.layer.world_to_data(point[-src.layer.ndim:])[-2:]
        window = preview_window(image.shape, centre, PREVIEW_MAX_PX)
        sub = image if window is None else image[window]
        name = src.name(src.frame)

        def work():
            yield ""
            res = pipe.run(sub, src.px_um, name=name, keep_intermediates=False)
            return res, _layer_pieces(res.labels, res.table, None)

        self._kind = "preview"
        return self.runner.start(work, desc=f"preview of {name}", total=0, progress=False,
                                 done=lambda got: self._show_preview(src, *got, window, image.shape),
                                 failed=lambda exc: self._error(exc, name, f"{src.layer.name} preview"))

    def _verdicts(self, verdicts) -> str:
        """Status text of the verdicts, each finding also as a napari notification."""
        lines = []
        for name, status, findings in verdicts:
            for f in findings:
                notify("error" if f.severity == "refused" else "warning", f"{name}: {f.line()}")
                lines.append(f"{name}: {f.line()}")
            if status != "ok" and not findings:
                lines.append(f"{name}: {status}")
        return "\n".join(lines)

    def _layer_kwargs(self, src, translate=None) -> dict[str, Any]:
        layer = src.layer
        return {"scale": tuple(layer.scale), "translate": tuple(layer.translate if translate is None else translate),
                "units": tuple(layer.units)}

    def _put(self, name: str, data: np.ndarray, kwargs: dict[str, Any], features, colormap, meta):
        """Put a result into layer ``name`` (updated in place with one redraw, or added)."""
        if name in self.viewer.layers:
            out = self.viewer.layers[name]
            if out.data.ndim != data.ndim or "particle_table" not in out.metadata:
                self.viewer.layers.remove(name)
        if name in self.viewer.layers:
            with out._block_refresh():  # one redraw of the new labels, not one per attribute
                out.colormap = colormap
                out.features = features
                out.metadata = meta
                out.scale, out.translate, out.units = kwargs["scale"], kwargs["translate"], kwargs["units"]
                out.data = data
            out.visible = True  # a stale (hidden) result is replaced
            out.refresh()
        else:
            out = self.viewer.add_labels(data, name=name, features=features, metadata=meta, colormap=colormap,
                                         opacity=0.6, **kwargs)
            out.mouse_drag_callbacks.append(self._clicked)
        out.contour = 2 if self.outline.value else 0
        return out

    def _show_run(self, src, out, pieces, pipe) -> None:
        image = src.name(None)
        meta = {"particle_table": out.table, "label_index": out.index, "px_um": src.px_um, "image": image,
                "preview": False, "frames": src.n_frames, "pipeline": pipe.to_dict(),
                "source": src.layer.metadata.get("path"), "source_layer": src.layer.name,
                "verdicts": out.verdicts}
        labels, features, colormap = pieces
        self.last_layer = self._put(f"{src.layer.name} particles", labels, self._layer_kwargs(src),
                                    features, colormap, meta)
        counts = ", ".join(f"{n} {f}" for f, n in flag_counts(out.table).items())
        frames = "" if src.frame is None else f", {src.n_frames} frames (one label plane each)"
        statuses = [s for _, s, _ in out.verdicts]
        worst = "refused" if "refused" in statuses else "warning" if "warning" in statuses else "ok"
        text = (f"{image}: {len(out.table)} particles ({counts}) at {src.px_um:g} um/px{frames}; "
                f"status {worst} -> layer '{self.last_layer.name}'")
        detail = self._verdicts(out.verdicts)
        self.status.value = text + (f"\n{detail}" if detail else "")
        self.legend.value = legend_html(out.table)
        self.row.value = ""
        reveal(self, self.status, self.legend, self.row)

    def _show_preview(self, src, res, pieces, window, shape) -> None:
        offset = np.zeros(src.layer.ndim)
        if window is not None:
            offset[-2:] = (window[0].start, window[1].start)
        labels, features, colormap = pieces
        if src.frame is not None:  # a one-plane stack at its frame: drawn on that frame only
            offset[0] = src.frame
            labels = labels[None]
        translate = np.asarray(src.layer.translate) + offset * np.asarray(src.layer.scale)
        name = src.name(src.frame)
        meta = {"particle_table": res.table, "label_index": np.asarray(res.table["label"]), "px_um": src.px_um,
                "image": name, "preview": True, "frame": src.frame, "source_layer": src.layer.name}
        self.last_layer = self._put(f"{src.layer.name} preview", labels, self._layer_kwargs(src, translate),
                                    features, colormap, meta)
        where = "" if window is None else (
            f" - preview of the tile rows {window[0].start}:{window[0].stop}, cols "
            f"{window[1].start}:{window[1].stop} of {shape[0]}x{shape[1]} px")
        counts = ", ".join(f"{n} {f}" for f, n in flag_counts(res.table).items())
        detail = self._verdicts([(name, res.status, list(res.findings))]) if hasattr(res, "findings") else ""
        self.status.value = (f"preview of {name}: {len(res.table)} particles ({counts}) at {src.px_um:g} um/px"
                             f"{where} -> layer '{self.last_layer.name}' (run for the whole image)"
                             + (f"\n{detail}" if detail else ""))
        self.legend.value = legend_html(res.table)
        reveal(self, self.status, self.legend)

    def _restyle(self, *_: Any) -> None:
        for layer in self.viewer.layers:
            if "particle_table" in layer.metadata and hasattr(layer, "contour"):
                layer.contour = 2 if self.outline.value else 0

    def _image_switched(self, *_: Any) -> None:
        """Another image chosen: show the row of its particles layer's selected particle."""
        image = self.source.layer_box.value
        name = f"{image.name} particles" if image is not None else None
        if name in self.viewer.layers:
            layer = self.viewer.layers[name]
            self.show_particle(layer, layer.selected_label if layer.selected_label else 0)
        else:
            self.row.value = ""

    def show_particle(self, layer, label: int) -> str:
        """Show (and return) the particle-table row of ``label`` of a particles layer."""
        meta = layer.metadata
        text = row_text(meta["particle_table"], int(label or 0), meta.get("label_index"))
        self.row.value = f"{layer.name}\n{text}" if text else ""
        if label:
            layer.selected_label = int(label)
            reveal(self, self.row)
        return text

    def _clicked(self, layer, event) -> None:
        value = layer.get_value(event.position, world=True)
        if value is not None:
            self.show_particle(layer, int(value))
