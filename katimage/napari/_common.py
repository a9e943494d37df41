"""Pieces shared by the katimage dock widgets: image-layer choice, pixel size, materials
and an embedded matplotlib figure."""

from __future__ import annotations

from typing import Any

import numpy as np
from magicgui import widgets

from katimage.errors import KatimageError
from katimage.napari._segmentation import image_name, layer_px_um

__all__ = ["FigureBox", "ImageSource", "MaterialsBox"]


class ImageSource(widgets.Container):
    """An image-layer chooser and a ``px_um`` override (0 = the file's calibration)."""

    def __init__(self, viewer, **kwargs: Any) -> None:
        self.viewer = viewer
        self.layer_box = widgets.ComboBox(label="image", choices=self._image_layers, nullable=True,
                                          tooltip="image layer (default: the selected one)")
        self.px_um = widgets.FloatSpinBox(label="px_um", value=0.0, min=0.0, max=1e6, step=0.01,
                                          tooltip="pixel size [um/px]; 0 = from the file (overrides it when > 0)")
        self.px_um.native.setDecimals(6)
        self.px_um.native.setSuffix(" um/px")
        super().__init__(widgets=[self.layer_box, self.px_um], **kwargs)
        self.margins = (0, 0, 0, 0)
        for ev in (viewer.layers.events.inserted, viewer.layers.events.removed):
            ev.connect(lambda *_: self.layer_box.reset_choices())

    def _image_layers(self, *_: Any) -> list:
        from napari.layers import Image

        return [layer for layer in self.viewer.layers if isinstance(layer, Image) and not layer.rgb]

    def layer(self):
        """The chosen image layer, else the selected one, else the first."""
        layer = self.layer_box.value
        choices = self._image_layers()
        if layer is None:
            active = self.viewer.layers.selection.active
            layer = active if active in choices else (choices[0] if choices else None)
        if layer is None:
            raise KatimageError("no image layer: open a micrograph first (File > Open, katimage reader)")
        return layer

    def current(self) -> tuple[Any, np.ndarray, float, str, int | None]:
        """(layer, 2-D image of the current frame, px_um, image name as the CLI writes it, frame)."""
        layer = self.layer()
        data = np.asarray(layer.data)
        frame = None
        if data.ndim == 3:
            step = self.viewer.dims.current_step
            frame = min(max(int(step[0]) if len(step) == 3 else 0, 0), data.shape[0] - 1)
            data = data[frame]
        elif data.ndim != 2:
            raise KatimageError(f"layer {layer.name!r} has shape {data.shape}; expected a 2-D image")
        px = layer_px_um(layer.metadata, tuple(layer.scale), tuple(layer.units), self.px_um.value or None)
        n_frames = layer.data.shape[0] if layer.data.ndim == 3 else 1
        return layer, data, px, image_name(layer.metadata, layer.name, frame, n_frames), frame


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


class FigureBox(widgets.Container):
    """A matplotlib figure inside a magicgui container (Qt canvas)."""

    def __init__(self, height_in: float = 3.0, **kwargs: Any) -> None:
        from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
        from matplotlib.figure import Figure

        super().__init__(labels=False, **kwargs)
        self.figure = Figure(figsize=(4.5, height_in), dpi=90, layout="constrained")
        self.canvas = FigureCanvasQTAgg(self.figure)
        self.canvas.setMinimumHeight(int(height_in * 90))
        self.native.layout().addWidget(self.canvas)

    def draw(self) -> None:
        self.canvas.draw_idle()
