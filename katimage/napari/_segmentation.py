"""Logic of the segmentation widget, without Qt: pixel size of a layer, preview tiles,
stage ordering, flag colours, the features table and the row shown for a particle.

The widget runs :class:`katimage.segment.Pipeline` -- the batch's pipeline, built from the
same ``[[stages]]`` tables -- so what a user tunes by eye is what the batch runs.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from katimage.errors import CalibrationError
from katimage.table import Table

__all__ = [
    "TRANSPARENT",
    "features_of",
    "flag_colour_dict",
    "flags_of",
    "image_name",
    "insert_position",
    "layer_px_um",
    "preview_window",
    "row_text",
    "stage_kind_of",
]

TRANSPARENT = (0.0, 0.0, 0.0, 0.0)


def layer_px_um(metadata: Mapping[str, Any], scale: Sequence[float], units: Sequence[Any] = (),
                override: float | None = None) -> float:
    """Pixel size [um/px] of an image layer.

    Precedence as in the batch: an explicit ``override`` (> 0), then ``metadata["px_um"]``
    (set by the katimage reader and sample data), then the layer's ``scale`` when its
    units are micrometres.

    Raises
    ------
    CalibrationError
        None of these is known (an uncalibrated image opened in pixels).
    """
    if override is not None and override > 0:
        return float(override)
    px = metadata.get("px_um")
    if px is not None and np.isfinite(px) and px > 0:
        return float(px)
    unit = str(units[-1]) if len(units) else ""
    if unit in ("micrometer", "um", "µm") and scale[-1] > 0 and scale[-1] == scale[-2]:
        return float(scale[-1])
    raise CalibrationError(
        "the image layer has no pixel size: enter px_um (um per pixel) in the widget, or open a "
        "calibrated TIFF with the katimage reader"
    )


def image_name(metadata: Mapping[str, Any], layer_name: str, frame: int | None = None, n_frames: int = 1) -> str:
    """The ``image`` column value, as ``katimage measure`` writes it (``file.tif[frame]``)."""
    path = metadata.get("path")
    base = Path(path).name if path else layer_name
    return f"{base}[{frame}]" if n_frames > 1 and frame is not None else base


def preview_window(shape: Sequence[int], centre_yx: Sequence[float], max_px: int) -> tuple[slice, slice] | None:
    """The tile of a large image that a live preview segments, or None for the whole image.

    Parameters
    ----------
    shape : (M, N)
        Image shape [px].
    centre_yx : (2,)
        Centre of the view in data (pixel) coordinates.
    max_px : int
        Largest tile side [px]; an image with both sides <= ``max_px`` is previewed whole.

    Returns
    -------
    (slice, slice) or None
        Row and column slices of at most ``max_px`` x ``max_px`` around ``centre_yx``,
        clipped to the image.

    Examples
    --------
    >>> preview_window((4000, 300), (10.0, 150.0), 1024)
    (slice(0, 1024, None), slice(0, 300, None))
    """
    if all(s <= max_px for s in shape):
        return None
    out = []
    for n, c in zip(shape, centre_yx):
        size = min(n, max_px)
        start = int(round(float(c) - size / 2))
        start = min(max(start, 0), n - size)
        out.append(slice(start, start + size))
    return out[0], out[1]


def stage_kind_of(name: str) -> str:
    """The pipeline position kind of a registered stage (filter, threshold, ...)."""
    from katimage.registry import get

    return get("stage", name).stage_kind


def insert_position(kinds: Sequence[str], new_kind: str) -> int:
    """Index at which a stage of ``new_kind`` keeps ``filter* -> threshold -> split? -> label -> measure``.

    A new stage goes after the last stage of the same or an earlier kind.

    Examples
    --------
    >>> insert_position(["filter", "threshold", "label", "measure"], "split")
    2
    >>> insert_position(["threshold", "label", "measure"], "filter")
    0
    """
    from katimage.segment import STAGE_KINDS

    rank = {k: i for i, k in enumerate(STAGE_KINDS)}
    pos = 0
    for i, k in enumerate(kinds):
        if rank.get(k, len(rank)) <= rank[new_kind]:
            pos = i + 1
    return pos


def flags_of(table: Table) -> np.ndarray:
    """Per-particle flag ("accepted", "unresolved" or "edge"), as the batch's QA overlay."""
    from katimage.overlay import flag_of

    return flag_of(table["edge"], table["resolved"])


def flag_colour_dict(table: Table, opacity: float = 1.0) -> dict[Any, tuple]:
    """``{label: RGBA}`` colouring each particle by its flag (the QA overlay's colours).

    Background (0) and unknown labels (None key) are transparent.
    """
    from katimage.overlay import FLAG_COLOURS

    colours: dict[Any, tuple] = {None: TRANSPARENT, 0: TRANSPARENT}
    for lab, flag in zip(np.asarray(table["label"]).tolist(), flags_of(table).tolist()):
        colours[int(lab)] = (*FLAG_COLOURS[flag], float(opacity))
    return colours


def features_of(table: Table) -> dict[str, np.ndarray]:
    """The napari ``features`` of a Labels layer: every particle-table column, plus
    ``index`` (the label value, so napari maps label -> row) and ``flag``."""
    cols = {"index": np.asarray(table["label"], dtype=np.int64)}
    for name in table.columns:
        cols[name] = np.asarray(table[name])
    cols["flag"] = flags_of(table)
    return cols


def row_text(table: Table, label: int) -> str:
    """The particle-table row of ``label``, one ``column = value`` per line ("" for background)."""
    if not label:
        return ""
    hit = np.flatnonzero(np.asarray(table["label"]) == int(label))
    if hit.size == 0:
        return f"label {label}: not in the particle table"
    row = next(table.filter(hit[:1]).rows())
    row["flag"] = flags_of(table.filter(hit[:1]))[0]
    lines = []
    for k, v in row.items():
        lines.append(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}")
    return "\n".join(lines)
