"""Mosaics larger than memory: tiled particle measurement with halos.

A mosaic (a stitched slide scan, an OME-Zarr image, a big TIFF, a folder of stage tiles)
is cut into a grid of *core* tiles of ``tile_px`` a side. Each core is read with a *halo*
of ``halo_px`` pixels around it (clipped to the mosaic) and measured with the ordinary
segmentation pipeline (:meth:`katimage.segment.Pipeline.run`). Peak memory is that of one
window of ``(tile_px + 2 halo_px)^2`` pixels per worker, not of the mosaic.

Rules that make the tiled table equal to the whole-image table:

- *one threshold*: an automatic threshold (Otsu, Li, ...) would pick a different level on
  every tile. The level and the polarity are chosen once, by the pipeline's own threshold
  stage, on a sample of the filtered mosaic (every k-th pixel of every core, at most
  ``sample_px`` pixels), and every tile is then thresholded at that level (a ``manual``
  stage). A local threshold stage is kept as it is (it is local already).
- *halo*: at least the largest particle extent plus the reach of the stages (filter kernel,
  measure stage's margin + background annulus). Declared (``halo_px``, or ``max_d_um``
  to which the reach is added) or measured (the largest particle extent found on a probe
  tile, doubled, plus the reach).
- *once*: a particle is taken from the tile whose core holds its centroid (each centroid
  lies in exactly one core).
- *trust*: a particle taken from a tile whose bounding box, grown by the stage reach,
  crosses the window's edge inside the mosaic was measured on a cut window: it is flagged
  ``edge = True`` with ``ml_weight = 0`` (excluded like an edge particle) and reported in
  :attr:`MosaicResult.findings` with the halo it needs.
- *mosaic frame*: coordinates, ``edge`` (touches the mosaic's border) and the
  Miles-Lantuejoul weights (:func:`katimage.plugins.stages.measure.ml_weights`, with the
  mosaic's W, H) are those of the mosaic, ``image_h_px``/``image_w_px`` the mosaic size.

Tiles run in a plain loop, or as ``dask.delayed`` tasks when ``scheduler`` is given
(``"threads"``, ``"processes"``, ``"sync"`` or a ``dask.distributed.Client``); the
result is the same (rows in tile order, then label order).
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from katimage.errors import CalibrationError, ConfigError, ImageReadError, InputError
from katimage.table import Table

__all__ = [
    "tile_invariant",
    "MosaicResult", "ArraySource", "ZarrSource", "TiffSource", "StageTileSource",
    "open_mosaic", "create_ome_zarr", "measure_mosaic", "tile_grid",
]


# --------------------------------------------------------------------------- sources
def _zarr():
    try:
        import zarr
    except ImportError:
        raise ImageReadError("reading OME-Zarr or big TIFFs by tile needs zarr: pip install 'katimage[dask]'") from None
    return zarr


class ArraySource:
    """A mosaic held by an array-like (numpy, zarr, dask) that supports 2-D slicing."""

    def __init__(self, array: Any, px_um: float | None = None, name: str = "mosaic") -> None:
        if len(array.shape) != 2:
            raise InputError(f"mosaic {name} has shape {tuple(array.shape)}; expected a 2-D (M, N) image")
        self._array = array
        self.shape = tuple(int(s) for s in array.shape)
        self.dtype = np.dtype(array.dtype)
        self.px_um = px_um
        self.name = name

    def array(self) -> Any:
        return self._array

    def read(self, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        """Pixels ``[y0:y1, x0:x1]`` as a numpy array (only that window is read)."""
        return np.asarray(self.array()[y0:y1, x0:x1])

    def __getstate__(self):  # the array handle is reopened in the worker
        state = dict(self.__dict__)
        if type(self) is not ArraySource:
            state.pop("_array", None)
        return state


class ZarrSource(ArraySource):
    """Level 0 of an OME-Zarr image (v0.4 or v0.5), or a plain 2-D zarr array, read lazily.

    The pixel size is read from the first ``scale`` transform of the multiscales metadata
    when its axes are in micrometres.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = str(path)
        arr, px_um = self._open()
        super().__init__(arr, px_um, Path(self.path).name)

    def _open(self):
        zarr = _zarr()
        try:
            node = zarr.open(self.path, mode="r")
        except Exception as exc:  # zarr raises several types
            raise ImageReadError(f"{self.path}: cannot open as zarr ({exc}); give an OME-Zarr folder") from None
        if hasattr(node, "shape"):
            arr, px_um = node, None
        else:
            attrs = dict(node.attrs)
            ms = attrs.get("ome", attrs).get("multiscales")
            if not ms:
                raise ImageReadError(f"{self.path}: a zarr group without OME multiscales metadata; give an OME-Zarr image")
            ds = ms[0]["datasets"][0]
            arr = node[ds["path"]]
            px_um = None
            axes = ms[0].get("axes", [])
            units = [a.get("unit") for a in axes if isinstance(a, dict) and a.get("type") == "space"]
            for t in ds.get("coordinateTransformations", []):
                if t.get("type") == "scale" and units and all(u == "micrometer" for u in units):
                    px_um = float(t["scale"][-1])
        if len(arr.shape) > 2:  # t, c, z axes of size 1 (anything else is refused by ArraySource)
            arr = _Squeezed(arr)
        return arr, px_um

    def array(self):
        if "_array" not in self.__dict__:
            self._array = self._open()[0]
        return self._array


class _Squeezed:
    """A view of a zarr array with leading singleton axes dropped (slicing stays lazy)."""

    def __init__(self, arr):
        self._a, self._lead = arr, 0
        while len(arr.shape) - self._lead > 2 and arr.shape[self._lead] == 1:
            self._lead += 1
        self.shape, self.dtype = arr.shape[self._lead:], arr.dtype

    def __getitem__(self, key):
        return self._a[(0,) * self._lead + tuple(key)]


class TiffSource(ArraySource):
    """A big (tiled or striped) TIFF read lazily by window through tifffile's zarr store."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = str(path)
        super().__init__(self._open(), None, Path(self.path).name)

    def _open(self):
        import tifffile

        zarr = _zarr()

        try:
            store = tifffile.imread(self.path, aszarr=True)
            node = zarr.open(store, mode="r")
        except Exception as exc:
            raise ImageReadError(f"{self.path}: cannot read as a TIFF ({exc})") from None
        arr = node if hasattr(node, "shape") else node["0"]
        if len(arr.shape) != 2:
            raise InputError(f"{self.path}: TIFF of shape {arr.shape}; a mosaic must be one 2-D grey plane")
        return arr

    def array(self):
        if "_array" not in self.__dict__:
            self._array = self._open()
        return self._array


class StageTileSource:
    """A folder of stage tiles placed by a positions CSV (``file, x_px, y_px``: top-left corner).

    Overlapping tiles: the later row of the CSV wins. Pixels that no tile covers are filled
    with the median of the covered pixels of the window read.
    """

    def __init__(self, csv_path: str | os.PathLike) -> None:
        import tifffile

        self.path = str(csv_path)
        folder = Path(csv_path).parent
        self.tiles = []
        try:
            with open(csv_path, newline="") as fh:
                rows = list(csv.DictReader(fh))
        except OSError as exc:
            raise ImageReadError(f"{csv_path}: cannot read the positions CSV ({exc})") from None
        for i, r in enumerate(rows, start=2):
            try:
                f, x, y = folder / r["file"], int(round(float(r["x_px"]))), int(round(float(r["y_px"])))
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{csv_path} line {i}: expected columns file, x_px, y_px (numbers); got {r}") from None
            if x < 0 or y < 0:
                raise InputError(f"{csv_path} line {i}: negative position x_px={x}, y_px={y}; shift the positions to >= 0")
            try:
                with tifffile.TiffFile(f) as tf:
                    shp, dt = tf.pages[0].shape, tf.pages[0].dtype
            except Exception as exc:
                raise ImageReadError(f"{f}: cannot read stage tile ({exc})") from None
            self.tiles.append((str(f), y, x, int(shp[0]), int(shp[1])))
        if not self.tiles:
            raise InputError(f"{csv_path}: no stage tiles listed; add rows file, x_px, y_px")
        self.shape = (max(t[1] + t[3] for t in self.tiles), max(t[2] + t[4] for t in self.tiles))
        self.dtype = np.dtype(dt)
        self.px_um = None
        self.name = Path(csv_path).name

    def read(self, y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
        import tifffile

        out = np.zeros((y1 - y0, x1 - x0), self.dtype)
        covered = np.zeros(out.shape, bool)
        for f, ty, tx, th, tw in self.tiles:
            a, b, c, d = max(y0, ty), min(y1, ty + th), max(x0, tx), min(x1, tx + tw)
            if a < b and c < d:
                img = tifffile.imread(f)
                out[a - y0 : b - y0, c - x0 : d - x0] = img[a - ty : b - ty, c - tx : d - tx]
                covered[a - y0 : b - y0, c - x0 : d - x0] = True
        if not covered.all() and covered.any():
            out[~covered] = np.median(out[covered])
        return out


def open_mosaic(path: str | os.PathLike):
    """The mosaic source for a path: OME-Zarr folder, ``.tif/.tiff`` file, or stage-tile ``.csv``."""
    p = Path(path)
    if not p.exists():
        raise ImageReadError(f"{p}: no such mosaic; give an OME-Zarr folder, a TIFF or a positions CSV")
    if p.is_dir() or p.suffix.lower() == ".zarr":
        return ZarrSource(p)
    if p.suffix.lower() in (".tif", ".tiff", ".btf"):
        return TiffSource(p)
    if p.suffix.lower() == ".csv":
        return StageTileSource(p)
    raise ImageReadError(f"{p}: unknown mosaic format '{p.suffix}'; give an OME-Zarr folder, a TIFF or a positions CSV")


def create_ome_zarr(path: str | os.PathLike, shape: tuple[int, int], dtype: Any, px_um: float, chunk_px: int = 1024):
    """Create an empty 2-D OME-Zarr (v0.4 metadata, zarr format 2) and return its level-0 array to fill.

    Only level 0 is written (no pyramid): enough for measurement; a viewer may want levels.
    """
    zarr = _zarr()
    try:  # zarr 3
        root = zarr.open_group(str(path), mode="w", zarr_format=2)
        arr = root.create_array("0", shape=tuple(shape), dtype=dtype, chunks=(chunk_px, chunk_px), fill_value=0)
    except TypeError:  # zarr 2
        root = zarr.open_group(str(path), mode="w")
        arr = root.create_dataset("0", shape=tuple(shape), dtype=dtype, chunks=(chunk_px, chunk_px), fill_value=0)
    root.attrs["multiscales"] = [{
        "version": "0.4", "name": Path(path).name,
        "axes": [{"name": "y", "type": "space", "unit": "micrometer"}, {"name": "x", "type": "space", "unit": "micrometer"}],
        "datasets": [{"path": "0", "coordinateTransformations": [{"type": "scale", "scale": [float(px_um), float(px_um)]}]}],
    }]
    return arr


# --------------------------------------------------------------------------- tiling
def tile_grid(shape: tuple[int, int], tile_px: int, halo_px: int) -> list[tuple[tuple[int, int, int, int], tuple[int, int, int, int]]]:
    """``[(core, window), ...]`` in raster order; boxes are ``(y0, y1, x0, x1)``, windows clipped to the mosaic."""
    H, W = shape
    out = []
    for y0 in range(0, H, tile_px):
        for x0 in range(0, W, tile_px):
            core = (y0, min(y0 + tile_px, H), x0, min(x0 + tile_px, W))
            win = (max(y0 - halo_px, 0), min(core[1] + halo_px, H), max(x0 - halo_px, 0), min(core[3] + halo_px, W))
            out.append((core, win))
    return out


def stage_reach_px(pipeline) -> int:
    """Pixels of context the pipeline's filters and measure stage look at around a particle."""
    reach = 0
    for st in pipeline.filters:
        for k, v in vars(st).items():
            if k.endswith("_px") and isinstance(v, (int, float)):
                reach += int(math.ceil(4 * v if k.startswith("sigma") else v))
    m = pipeline.measure
    reach += int(math.ceil(max(getattr(m, "margin_px", 0) + getattr(m, "bg_width_px", 0), getattr(m, "core_depth_px", 0)))) + 1
    return reach


def tile_invariant(pipeline):
    """The pipeline without its image-global decisions, and their names.

    A stage whose output depends on the whole frame (``image_global = True``: the flat-field
    polynomial) gives another result on every tile; run per tile it would make a particle's
    size depend on where the tile seams fall. A mosaic runs without them. The edge-profile
    diameter (``measure.diameter = "edge"``) fits the optics (blur, halo) to the whole frame,
    so on tiles it is replaced by the grey-level integral (``"subpixel"``). The threshold
    level, the other frame-wide decision, is fixed once (:func:`_fixed_threshold`).
    """
    import dataclasses

    from katimage.segment import Pipeline

    dropped = [s.name for s in pipeline.filters if getattr(s, "image_global", False)]
    stages = [s for s in pipeline.stages if not getattr(s, "image_global", False)]
    m = pipeline.measure
    if getattr(m, "diameter", None) == "edge":
        dropped.append("measure.diameter = 'edge' (optics fitted per frame; 'subpixel' used)")
        stages = [dataclasses.replace(s, diameter="subpixel") if s is m else s for s in stages]
    if not dropped:
        return pipeline, []
    return Pipeline(stages), dropped


def _fixed_threshold(pipeline, source, px_um, tile_px, sample_px):
    """The pipeline with its threshold replaced by the level chosen on a sample of the filtered mosaic."""
    from katimage.registry import create
    from katimage.segment import Pipeline

    th = pipeline.threshold
    if th.name == "local":
        return pipeline, None, None
    cores = tile_grid(source.shape, tile_px, 0)
    step = max(1, int(math.ceil(math.sqrt(source.shape[0] * source.shape[1] / sample_px))))
    parts = []
    for core, _ in cores:
        img = source.read(*core)
        for st in pipeline.filters:
            img = st.apply(img, px_um)
        parts.append(np.ascontiguousarray(img[::step, ::step]).ravel())
    sample = np.concatenate(parts)
    side = int(math.ceil(math.sqrt(sample.size)))
    sample = np.pad(sample, (0, side * side - sample.size), mode="reflect" if sample.size > 1 else "edge").reshape(side, side)
    level = float(th.level(sample))
    _, polarity = th.mask(sample, level)
    manual = create("stage", {"use": "manual", "level_grey": level, "polarity": polarity})
    stages = [manual if s is th else s for s in pipeline.stages]
    return Pipeline(stages), level, polarity


def _measure_tile(source, pipeline_dict, px_um, core, window, reach_px, name):
    """Measure one window; keep the rows whose centroid lies in the core (mosaic-frame columns)."""
    from scipy import ndimage

    from katimage.segment import Pipeline

    pipeline = Pipeline.from_dict(pipeline_dict)
    wy0, wy1, wx0, wx1 = window
    img = source.read(wy0, wy1, wx0, wx1)
    res = pipeline.run(img, px_um, name=name, keep_intermediates=False)
    t = res.table
    if len(t) == 0:
        return {}, []
    cy = t["y_um"] / px_um - 0.5 + wy0
    cx = t["x_um"] / px_um - 0.5 + wx0
    cy0, cy1, cx0, cx1 = core
    keep = (cy >= cy0) & (cy < cy1) & (cx >= cx0) & (cx < cx1)
    objs = ndimage.find_objects(res.labels)
    lab = np.asarray(t["label"], np.int64)
    box = np.array([[objs[k - 1][0].start, objs[k - 1][0].stop, objs[k - 1][1].start, objs[k - 1][1].stop] for k in lab], np.int64).reshape(-1, 4)
    box += np.array([wy0, wy0, wx0, wx0])
    H, W = source.shape
    # cut by the window inside the mosaic (the particle or its measurement context)
    cut = (((box[:, 0] - reach_px < wy0) & (wy0 > 0)) | ((box[:, 1] + reach_px > wy1) & (wy1 < H))
           | ((box[:, 2] - reach_px < wx0) & (wx0 > 0)) | ((box[:, 3] + reach_px > wx1) & (wx1 < W)))
    cols = {k: np.asarray(t[k])[keep] for k in t.columns}
    cols["y_um"] = (cy[keep] + 0.5) * px_um
    cols["x_um"] = (cx[keep] + 0.5) * px_um
    cols["_box"] = box[keep]
    cols["_cut"] = cut[keep]
    return cols, list(res.findings)


@dataclass
class MosaicResult:
    """The particle table of a mosaic and what the tiling decided.

    Attributes
    ----------
    table : Table
        Same columns as for one image; coordinates, ``edge``, ``ml_weight``,
        ``image_h_px``, ``image_w_px`` in the mosaic's frame; labels 1..n.
    shape : (int, int)
    tile_px, halo_px : int
    level, polarity
        The one threshold used on every tile (None for a local threshold).
    n_tiles : int
    n_cut : int
        Particles measured on a cut window (halo too small); flagged edge, weight 0.
    halo_from : str
        "declared", or how the halo was measured.
    findings : list of katimage.verdict.Finding
    """

    table: Table
    shape: tuple[int, int]
    tile_px: int
    halo_px: int
    level: float | None
    polarity: str | None
    n_tiles: int
    n_cut: int
    halo_from: str = "declared"
    findings: list = field(default_factory=list)


def measure_mosaic(source, px_um: float | None = None, *, pipeline=None, tile_px: int = 2048,
                   halo_px: int | None = None, max_d_um: float | None = None, sample_px: int = 1 << 22,
                   scheduler: Any = None, name: str | None = None) -> MosaicResult:
    """Measure the particles of a mosaic tile by tile (memory bounded by the tile size).

    Parameters
    ----------
    source : str, path-like, array-like or mosaic source
        An OME-Zarr folder, a TIFF, a positions CSV (:func:`open_mosaic`), a 2-D array
        (numpy, zarr, dask) or a source object (``shape``, ``dtype``, ``read(y0, y1, x0, x1)``).
    px_um : float, optional
        Pixel size [um/px]; default: the file's calibration (OME-Zarr scale).
    pipeline : Pipeline, optional
        Default :func:`katimage.segment.default_pipeline`.
    tile_px : int
        Side of the core tiles [px].
    halo_px : int, optional
        Halo around each core [px]; at least the largest particle extent plus the stage
        reach (:func:`stage_reach_px`).
    max_d_um : float, optional
        Largest particle diameter [um]: halo = ceil(max_d_um / px_um) + reach. With neither
        ``halo_px`` nor ``max_d_um`` the halo is measured on a probe tile (the central one).
    sample_px : int
        Pixels of the filtered mosaic sampled to choose the one threshold level.
    scheduler : None, str or dask.distributed.Client
        None: plain loop. Otherwise tiles are ``dask.delayed`` tasks computed with this scheduler.
    name : str, optional
        Value of the ``image`` column (default: the source's name).

    Returns
    -------
    MosaicResult
    """
    from katimage._validate import positive
    from katimage.segment.geometry import ml_weights
    from katimage.segment import default_pipeline
    from katimage.verdict import Finding

    if isinstance(source, (str, os.PathLike)):
        source = open_mosaic(source)
    elif not hasattr(source, "read"):
        source = ArraySource(source)
    px_um = px_um if px_um is not None else source.px_um
    if px_um is None:
        raise CalibrationError(f"{source.name}: no pixel size in the file; give --px-um")
    px_um = positive("px_um", px_um, fix="give the pixel size [um/px] (--px-um)")
    tile_px = int(tile_px)
    if tile_px < 64:
        raise ConfigError(f"tile_px = {tile_px} is too small; give --tile-px >= 64 (e.g. 2048)")
    if source.dtype.kind not in "uif":
        raise InputError(f"mosaic {source.name} has dtype {source.dtype}; expected integer or float grey values")
    pipeline = pipeline or default_pipeline()
    name = name or source.name
    reach = stage_reach_px(pipeline)
    findings = []
    pipeline, dropped = tile_invariant(pipeline)
    if dropped:
        findings.append(Finding(
            "warning", "global_stage_skipped",
            f"the image-global stage(s) {', '.join(dropped)} cannot run tile by tile and were left out of the mosaic "
            "(an uneven background of the whole scan is not corrected)",
            "correct the illumination before stitching, or measure the fields one by one"))
    tiled, level, polarity = _fixed_threshold(pipeline, source, px_um, tile_px, sample_px)
    if halo_px is None and max_d_um is not None:
        halo_px = int(math.ceil(positive("max_d_um", max_d_um, fix="give the largest particle diameter [um]") / px_um)) + reach
    if halo_px is None:  # measure it on the central tile
        grid = tile_grid(source.shape, tile_px, 0)
        core = grid[len(grid) // 2][0]
        probe = tiled.run(source.read(*core), px_um, keep_intermediates=False).table
        ext = int(max(np.max(probe["bbox_w_px"], initial=0), np.max(probe["bbox_h_px"], initial=0)))
        halo_px = 2 * ext + reach
        halo_from = f"measured: 2 x the largest particle extent on the central tile ({ext} px) + stage reach {reach} px"
    else:
        halo_from = "declared"
    halo_px = int(halo_px)
    if halo_px < reach:
        raise ConfigError(f"halo_px = {halo_px} is less than the stages' reach ({reach} px); give --halo-px >= {reach} + the largest particle diameter [px]")

    grid = tile_grid(source.shape, tile_px, halo_px)
    spec = tiled.to_dict()
    args = [(source, spec, px_um, core, win, reach, name) for core, win in grid]
    if scheduler is None:
        outs = [_measure_tile(*a) for a in args]
    else:
        try:
            import dask
        except ImportError:
            raise ConfigError("a dask scheduler needs dask: pip install 'katimage[dask]'") from None
        tasks = [dask.delayed(_measure_tile, pure=True)(*a) for a in args]
        if isinstance(scheduler, str):
            outs = dask.compute(*tasks, scheduler=scheduler)
        else:
            outs = scheduler.compute(tasks, sync=True)
    parts = [o[0] for o in outs if o[0]]
    for o in outs:
        findings.extend(o[1])
    H, W = source.shape
    if parts:
        cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    else:
        empty = tiled.run(np.zeros((8, 8), source.dtype), px_um, name=name, keep_intermediates=False).table
        cols = {k: np.asarray(empty[k]) for k in empty.columns}
        cols["_box"], cols["_cut"] = np.zeros((0, 4), np.int64), np.zeros(0, bool)
    box, cut = cols.pop("_box"), cols.pop("_cut")
    n = len(cut)
    edge = (box[:, 0] == 0) | (box[:, 2] == 0) | (box[:, 1] == H) | (box[:, 3] == W) | cut
    cols["edge"] = edge
    cols["ml_weight"] = ml_weights(cols["bbox_w_px"], cols["bbox_h_px"], W, H, edge)
    cols["image_h_px"] = np.full(n, H, np.int64)
    cols["image_w_px"] = np.full(n, W, np.int64)
    cols["label"] = np.arange(1, n + 1, dtype=np.int64)
    n_cut = int(cut.sum())
    if n_cut:
        need = int(np.max(np.maximum(box[cut, 1] - box[cut, 0], box[cut, 3] - box[cut, 2]))) + reach
        findings.append(Finding("warning", "halo_too_small",
                                f"{n_cut} particle(s) reach the halo's outer edge (halo {halo_px} px); they are flagged edge with weight 0",
                                f"measure again with --halo-px >= {need}"))
    return MosaicResult(Table(cols), (H, W), tile_px, halo_px, level, polarity, len(grid), n_cut, halo_from, findings)
