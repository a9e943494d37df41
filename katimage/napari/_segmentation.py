"""Logic of the segmentation widget, without Qt: pixel size of a layer, preview tiles,
stage ordering, flag colours, the features table and the row shown for a particle.

The widget runs :class:`katimage.segment.Pipeline` -- the batch's pipeline, built from the
same ``[[stages]]`` tables -- so what a user tunes by eye is what the batch runs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from katimage.errors import CalibrationError
from katimage.table import Table

__all__ = [
    "TRANSPARENT",
    "Output",
    "add_position",
    "combine_results",
    "features_of",
    "flag_counts",
    "flag_colour_dict",
    "flags_of",
    "image_name",
    "insert_position",
    "layer_px_um",
    "legend_html",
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


def add_position(kinds: Sequence[str], new_kind: str) -> tuple[int, bool]:
    """Where "add" puts a stage of ``new_kind``: ``(index, replace)``.

    A pipeline has one threshold, at most one split, one label and one measure stage:
    adding one of those replaces the stage of the same kind. Filters add up (inserted
    after the last filter, see :func:`insert_position`).

    Examples
    --------
    >>> add_position(["filter", "threshold", "label", "measure"], "threshold")
    (1, True)
    >>> add_position(["filter", "threshold", "label", "measure"], "filter")
    (1, False)
    """
    if new_kind != "filter" and new_kind in kinds:
        return list(kinds).index(new_kind), True
    return insert_position(kinds, new_kind), False


def flags_of(table: Table) -> np.ndarray:
    """Per-particle flag ("accepted", "unresolved" or "edge"), as the batch's QA overlay."""
    from katimage.overlay import flag_of

    return flag_of(table["edge"], table["resolved"])


def flag_counts(table: Table) -> dict[str, int]:
    """``{flag: number of particles}`` for accepted, unresolved and edge."""
    from katimage.overlay import FLAG_COLOURS

    flags = flags_of(table) if len(table) else np.zeros(0, str)
    return {f: int(np.sum(flags == f)) for f in FLAG_COLOURS}


def legend_html(table: Table) -> str:
    """The flag legend (rich text): a square of each flag colour, its name and its count."""
    from katimage.overlay import FLAG_COLOURS

    parts = []
    for flag, n in flag_counts(table).items():
        r, g, b = (int(round(255 * c)) for c in FLAG_COLOURS[flag])
        parts.append(f'<span style="color:#{r:02x}{g:02x}{b:02x}; font-size:14pt">&#9632;</span> {flag} ({n})')
    return "&nbsp;&nbsp; ".join(parts)


def _index_of(table: Table, index: np.ndarray | None) -> np.ndarray:
    return np.asarray(table["label"] if index is None else index, dtype=np.int64)


def flag_colour_dict(table: Table, opacity: float = 1.0, index: np.ndarray | None = None) -> dict[Any, tuple]:
    """``{label: RGBA}`` colouring each particle by its flag (the QA overlay's colours).

    ``index`` is the layer's label value of each table row (default: the ``label``
    column). Background (0) and unknown labels (None key) are transparent.
    """
    from katimage.overlay import FLAG_COLOURS

    colours: dict[Any, tuple] = {None: TRANSPARENT, 0: TRANSPARENT}
    for lab, flag in zip(_index_of(table, index).tolist(), flags_of(table).tolist()):
        colours[int(lab)] = (*FLAG_COLOURS[flag], float(opacity))
    return colours


def features_of(table: Table, index: np.ndarray | None = None):
    """The napari ``features`` of a Labels layer: row ``k`` is the particle of label value ``k``.

    Every particle-table column, plus ``flag``. napari maps a label value to the row of
    that number when there is no ``index`` column, and its features table shows that row
    number as "Index": Index is the layer's label value, and there is no second index
    column. Row 0 (background) and values without a particle are empty (``<NA>``), with
    flag "background".

    Parameters
    ----------
    table : Table
        The particle table (of all frames, for a stack).
    index : (n,) int array, optional
        The layer's label value of each row (default: ``table["label"]``; for a stack, the
        labels made unique across frames).

    Returns
    -------
    pandas.DataFrame
    """
    import pandas as pd

    idx = _index_of(table, index)
    n = int(idx.max()) + 1 if idx.size else 1
    cols = {}
    for name in [*table.columns, "flag"]:
        v = flags_of(table) if name == "flag" else np.asarray(table[name])
        if v.dtype.kind == "f":
            col = np.full(n, np.nan)
        else:  # Python values, None where there is no particle (napari's status bar skips None)
            col = np.full(n, None, dtype=object)
            v = v.tolist()
        col[idx] = v
        cols[name] = col
    return pd.DataFrame(cols)


def row_text(table: Table, label: int, index: np.ndarray | None = None) -> str:
    """The particle-table row of layer label ``label``, one ``column = value`` per line
    ("" for background)."""
    if not label:
        return ""
    hit = np.flatnonzero(_index_of(table, index) == int(label))
    if hit.size == 0:
        return f"label {label}: not in the particle table"
    row = next(table.filter(hit[:1]).rows())
    row["flag"] = flags_of(table.filter(hit[:1]))[0]
    lines = []
    for k, v in row.items():
        lines.append(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}")
    return "\n".join(lines)


@dataclass
class Output:
    """A whole run, ready for a Labels layer (built in the worker thread).

    Attributes
    ----------
    labels : (M, N) or (F, M, N) int32 ndarray
        One label plane per frame for a stack; labels are unique across the planes.
    table : Table
        The particle tables of the frames, stacked (the CLI's rows: ``label`` is the
        label within its frame, ``image`` names the frame).
    index : (n,) int64 ndarray
        The layer's label value of each table row.
    verdicts : list of (str, str, list of Finding)
        ``(image name, status, findings)`` per frame.
    """

    labels: np.ndarray
    table: Table
    index: np.ndarray
    verdicts: list = field(default_factory=list)


def combine_results(results: Sequence[Any], names: Sequence[str], stacked: bool) -> Output:
    """One :class:`Output` from the :class:`~katimage.segment.SegmentationResult` of each frame.

    ``stacked`` (a stack image): plane ``f`` holds frame ``f``'s labels shifted by the
    number of labels of the frames before it, so each particle has its own label value.
    """
    verdicts = [(n, getattr(r, "status", "ok"), list(getattr(r, "findings", []))) for r, n in zip(results, names)]
    if not stacked:
        (res,) = results
        return Output(res.labels, res.table, np.asarray(res.table["label"], np.int64), verdicts)
    planes, index, offset = [], [], 0
    for res in results:
        lab = np.asarray(res.labels)
        planes.append(np.where(lab > 0, lab + offset, 0).astype(np.int32))
        index.append(np.asarray(res.table["label"], np.int64) + offset)
        offset += int(lab.max()) if lab.size else 0
    return Output(np.stack(planes), Table.concat(r.table for r in results),
                  np.concatenate(index) if index else np.zeros(0, np.int64), verdicts)
