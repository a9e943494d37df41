"""napari reader: micrographs as image layers scaled in micrometres.

napari's built-in TIFF reader drops the pixel size; this reader keeps it, through the
same :func:`katimage.imageio.read_micrographs` the batch uses (OME ``PhysicalSizeX``,
ImageJ ``XResolution`` + unit, TIFF resolution in cm/inch). An image without a pixel size
opens in pixels (``scale`` 1, units "pixel") with a warning, never as "1 px = 1 um"; the
widgets then ask for ``px_um``.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Any, Callable

import numpy as np

from katimage.errors import CalibrationError, KatimageError

__all__ = ["SUFFIXES", "get_reader", "layer_data", "read_layers"]

#: Suffixes this reader claims (the manifest's filename_patterns).
SUFFIXES = (".tif", ".tiff", ".png", ".bmp")

LayerData = tuple[Any, dict[str, Any], str]


def layer_data(frames: list, path: str | os.PathLike) -> LayerData:
    """One napari image layer (as a LayerData tuple) from the frames of one file.

    Parameters
    ----------
    frames : list of Micrograph
        The frames of one file, as :func:`katimage.imageio.read_micrographs` returns them;
        ``px_um`` may be None for an uncalibrated file (then the layer is in pixels).
    path : path-like
        The file (for the layer name and metadata).

    Returns
    -------
    (data, kwargs, "image")
        ``data`` is ``(M, N)`` or ``(F, M, N)``; ``kwargs["scale"]`` is in um per pixel
        (1 on the frame axis) and ``kwargs["metadata"]`` holds ``px_um``,
        ``calibration_source``, ``path`` and the reading ``warnings``.
    """
    px_um = frames[0].px_um
    data = frames[0].data if len(frames) == 1 else np.stack([f.data for f in frames])
    spatial = (px_um, px_um) if px_um is not None else (1.0, 1.0)
    unit = "um" if px_um is not None else "pixel"
    scale = spatial if data.ndim == 2 else (1.0, *spatial)
    units = (unit, unit) if data.ndim == 2 else ("pixel", unit, unit)
    meta = {
        "px_um": px_um,
        "calibration_source": frames[0].calibration_source,
        "path": str(path),
        "warnings": list(frames[0].warnings),
    }
    kwargs = {"name": Path(path).stem, "scale": scale, "units": units, "metadata": meta}
    return data, kwargs, "image"


def read_layers(path: str | os.PathLike) -> list[LayerData]:
    """Read one micrograph file into napari layer data (raises :class:`KatimageError`).

    An uncalibrated file is read in pixels, with a :class:`UserWarning` saying how to
    give the pixel size.
    """
    from katimage.imageio import read_micrographs

    try:
        frames = read_micrographs(path)
    except CalibrationError as exc:
        warnings.warn(f"{exc}. Opened in pixels; enter px_um in the katimage widgets.", stacklevel=2)
        frames = read_micrographs(path, px_um=1.0)  # pixels only: the 1.0 is dropped below
        for f in frames:
            f.px_um, f.calibration_source = None, ""
    for note in frames[0].warnings:
        warnings.warn(f"{path}: {note}", stacklevel=2)
    # pages of different sizes (a TIFF with mixed-size pages): one layer per run of equal shapes
    groups: list[list] = []
    for f in frames:
        if groups and groups[-1][0].data.shape == f.data.shape:
            groups[-1].append(f)
        else:
            groups.append([f])
    return [layer_data(g, path) for g in groups]


def get_reader(path: str | list[str]) -> Callable[[Any], list[LayerData]] | None:
    """npe2 reader hook: a reader function for ``path``, or None when it is not ours.

    Returns None (and never raises) for a list of paths, a folder, an unknown suffix or
    a file katimage cannot read, so napari can try its other readers. When katimage
    refuses a file it claims (a z-stack, a calibration it cannot trust, ...), its one-line
    message goes to napari's notifications first: napari's own reader may still open the
    pixels, but the user learns why katimage did not.

    Parameters
    ----------
    path : str or list of str

    Returns
    -------
    callable or None
        ``reader(path) -> list of (data, kwargs, "image")``.
    """
    if not isinstance(path, (str, os.PathLike)):
        return None
    p = Path(path)
    if p.suffix.lower() not in SUFFIXES or not p.is_file():
        return None
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            layers = read_layers(p)
    except KatimageError as exc:
        from napari.utils.notifications import show_warning

        show_warning(f"katimage reader: {exc}")
        return None
    except (OSError, ValueError):
        return None

    def reader(_path: Any) -> list[LayerData]:
        for w in caught:  # replayed when napari actually opens the file (notifications)
            warnings.warn(str(w.message), w.category, stacklevel=2)
        return layers

    return reader
