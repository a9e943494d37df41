"""Logic of the PSD / d_C dock, without Qt: particle sets from layers or folders, and the
text of a result.

d_C, its interval and Gamma come from :func:`katimage.dc.detect`, the function behind
``katimage dc`` and the batch; the curves from :mod:`katimage.dc.plot`, the batch's figure.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterable

from katimage.errors import InputError
from katimage.table import Table

__all__ = ["folder_table", "layers_table", "result_text"]


def layers_table(layers: Iterable, *, where: str = "set") -> Table:
    """The particle tables of segmentation layers, stacked.

    Parameters
    ----------
    layers : iterable of napari Labels layers
        Output layers of the segmentation widget (``metadata["particle_table"]``).

    Raises
    ------
    InputError
        No layer, a layer without a particle table, a stale layer (its last run failed), or a
        preview of a tile (not a whole field).
    """
    tables = []
    for layer in layers:
        meta = layer.metadata
        if "particle_table" not in meta:
            raise InputError(f"{where}: layer {layer.name!r} has no particle table (segment it with the katimage widget)")
        if meta.get("stale"):
            raise InputError(f"{where}: layer {layer.name!r} is stale (its last run failed: {meta['stale']}); "
                             f"run the segmentation again")
        if meta.get("preview"):
            raise InputError(f"{where}: layer {layer.name!r} is a preview of a tile; press 'run on the whole image'")
        tables.append(meta["particle_table"])
    if not tables:
        raise InputError(f"{where}: choose at least one segmented layer")
    return Table.concat(tables)


def folder_table(folder: str | os.PathLike, *, pipeline=None, px_um: float | None = None, where: str = "set") -> Table:
    """The particles of a folder: its particle CSVs (``katimage measure``) or, if it has
    none, its images measured with ``pipeline`` (default pipeline if None), as the batch does.

    Raises
    ------
    InputError
        Not a folder, or neither CSVs nor images in it.
    """
    from katimage.imageio import IMAGE_SUFFIXES, read_micrographs
    from katimage.segment import measure_micrograph
    from katimage.table import read_csv

    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{where}: {folder} is not a folder")
    # particle CSVs only: not the per-image sidecars (OUT.images.csv) katimage measure writes
    csvs = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".csv" and not p.name.endswith(".images.csv"))
    if csvs:
        return Table.concat(read_csv(p, required=("d_um", "edge", "resolved")) for p in csvs)
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise InputError(f"{where}: {folder} has no particle CSV and no image ({', '.join(IMAGE_SUFFIXES)})")
    return Table.concat(measure_micrograph(mg, pipeline) for p in images for mg in read_micrographs(p, px_um=px_um))


def _interval(iv, unit: str, fmt: str = ".4g") -> str:
    if iv is None:
        return ""
    lo, hi = iv
    lo_s = "-inf" if lo is None else format(lo, fmt)
    hi_s = "inf" if hi is None else format(hi, fmt)
    return f" [{lo_s}, {hi_s}] {unit}"


def result_text(res) -> str:
    """A few lines describing a :class:`katimage.dc.DcResult` (numbers, or the verdict)."""
    head = f"{res.estimator}: {res.status}"
    lines = [head, f"n before = {res.n_before}, n after = {res.n_after} (v = {res.v_m_s:g} m/s)"]
    if res.ok:
        conf = f"{res.confidence:.0%}"
        lines.append(f"d_C = {res.d_c_um:.4g} um{_interval(res.d_c_interval_um, 'um')} ({conf})")
        lines.append(f"Gamma = {res.gamma_J_m2:.4g} J/m2{_interval(res.gamma_interval_J_m2, 'J/m2')} (Eq. 12)")
        if res.gamma_cv is not None:
            lines.append(f"Gamma spread: CV = {res.gamma_cv:.3g}")
    else:
        lines.append(res.reason)
    lines += [f"warning: {w}" for w in res.warnings]
    return "\n".join(lines)
