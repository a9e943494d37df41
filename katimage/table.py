"""Columnar tables (particles, contacts, PSD classes) with CSV round trip.

A :class:`Table` is an ordered mapping of column name -> 1-D numpy array, all of one
length. It is deliberately small (no pandas dependency): enough for the particle table
of ``katimage measure``, the contact table of ``katimage contact`` and the PSD table.

Particle-table columns (written by the measure stage, read by the d_C estimators and
the batch; units in the names):

=================  =====================================================================
image              source image name (``file.tif`` or ``file.tif[frame]``)
label              label id in that image
y_um, x_um         centroid [um] (row, column; pixel centre at +0.5 px, as ImageJ)
d_um               best diameter estimate [um] (the measure stage's notes: edge fit by default)
d_count_um         pixel-count ECD [um]
d_method           which estimate d_um is: ``edge``, ``integral`` (grey level), ``midlevel``, ``count``
area_um2           pixel-count area [um2]
px_per_d           diameter in pixels (d_um / px_um)
edge               touches the image border (bool)
resolved           px_per_d >= min_px_per_d (bool)
ml_weight          Miles-Lantuejoul weight W H / ((W - Fx)(H - Fy)), 0 for edge particles
px_um              pixel size [um/px]
image_h_px         image height [px]
image_w_px         image width [px]
=================  =====================================================================

Values that were not measured (the columns of :data:`MAY_BE_EMPTY`: ``bg_grey``/``fg_grey``
of a particle without an annulus or a core, ``blur_sigma_px`` of an image without a
particle large enough to show its blur, ``d_edge_um`` of a particle whose edge the
edge-profile fit did not locate, ``edge_sigma_px``/``halo_amp``/``halo_w_px``/``limb_amp``/``curv_amp``/``optics_misfit`` of an
image measured without that fit) are NaN in memory and empty cells in a CSV
file; NaN or inf anywhere else is refused.
"""

from __future__ import annotations

import csv
import io
import math
import os
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping

import numpy as np

from katimage.errors import InputError

__all__ = ["MAY_BE_EMPTY", "Table", "check_column", "images_sidecar_path", "read_csv"]

#: float columns whose unknown values are NaN (an empty CSV cell); elsewhere NaN is refused
MAY_BE_EMPTY = frozenset({"bg_grey", "fg_grey", "blur_sigma_px", "d_edge_um", "edge_sigma_px", "halo_amp", "halo_w_px", "limb_amp", "curv_amp",
                          "optics_misfit"})


class Table:
    """An ordered set of equally long 1-D columns.

    Parameters
    ----------
    columns : mapping of str to array-like, optional

    Examples
    --------
    >>> t = Table({"d_um": [10.0, 20.0], "edge": [False, True]})
    >>> len(t), float(t["d_um"].mean())
    (2, 15.0)
    >>> t.filter(~t["edge"])["d_um"]
    array([10.])
    """

    def __init__(self, columns: Mapping[str, Any] | None = None) -> None:
        self._cols: dict[str, np.ndarray] = {}
        n = None
        for name, values in (columns or {}).items():
            arr = np.asarray(values)
            if arr.ndim == 0:
                raise InputError(f"column {name!r} is a scalar; columns are 1-D")
            arr = arr.reshape(-1) if arr.ndim > 1 and arr.size == len(arr) else arr
            if arr.ndim != 1:
                raise InputError(f"column {name!r} has shape {arr.shape}; columns are 1-D")
            if n is None:
                n = len(arr)
            elif len(arr) != n:
                raise InputError(f"column {name!r} has {len(arr)} rows, others {n}")
            self._cols[str(name)] = arr
        self._n = n or 0

    def __getitem__(self, key: str) -> np.ndarray:
        try:
            return self._cols[key]
        except KeyError:
            raise KeyError(f"no column {key!r}; columns are {', '.join(self._cols)}") from None

    def __contains__(self, key: object) -> bool:
        return key in self._cols

    def __iter__(self) -> Iterator[str]:
        """Iterate over column names (like a DataFrame)."""
        return iter(self._cols)

    def keys(self):
        return self._cols.keys()

    def __len__(self) -> int:  # number of rows, as for a DataFrame
        return self._n

    @property
    def columns(self) -> list[str]:
        return list(self._cols)

    @property
    def n_rows(self) -> int:
        return self._n

    def __repr__(self) -> str:
        return f"Table({self._n} rows: {', '.join(self._cols)})"

    def with_column(self, name: str, values: Any) -> "Table":
        """A new table with ``name`` added or replaced."""
        cols = dict(self._cols)
        arr = np.asarray(values)
        if arr.ndim == 0:
            arr = np.full(self._n, arr)
        cols[name] = arr
        return Table(cols)

    def filter(self, mask: Any) -> "Table":
        """Rows where ``mask`` is true (or at the given indices)."""
        idx = np.asarray(mask)
        return Table({k: v[idx] for k, v in self._cols.items()})

    def rows(self) -> Iterator[dict[str, Any]]:
        for i in range(self._n):
            yield {k: v[i].item() if hasattr(v[i], "item") else v[i] for k, v in self._cols.items()}

    @staticmethod
    def concat(tables: Iterable["Table"]) -> "Table":
        """Stack tables with the same columns (empty tables are skipped)."""
        tables = [t for t in tables if t.n_rows or t.columns]
        if not tables:
            return Table()
        cols = tables[0].columns
        for t in tables[1:]:
            if t.columns != cols and t.n_rows:
                raise InputError(f"cannot stack tables with columns {t.columns} and {cols}")
        tables = [t for t in tables if t.n_rows] or tables[:1]
        return Table({c: np.concatenate([t[c] for t in tables]) for c in cols})

    # CSV
    def to_csv(self, path: str | os.PathLike | None = None, *, float_format: str = "{:.10g}") -> str:
        """Write CSV (header + rows); NaN and inf are refused. Returns the text.

        NaN in a column of :data:`MAY_BE_EMPTY` is written as an empty cell.

        The file is written atomically when ``path`` is given.
        """
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(self.columns)
        cols = list(self._cols.values())
        for name, col in self._cols.items():
            if col.dtype.kind == "f" and not np.all(np.isfinite(col)):
                if name not in MAY_BE_EMPTY or np.any(np.isinf(col)):
                    raise InputError(f"column {name!r} has NaN or inf values; a table file never stores them")
        w.writerows(zip(*[_fmt_column(c, float_format) for c in cols]))
        from katimage.imageio import atomic_write, display_name

        # a file name that is not valid UTF-8 is written with backslash escapes (\xff): the file stays UTF-8
        text = display_name(buf.getvalue())
        if path is not None:
            with atomic_write(path, "w", encoding="utf-8", newline="") as fh:
                fh.write(text)
        return text


def _fmt_column(col: np.ndarray, float_format: str) -> list[str]:
    """The cells of one column as :func:`_fmt` writes them, a column at a time (one Python
    value per cell from ``tolist``, not a NumPy scalar)."""
    if col.dtype.kind == "b":
        return ["true" if v else "false" for v in col.tolist()]
    if col.dtype.kind == "f":
        fmt = float_format.format
        cells = ["" if v != v else fmt(v) for v in col.tolist()]
        return [t if ("." in t or "e" in t or "E" in t or "n" in t or not t) else t + ".0" for t in cells]
    if col.dtype.kind in "iu":
        return [str(v) for v in col.tolist()]
    return [_fmt(v, float_format) for v in col]


def _fmt(v: Any, float_format: str) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    if isinstance(v, (float, np.floating)):
        if v != v:  # NaN (only in MAY_BE_EMPTY columns): an empty cell
            return ""
        text = float_format.format(float(v))
        # keep a float column float on reading: "1" would come back as an integer
        return text if any(c in text for c in ".eEn") else text + ".0"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return str(v)


def _parse_column(values: list[str], may_be_empty: bool = False) -> np.ndarray:
    if may_be_empty:
        try:
            return np.array([float(v) if v.strip() else np.nan for v in values], dtype=np.float64)
        except ValueError:
            pass
    low = [v.strip().lower() for v in values]
    if low and all(v in ("true", "false") for v in low):
        return np.array([v == "true" for v in low], dtype=bool)
    try:
        ints = [int(v) for v in values]
        return np.array(ints, dtype=np.int64)
    except ValueError:
        pass
    try:
        floats = np.array([float(v) for v in values], dtype=np.float64)
        return floats
    except ValueError:
        return np.array(values, dtype=object)


def read_csv(path: str | os.PathLike, *, required: Iterable[str] = ()) -> Table:
    """Read a CSV written by :meth:`Table.to_csv` (types inferred per column).

    Parameters
    ----------
    path : path-like
    required : iterable of str
        Columns that must be present; a missing one raises :class:`InputError` naming
        the file.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            rows = [r for r in reader if r]
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise InputError(f"{path}: not a readable CSV ({exc})") from None
    if header is None:
        raise InputError(f"{path}: empty file (expected a CSV header)")
    header = [h.strip() for h in header]
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(f"{path}: missing column(s) {', '.join(missing)} (is it a 'katimage measure' CSV?)")
    for i, r in enumerate(rows, start=2):
        if len(r) != len(header):
            raise InputError(f"{path}:{i}: {len(r)} fields, header has {len(header)}")
    cols = {h: _parse_column([r[j] for r in rows], h in MAY_BE_EMPTY) for j, h in enumerate(header)}
    if not rows:
        cols = {h: np.array([], dtype=np.float64) for h in header}
    for name, col in cols.items():
        if col.dtype.kind == "f" and not np.all(np.isfinite(col)) and (name not in MAY_BE_EMPTY or np.any(np.isinf(col))):
            row = int(np.flatnonzero(~np.isfinite(col))[0]) + 2
            raise InputError(f"{path}: row {row}, column {name!r} has NaN or inf values; fix or delete the row")
    return Table(cols)



def check_column(table: Table, path: str | os.PathLike, column: str, *, low: float = 0.0, low_open: bool = True) -> None:
    """Check that a column read from a CSV holds only finite numbers above ``low``.

    Parameters
    ----------
    table : Table
        As :func:`read_csv` returned it (a column with a non-numeric cell is read as text).
    path : path-like
        The CSV file, for the message.
    column : str
        Checked when present.
    low : float
        Smallest valid value (excluded with ``low_open``).

    Raises
    ------
    InputError
        Naming the file, the row (line of the file), the column and the value.
    """
    if column not in table or not len(table):
        return
    values = table[column]
    need = f"a number {'>' if low_open else '>='} {low:g}"
    if values.dtype.kind in "iuf":  # numbers: only the bad ones are looked at
        x = values.astype(np.float64)
        bad = ~np.isfinite(x) | ((x <= low) if low_open else (x < low))
        values = values[bad] if np.any(bad) else values[:0]
        rows = np.flatnonzero(bad)
    else:
        rows = np.arange(len(values))
    for i, v in zip(rows, values):
        try:
            x = float(v)
        except (TypeError, ValueError):
            x = math.nan
        if not math.isfinite(x) or (x <= low if low_open else x < low):
            raise InputError(f"{path}: row {i + 2}, column {column!r} = {str(v)!r}: expected {need}; fix or delete the row")


def images_sidecar_path(csv_path: str | os.PathLike) -> Path:
    """``OUT.images.csv`` beside ``OUT.csv``: the per-image sidecar ``katimage measure`` writes."""
    p = Path(csv_path)
    return p.with_name(p.stem + ".images.csv")
