"""The QA overlay moved to :mod:`katimage.overlay` (napari and the batch share it); kept for old imports."""

from katimage.overlay import FLAG_COLOURS, flag_of, render_overlay

__all__ = ["FLAG_COLOURS", "flag_of", "render_overlay"]
