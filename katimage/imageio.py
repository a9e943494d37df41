"""Reading micrographs with their pixel size, and writing calibrated TIFFs.

Calibration sources, in order of precedence:

1. an explicit override (``px_um=`` argument: CLI ``--px-um`` or ``kat.toml``),
2. OME-TIFF ``PhysicalSizeX`` / ``PhysicalSizeXUnit``,
3. ImageJ TIFF: ``XResolution`` (pixels per unit) with ``unit=`` in the ImageJ
   description (micron, um, nm, mm, cm, inch),
4. plain TIFF ``XResolution`` with ``ResolutionUnit`` centimetre or inch; 72, 96, 150 and 300 dpi
   are the defaults of many programs, not a measurement, and are ignored with a warning.

Microscope files (:func:`microscope_calibration`): the physical pixel size an SEM/TEM
writes in its own metadata, read through tifffile's parsers (FEI/Thermo ``[Scan]
PixelWidth``, Zeiss ``ap_image_pixel_size``, Olympus SIS ``pixelsizex``), comes before
OME/ImageJ/resolution tags. A microscope file without one has only a display
resolution in its resolution tag (the FEI XL/Sirion SFEG files of ``sem_sio2`` carry
89/3 px per cm, i.e. 337 um/px, a 24 cm wide print of a 32 um field); it is refused
with a :class:`~katimage.errors.CalibrationError` that names the fixes: a magnification
table (:func:`read_magnification_table`, ``--magnification-table``, kat.toml
``[calibration] magnification_table``: magnification -> nm/px, the magnification read
from the metadata) or ``--px-um``. Pixels that are not square (x and y sizes differing
by more than 0.5 %) are refused: katimage sizes with one pixel size, and taking one of
the two silently would bias every diameter.

No calibration and no override is a :class:`~katimage.errors.CalibrationError` naming
the file and the two ways to fix it. katimage never assumes 1 px = 1 um.

Grey conversion: RGB(A) images are converted to luminance (ITU-R BT.601 weights, as
ImageJ's "weighted" conversion) with a warning recorded on the micrograph.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from katimage.errors import CalibrationError, ImageReadError, InputError, KatimageError, OutputError

__all__ = [
    "IMAGE_SUFFIXES",
    "MicroscopeCalibration",
    "Micrograph",
    "atomic_path",
    "atomic_write",
    "microscope_calibration",
    "check_measurable",
    "check_writable",
    "sweep_partial_files",
    "iter_micrographs",
    "read_calibration",
    "read_magnification_table",
    "read_micrographs",
    "stack_frames",
    "write_tiff",
]

IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg")

#: length unit -> micrometres
_UNIT_UM = {
    "um": 1.0, "µm": 1.0, "μm": 1.0, "micron": 1.0, "microns": 1.0, "micrometer": 1.0, "micrometre": 1.0,
    "nm": 1e-3, "nanometer": 1e-3, "mm": 1e3, "millimeter": 1e3, "cm": 1e4, "centimeter": 1e4,
    "m": 1e6, "meter": 1e6, "inch": 25400.0, "in": 25400.0, "pm": 1e-6, "å": 1e-4, "angstrom": 1e-4,
}
_DEFAULT_DPI = (72.0, 96.0, 150.0, 300.0)  # display/print resolutions, never a microscope's


@dataclass
class Micrograph:
    """One 2-D field of view with its calibration.

    Attributes
    ----------
    data : (M, N) ndarray
        Grey image as stored (uint8, uint16, float ...), RGB already converted.
    px_um : float
        Pixel size [um/px].
    path : str
        Source file.
    frame : int
        Page index within a multi-page file (0 for single images).
    n_frames : int
        Number of frames in the file.
    calibration_source : str
        Where ``px_um`` came from ("override", "OME", "ImageJ", "TIFF resolution").
    warnings : list of str
        Conversions applied on reading (RGB to grey, ignored default dpi ...).
    """

    data: np.ndarray
    px_um: float
    path: str
    frame: int = 0
    n_frames: int = 1
    calibration_source: str = ""
    warnings: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """File name, with ``[frame]`` for multi-page files."""
        base = Path(self.path).name
        return f"{base}[{self.frame}]" if self.n_frames > 1 else base


def _unit_factor(unit: str | None) -> float | None:
    if unit is None:
        return None
    return _UNIT_UM.get(str(unit).strip().lower().replace("\\u00b5", "µ"))


def _ome_calibration(description: str) -> float | None:
    try:
        root = ET.fromstring(description)
    except ET.ParseError:
        return None
    for el in root.iter():
        if el.tag.endswith("Pixels") and "PhysicalSizeX" in el.attrib:
            f = _unit_factor(el.attrib.get("PhysicalSizeXUnit", "µm"))
            if f is None:
                return None
            return float(el.attrib["PhysicalSizeX"]) * f
    return None


def _resolution(tag) -> float | None:
    if tag is None:
        return None
    value = tag.value
    if isinstance(value, tuple):
        num, den = value
        return num / den if den else None
    return float(value)


#: relative difference of the x and y pixel sizes above which pixels are not square
_SQUARE_TOL = 0.005


@dataclass(frozen=True)
class MicroscopeCalibration:
    """What a microscope's own metadata say about the pixel size.

    Attributes
    ----------
    vendor : str
        "FEI", "Zeiss", "Olympus SIS".
    px_x_um, px_y_um : float or None
        Physical pixel size [um/px] when the metadata carry it.
    magnification : float or None
        Nominal magnification (for a magnification table).
    """

    vendor: str
    px_x_um: float | None = None
    px_y_um: float | None = None
    magnification: float | None = None


def _number(value) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def _parse_magnification(value) -> float | None:
    """``10000``, ``"10000x"``, ``"10.00 K X"`` -> 10000.0."""
    if isinstance(value, (int, float)):
        return _number(value)
    text = str(value).strip().lower().replace(" ", "").rstrip("x")
    scale = 1.0
    if text.endswith("k"):
        text, scale = text[:-1], 1e3
    elif text.endswith("m"):
        text, scale = text[:-1], 1e6
    v = _number(text)
    return v * scale if v else None


def _plausible_m(v) -> float | None:
    """A pixel size in metres between 1 pm and 1 mm, in um; else None."""
    v = _number(v)
    return v * 1e6 if v is not None and 1e-12 <= v <= 1e-3 else None


def microscope_calibration(tif) -> MicroscopeCalibration | None:
    """The pixel size and magnification an SEM/TEM wrote in its metadata (tifffile parsers).

    Parameters
    ----------
    tif : tifffile.TiffFile

    Returns
    -------
    MicroscopeCalibration or None
        None when the file has no microscope metadata tifffile knows.

    Notes
    -----
    - FEI/Thermo (``fei_metadata``): HELIOS style ``[Scan] PixelWidth/PixelHeight`` [m]
      and ``[Beam]`` / ``[Image]`` magnification; SFEG style (XL, Sirion) has no pixel
      size, only ``[Vector] Magnification`` (its ``DatabarData.flMagn`` is 117.5 mm /
      magnification, the width of a reference print, not of the field).
    - Zeiss (``sem_metadata``): ``ap_image_pixel_size`` (value, unit) and ``ap_mag``.
    - Olympus SIS (``sis_metadata``): ``pixelsizex/pixelsizey`` [m], ``magnification``.
    """
    fei = getattr(tif, "fei_metadata", None)
    if fei:
        scan = fei.get("Scan") or fei.get("EScan") or {}
        px = _plausible_m(scan.get("PixelWidth"))
        py = _plausible_m(scan.get("PixelHeight")) or px
        mag = None
        for sec, key in (("Vector", "Magnification"), ("Beam", "Magnification"), ("Image", "Magnification"),
                         ("EBeam", "Magnification")):
            mag = mag or _parse_magnification((fei.get(sec) or {}).get(key))
        return MicroscopeCalibration("FEI", px, py, mag)
    sem = getattr(tif, "sem_metadata", None)
    if sem:
        px = None
        ps = sem.get("ap_image_pixel_size") or sem.get("ap_pixel_size")
        if isinstance(ps, tuple) and len(ps) >= 3:
            f = _unit_factor(ps[2])
            v = _number(ps[1])
            px = v * f if (v and f) else None
        mag = sem.get("ap_mag")
        mag = _parse_magnification(mag[1]) if isinstance(mag, tuple) and len(mag) > 1 else None
        return MicroscopeCalibration("Zeiss", px, px, mag)
    sis = getattr(tif, "sis_metadata", None)
    if sis:
        px = _plausible_m(sis.get("pixelsizex"))
        py = _plausible_m(sis.get("pixelsizey")) or px
        return MicroscopeCalibration("Olympus SIS", px, py, _parse_magnification(sis.get("magnification")))
    return None


def read_magnification_table(path: str | os.PathLike) -> list[tuple[float, float]]:
    """A magnification table: ``[(magnification, px_um), ...]`` sorted by magnification.

    Parameters
    ----------
    path : path-like
        CSV with a header. The magnification column's name starts with ``mag``. The pixel
        size is taken from, in order: ``Length [unit]`` divided by ``Pixels`` (a scale bar
        of that length measured over that many pixels, as ``sem_sio2/ConversionFactors.csv``),
        or a column named ``nm/px``, ``nm_per_px``, ``um/px`` or ``um_per_px``. When both
        and a ``Conversion`` column exist, they must agree within 0.1 %.

    Raises
    ------
    ConfigError
        Missing file, missing columns, non-numeric or non-positive values, the same
        magnification twice with different sizes.
    """
    import csv
    import re

    from katimage.errors import ConfigError

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise ConfigError(f"magnification table {path}: cannot read it ({exc.strerror or exc})") from None
    rows = list(csv.reader(text.splitlines()))
    rows = [r for r in rows if any(c.strip() for c in r)]
    if len(rows) < 2:
        raise ConfigError(f"magnification table {path}: needs a header and at least one row (Mag,Pixels,Length [nm])")
    head = [h.strip() for h in rows[0]]
    low = [h.lower() for h in head]
    mag_col = next((i for i, h in enumerate(low) if h.startswith("mag")), None)
    pix_col = next((i for i, h in enumerate(low) if h.startswith("pixel")), None)
    len_col, len_f = None, None
    for i, h in enumerate(head):
        m = re.match(r"\s*length\s*[\[(]\s*([^\])]+)\s*[\])]", h, re.I)
        if m:
            len_col, len_f = i, _unit_factor(m.group(1))
    per_col, per_f = None, None
    for i, h in enumerate(low):
        m = re.match(r"\s*(nm|um|µm)\s*(/|_per_)\s*px", h)
        if m:
            per_col, per_f = i, _unit_factor(m.group(1))
    conv_col = next((i for i, h in enumerate(low) if h.startswith("conversion")), None)
    if mag_col is None or not ((pix_col is not None and len_col is not None and len_f) or (per_col is not None and per_f)):
        raise ConfigError(
            f"magnification table {path}: columns {head}; need a magnification column (Mag) and either "
            "Pixels with Length [nm] (a scale bar) or a nm/px column")
    out: dict[float, float] = {}
    for n, r in enumerate(rows[1:], start=2):
        try:
            mag = float(r[mag_col])
            if pix_col is not None and len_col is not None and len_f:
                px = float(r[len_col]) * len_f / float(r[pix_col])
                if per_col is not None and per_f:
                    other = float(r[per_col]) * per_f
                    if abs(other - px) > 1e-3 * px:
                        raise ConfigError(f"magnification table {path} line {n}: Length/Pixels = {px * 1e3:.6g} nm/px "
                                          f"but {head[per_col]} = {other * 1e3:.6g} nm/px; fix one of them")
                elif conv_col is not None and abs(float(r[conv_col]) * 1e-3 - px) > 1e-3 * px:
                    raise ConfigError(f"magnification table {path} line {n}: Length/Pixels = {px * 1e3:.6g} nm/px but "
                                      f"{head[conv_col]} = {r[conv_col]}; fix one of them")
            else:
                px = float(r[per_col]) * per_f
        except ConfigError:
            raise
        except (ValueError, IndexError, ZeroDivisionError):
            raise ConfigError(f"magnification table {path} line {n}: {','.join(r)!r} is not numbers in the columns {head}") from None
        if not (np.isfinite(mag) and mag > 0 and np.isfinite(px) and px > 0):
            raise ConfigError(f"magnification table {path} line {n}: magnification and pixel size must be > 0")
        if mag in out and abs(out[mag] - px) > 1e-3 * px:
            raise ConfigError(f"magnification table {path}: magnification {mag:g} appears twice with different sizes")
        out[mag] = px
    return sorted(out.items())


def _from_table(path: Path, table_path, mag: float | None, vendor: str) -> float:
    table = read_magnification_table(table_path)
    if mag is None:
        raise CalibrationError(
            f"{path}: the {vendor} metadata carry no magnification to look up in {table_path}; give --px-um X")
    for m, px in table:
        if abs(m - mag) <= 5e-3 * mag:
            return px
    raise CalibrationError(
        f"{path}: magnification {mag:g}x is not in {table_path} (has {', '.join(f'{m:g}' for m, _ in table)}); "
        "add a row for it (measure its scale bar) or give --px-um X")


def read_calibration(path: str | os.PathLike, *, magnification_table: str | os.PathLike | None = None,
                     data: bytes | None = None) -> tuple[float | None, str, list[str]]:
    """The pixel size a file carries.

    Parameters
    ----------
    path : str or path-like
        Image file. Only TIFF files carry calibration katimage reads.
    data : bytes, optional
        The file's bytes, already read (then ``path`` only names it).

    Returns
    -------
    px_um : float or None
        Pixel size [um/px], None when the file carries none (or only a default dpi).
    source : str
        "FEI", "Zeiss", "Olympus SIS" (metadata pixel size), "magnification table",
        "OME", "ImageJ", "TIFF resolution" or "" when none.
    warnings : list of str

    Raises
    ------
    CalibrationError
        A microscope file without a physical pixel size and no magnification table (its
        resolution tag is a display resolution), a magnification missing from the table,
        or pixels that are not square.
    """
    path = Path(path)
    notes: list[str] = []
    if path.suffix.lower() not in (".tif", ".tiff"):
        return None, "", notes
    import tifffile

    try:
        with _tifffile_log(), tifffile.TiffFile(_source(path, data)) as tif:
            page = tif.pages[0]
            scope = _scope_calibration(path, tif, magnification_table)
            if scope is not None:
                return scope
            if tif.is_ome and tif.ome_metadata:
                px = _ome_calibration(tif.ome_metadata)
                if px and px > 0:
                    return px, "OME", notes
            xres = _resolution(page.tags.get("XResolution"))
            if tif.is_imagej:
                meta = tif.imagej_metadata or {}
                unit = meta.get("unit")
                f = _unit_factor(unit)
                if xres and f and xres > 0:
                    return f / xres, "ImageJ", notes
                if unit and f is None:
                    notes.append(f"ImageJ unit {unit!r} is not a length unit; calibration ignored")
            runit = page.tags.get("ResolutionUnit")
            runit = int(runit.value) if runit is not None else 2
            _check_square(path, xres, _resolution(page.tags.get("YResolution")), "resolution tags")
            if xres and xres > 0 and runit in (2, 3):
                dpi = xres if runit == 2 else xres * 2.54
                if any(abs(dpi - d) < 1e-3 * d for d in _DEFAULT_DPI):
                    notes.append(f"resolution {dpi:.4g} dpi looks like a software default, not a calibration; ignored")
                    return None, "", notes
                return (25400.0 if runit == 2 else 1e4) / xres, "TIFF resolution", notes
    except CalibrationError:
        raise
    except (tifffile.TiffFileError, OSError, ValueError, KeyError, IndexError) as exc:
        raise ImageReadError(f"{path}: cannot read TIFF tags ({exc})") from None
    return None, "", notes


def _check_square(path: Path, x, y, what: str) -> None:
    if x and y and abs(x - y) > _SQUARE_TOL * max(x, y):
        raise CalibrationError(
            f"{path}: pixels are not square ({what}: x {x:.6g}, y {y:.6g}); katimage sizes with one pixel size: "
            "resample the image to square pixels, or give --px-um X if you know the tags are wrong")


def _scope_calibration(path: Path, tif, magnification_table) -> tuple[float, str, list[str]] | None:
    """Calibration from microscope metadata (or its magnification), None when not a microscope file."""
    cal = microscope_calibration(tif)
    if cal is None:
        if magnification_table is not None:
            raise CalibrationError(f"{path}: a magnification table was given but the file has no microscope "
                                   "metadata with a magnification; give --px-um X")
        return None
    notes: list[str] = []
    if cal.px_x_um:
        _check_square(path, cal.px_x_um, cal.px_y_um, f"{cal.vendor} pixel size [um]")
        if magnification_table is not None and cal.magnification:
            px_t = _from_table(path, magnification_table, cal.magnification, cal.vendor)
            if abs(px_t - cal.px_x_um) > 0.02 * cal.px_x_um:
                notes.append(f"{cal.vendor} metadata give {cal.px_x_um * 1e3:.4g} nm/px, the magnification table "
                             f"{px_t * 1e3:.4g} nm/px at {cal.magnification:g}x; the metadata pixel size is used")
        return cal.px_x_um, cal.vendor, notes
    if magnification_table is not None:
        px = _from_table(path, magnification_table, cal.magnification, cal.vendor)
        notes.append(f"pixel size {px * 1e3:.4g} nm/px from the magnification table at {cal.magnification:g}x "
                     f"({cal.vendor} metadata)")
        return px, "magnification table", notes
    page = tif.pages[0]
    xres = _resolution(page.tags.get("XResolution"))
    runit = page.tags.get("ResolutionUnit")
    runit = int(runit.value) if runit is not None else 2
    shown = ""
    if xres and runit in (2, 3):
        shown = (f"; its resolution tag ({xres:.4g} px per {'inch' if runit == 2 else 'cm'} = "
                 f"{(25400.0 if runit == 2 else 1e4) / xres:.4g} um/px) is a display resolution, not a calibration")
    mag = f" (magnification {cal.magnification:g}x)" if cal.magnification else ""
    raise CalibrationError(
        f"{path}: {cal.vendor} microscope file without a pixel size in its metadata{mag}{shown}. "
        "Fix: give --magnification-table FILE.csv ([calibration] magnification_table in kat.toml) or --px-um X")


def _to_grey(arr: np.ndarray, notes: list[str]) -> np.ndarray:
    if arr.ndim == 3 and arr.shape[-1] in (3, 4):
        notes.append(f"RGB{'A' if arr.shape[-1] == 4 else ''} image converted to grey (luminance 0.299 R + 0.587 G + 0.114 B)")
        rgb = arr[..., :3].astype(np.float64)
        grey = rgb @ np.array([0.299, 0.587, 0.114])
        if np.issubdtype(arr.dtype, np.integer):
            grey = np.clip(np.rint(grey), 0, np.iinfo(arr.dtype).max).astype(arr.dtype)
        return grey
    return arr


def _source(path: Path, data: bytes | None):
    """What the decoders open: the file, or its bytes already read (hashed by the cache)."""
    import io

    return path if data is None else io.BytesIO(data)


#: default pixel budget of one file (all frames, decompressed); KATIMAGE_MAX_PIXELS overrides it
MAX_PIXELS = 2**27
_BUDGET_ENV = "KATIMAGE_MAX_PIXELS"


def max_pixels() -> int:
    """The pixel budget of one image file: ``KATIMAGE_MAX_PIXELS`` when set, else :data:`MAX_PIXELS`."""
    text = os.environ.get(_BUDGET_ENV, "").strip()
    if not text:
        return MAX_PIXELS
    try:
        value = int(float(text))
    except ValueError:
        value = 0
    if value < 1:
        raise ImageReadError(f"{_BUDGET_ENV} = {text!r}: expected a whole number of pixels >= 1, e.g. {MAX_PIXELS}")
    return value


def _check_pixel_budget(path: Path, n_values: int, shape) -> None:
    """Refuse, before decompressing, a file whose pixels exceed the budget (a small zlib TIFF can hold 4e8)."""
    budget = max_pixels()
    if n_values > budget:
        raise ImageReadError(
            f"{path}: {n_values:.3g} pixel values decompressed (shape {tuple(shape)}) exceed the pixel budget of "
            f"{budget:.3g} ({budget * 4 * 8 / 2**30:.0f} GiB while sizing); crop, tile or bin the image, or raise "
            f"the budget with {_BUDGET_ENV}=N"
        )


@contextlib.contextmanager
def _tifffile_log() -> Iterator[list[str]]:
    """Collect what tifffile logs while a file is read, instead of letting it print to stderr.

    tifffile reports damaged tags through the logging module; without a handler, Python
    prints those records before katimage's own one-line error. They are returned as notes.
    """
    import logging

    logger = logging.getLogger("tifffile")
    records: list[str] = []

    class _Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            msg = " ".join(record.getMessage().split())
            if msg and msg not in records:
                records.append(msg)

    handler, propagate = _Collect(logging.DEBUG), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield records
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def _palette_to_grey(index: np.ndarray, rgb: np.ndarray, notes: list[str]) -> np.ndarray:
    """Grey values of a palette (indexed) image: the palette's grey levels, or the indices for a colour LUT.

    Parameters
    ----------
    index : (M, N) ndarray of int
        Palette indices as stored.
    rgb : (K, 3) ndarray
        The palette.
    """
    rgb = np.asarray(rgb)
    if rgb.shape[0] and np.array_equal(rgb[:, 0], rgb[:, 1]) and np.array_equal(rgb[:, 0], rgb[:, 2]):
        grey = rgb[:, 0]
        grey = grey.astype(np.uint8 if grey.max(initial=0) < 256 else np.uint16)
        notes.append("palette image: grey levels taken from its grey palette")
        return grey[np.clip(index, 0, len(grey) - 1)]
    notes.append("palette image with a colour LUT: the stored index values are the grey levels (as ImageJ), "
                 "the LUT only colours the display")
    return index


def _bilevel_to_grey(arr: np.ndarray, notes: list[str]) -> np.ndarray:
    """A 1-bit (bilevel) image as uint8 0/255 grey values; other images unchanged."""
    if arr.dtype != np.bool_:
        return arr
    notes.append("1-bit (bilevel) image read as grey levels 0 and 255")
    return arr.astype(np.uint8) * np.uint8(255)


def _float32_safe(arr: np.ndarray, notes: list[str]) -> np.ndarray:
    """A float image whose values the float32 filters can hold: scaled by an exact power of two if needed.

    Values beyond about 1e30 (or all below 1e-30) would overflow to inf or underflow to 0 in
    float32; a power-of-two scale changes no relative grey level.
    """
    if arr.dtype.kind != "f" or arr.size == 0:
        return arr
    with np.errstate(invalid="ignore"):
        finite = np.abs(arr[np.isfinite(arr)])
    peak = float(finite.max()) if finite.size else 0.0
    if peak == 0.0 or 1e-30 <= peak <= 1e30:
        return arr
    k = int(np.frexp(peak)[1]) - 16  # peak * 2**-k in [2**15, 2**16)
    notes.append(f"float grey values up to {peak:.3g} scaled by 2^{-k} (exact) to stay inside float32; "
                 "grey levels in the tables are in scaled units")
    return np.ldexp(arr.astype(np.float64), -k)


def _tiff_series(tif, path: Path, notes: list[str]) -> list:
    """The series of a TIFF to measure: full-resolution pages of every size (none dropped silently)."""
    keep = []
    for i, s in enumerate(tif.series):
        page = s.pages[0] if len(s.pages) else None
        if i and page is not None and getattr(page, "is_reduced", False):
            notes.append(f"series {i} (shape {tuple(s.shape)}) is a reduced-resolution copy (thumbnail); not measured")
            continue
        if i:
            notes.append(f"series {i} has pages of another size (shape {tuple(s.shape)}) than series 0 "
                         f"{tuple(tif.series[0].shape)}: measured as separate fields")
        keep.append(s)
    return keep


def _read_pixels(path: Path, data: bytes | None = None) -> tuple[list[np.ndarray], list[str]]:
    """Frames of a file (or of its bytes ``data``) as 2-D arrays (RGB and palettes converted)."""
    notes: list[str] = []
    if data is None and not path.is_file():
        raise ImageReadError(f"{path}: no such file")
    if (len(data) if data is not None else path.stat().st_size) == 0:
        raise ImageReadError(f"{path}: the file is empty (0 bytes)")
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        import tifffile

        try:
            with _tifffile_log() as log, tifffile.TiffFile(_source(path, data)) as tif:
                series = _tiff_series(tif, path, notes)
                if not series:
                    raise ImageReadError(f"{path}: not a readable TIFF (no image data)")
                _check_pixel_budget(path, sum(int(np.prod(s.shape, dtype=np.float64)) for s in series),
                                    series[0].shape)
                parts = []
                for s in series:
                    page = s.pages[0]
                    cmap = page.colormap if page.photometric == tifffile.PHOTOMETRIC.PALETTE else None
                    parts.append((s.asarray(), s.axes, cmap))
        except ImageReadError:
            raise
        except Exception as exc:  # tifffile raises many types on corrupt files
            raise ImageReadError(f"{path}: not a readable TIFF ({type(exc).__name__}: {' '.join(str(exc).split())})") from None
        notes += [f"tifffile: {m}" for m in log]
        frames: list[np.ndarray] = []
        for arr, axes, cmap in parts:
            frames += _tiff_frames(path, arr, axes, cmap, notes)
        return frames, notes
    if suffix in (".png", ".bmp", ".jpg", ".jpeg"):
        import cv2

        blob = path.read_bytes() if data is None else data
        grey = _pil_palette_or_budget(path, blob, notes)
        if grey is not None:
            return [grey], notes
        arr = cv2.imdecode(np.frombuffer(blob, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
        if arr is None:
            raise ImageReadError(f"{path}: not a readable {suffix[1:].upper()} image (corrupt or wrong extension)")
        if arr.ndim == 3:
            arr = arr[..., ::-1] if arr.shape[-1] == 3 else arr[..., [2, 1, 0, 3]]  # BGR(A) -> RGB(A)
            arr = _to_grey(np.ascontiguousarray(arr), notes)
        return [arr], notes
    raise ImageReadError(f"{path}: unsupported file type {suffix!r}; katimage reads {', '.join(IMAGE_SUFFIXES)}")


def _tiff_frames(path: Path, arr: np.ndarray, axes: str, cmap, notes: list[str]) -> list[np.ndarray]:
    """2-D frames of one TIFF series (z-stacks refused, RGB and palettes converted to grey)."""
    if "Z" in axes and arr.shape[axes.index("Z")] > 1:
        raise ImageReadError(
            f"{path}: a 3-D z-stack (axes {axes}, shape {arr.shape}); katimage sizes 2-D fields: "
            "save the focused plane or a projection as a 2-D image"
        )
    if axes.endswith("S") and arr.shape[-1] in (3, 4):  # samples (RGB) last
        arr = _to_grey(arr, notes)
        axes = axes[:-1]
    if cmap is not None and arr.dtype.kind in "ui":
        rgb = np.asarray(cmap).T  # TIFF colormaps are 16-bit; an 8-bit image's levels are their top byte
        rgb = np.rint(rgb / 257.0).astype(np.uint8) if arr.dtype == np.uint8 else rgb
        arr = _palette_to_grey(arr, rgb, notes)
    if arr.ndim == 2:
        return [arr]
    if arr.ndim == 3:
        return [arr[i] for i in range(arr.shape[0])]
    raise ImageReadError(f"{path}: a {arr.ndim}-D image (axes {axes}, shape {arr.shape}); expected 2-D frames")


def _pil_palette_or_budget(path: Path, blob: bytes, notes: list[str]) -> np.ndarray | None:
    """Check a PNG/BMP/JPEG's size from its header (pixel budget); decode a palette image with its palette.

    Returns the grey image of a palette file, None for the others (decoded by OpenCV).
    """
    import io

    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return None
    try:
        im = Image.open(io.BytesIO(blob))
    except Exception:  # not readable by Pillow: OpenCV decides (and says so)
        return None
    with im:
        w, h = im.size
        _check_pixel_budget(path, w * h * max(1, len(im.getbands())), (h, w))
        if im.mode not in ("P", "PA"):
            return None
        try:
            index = np.asarray(im.convert("P") if im.mode == "PA" else im)
            pal = np.asarray(im.getpalette() or [], dtype=np.uint8).reshape(-1, 3)
        except Exception as exc:
            raise ImageReadError(f"{path}: not a readable palette image ({type(exc).__name__}: {exc})") from None
    return _palette_to_grey(index, pal, notes)


def _calibration(path: Path, px_um: float | None, *, magnification_table=None,
                 data: bytes | None = None) -> tuple[float, str, list[str]]:
    """Pixel size [um/px], its source and notes: the override, else the file's (CalibrationError if none)."""
    if px_um is not None:
        return _checked_px_um(path, px_um, "override"), "override", []
    px, source, notes = read_calibration(path, magnification_table=magnification_table, data=data)
    if px is None:
        raise CalibrationError(
            f"{path}: no pixel size in the file. Give it with --px-um X (um per pixel) or "
            "[calibration] px_um = X in kat.toml, or save the image with ImageJ calibration "
            "(Image > Properties)"
        )
    return _checked_px_um(path, px, source), source, notes


def _frame(path: Path, i: int, frame: np.ndarray, notes: list[str]) -> np.ndarray:
    """One decoded frame as a 2-D grey array katimage sizes (bilevel and extreme floats normalised)."""
    if frame.ndim != 2 or min(frame.shape) < 1:
        raise ImageReadError(f"{path}: frame {i} has shape {frame.shape}; expected a 2-D image")
    return _float32_safe(_bilevel_to_grey(frame, notes), notes)


def read_micrographs(path: str | os.PathLike, px_um: float | None = None, *, data: bytes | None = None,
                     magnification_table: str | os.PathLike | None = None) -> list[Micrograph]:
    """Read an image file as calibrated 2-D micrographs (one per frame).

    Parameters
    ----------
    path : str or path-like
        TIFF (single or multi-page, 8/16-bit/float, ImageJ or OME calibration), PNG, BMP
        or JPEG.
    px_um : float, optional
        Pixel size [um/px] overriding the file's.
    data : bytes, optional
        The file's bytes, already read: decoded instead of reading ``path`` again (the
        batch cache hashes exactly the bytes it measures).
    magnification_table : path-like, optional
        CSV magnification -> pixel size (:func:`read_magnification_table`) for microscope
        files whose metadata carry a magnification but no pixel size.

    Returns
    -------
    list of Micrograph

    Raises
    ------
    ImageReadError
        Missing, empty, corrupt, unsupported or 3-D file.
    CalibrationError
        The file carries no pixel size and ``px_um`` is not given.
    """
    path = Path(path)
    frames, notes = _read_pixels(path, data)
    px, source, cal_notes = _calibration(path, px_um, magnification_table=magnification_table, data=data)
    notes += cal_notes
    out = []
    for i, frame in enumerate(frames):
        frame = _frame(path, i, frame, notes)
        out.append(Micrograph(frame, px, str(path), i, len(frames), source, list(notes)))
    return out


def _checked_px_um(path: Path, px_um, source: str) -> float:
    """The pixel size [um/px] if inside its physical range, else a CalibrationError naming its source."""
    from katimage._validate import in_physical_range

    name = "px_um" if source == "override" else f"pixel size from the {source} calibration"
    fix = ("give --px-um X or [calibration] px_um = X" if source != "override"
           else "give the pixel size in micrometres per pixel")
    return in_physical_range(f"{path}: {name}", px_um, "px_um", error=CalibrationError, fix=fix)


def display_name(name: str) -> str:
    """Text (a file name) as valid UTF-8: bytes that are not UTF-8 (surrogate escapes) shown as ``\\xff``."""
    try:
        name.encode("utf-8")
        return name
    except UnicodeEncodeError:
        return os.fsencode(name).decode("utf-8", "backslashreplace")


def check_measurable(mg: Micrograph, *, min_side_px: int = 1, what: str = "image") -> Micrograph:
    """Refuse a frame with NaN or inf pixels, or with a side shorter than ``min_side_px``.

    Raises :class:`~katimage.errors.ImageReadError` naming the file (and frame), the
    defect and the fix; returns ``mg`` otherwise.
    """
    h, w = mg.data.shape[:2]
    if min(h, w) < min_side_px:
        raise ImageReadError(f"{mg.path}: {mg.name} is {h} x {w} px; a {what} needs at least {min_side_px} px "
                             "on each side: give the full field, not a crop")
    if mg.data.dtype.kind == "f" and not np.all(np.isfinite(mg.data)):
        n = int(np.count_nonzero(~np.isfinite(mg.data)))
        raise ImageReadError(f"{mg.path}: {mg.name} has {n} NaN or inf pixel(s); replace them (e.g. by the "
                             "background level) before measuring")
    return mg


def _page_stack(path: Path):
    """(TiffFile, pages) when ``path`` is a TIFF of 2-D grey pages of one shape (frames), else None.

    Only grey pages qualify (plain or palette, no samples axis, one series): every other
    TIFF goes through :func:`read_micrographs`, which converts it. A palette page is
    converted as :func:`read_micrographs` converts it (:func:`_tiff_frames`).
    """
    import tifffile

    try:
        with _tifffile_log():
            tif = tifffile.TiffFile(path)
    except Exception:  # corrupt files: read_micrographs gives the error
        return None
    try:
        series = tif.series[0]
        pages = list(series.pages)
        ok = (len(tif.series) == 1 and len(series.shape) == 3 and series.axes[0] not in "ZS"
              and series.axes[1:] == "YX" and len(pages) == series.shape[0]
              and all(p is not None and p.shape == series.shape[1:] for p in pages))
    except Exception:
        ok = False
    if not ok:
        tif.close()
        return None
    return tif, pages


def _tiff_stack(path: Path):
    """:func:`_page_stack` of a TIFF file, None for any other path."""
    return _page_stack(path) if path.suffix.lower() in (".tif", ".tiff") and path.is_file() else None


def stack_frames(path: str | os.PathLike) -> int:
    """Frames of a multi-page TIFF stack that :func:`iter_micrographs` reads page by page.

    Parameters
    ----------
    path : str or os.PathLike
        An image file.

    Returns
    -------
    int
        The number of pages of a page-by-page stack, else 1 (any other file, read whole).
    """
    path = Path(path)
    stack = _tiff_stack(path)
    if stack is None:
        return 1
    tif, pages = stack
    tif.close()
    return len(pages)


def iter_micrographs(path: str | os.PathLike, px_um: float | None = None, *,
                     magnification_table: str | os.PathLike | None = None,
                     frames: range | None = None) -> Iterator[Micrograph]:
    """The micrographs of :func:`read_micrographs`, one frame at a time.

    A multi-page TIFF stack of 2-D grey pages is decoded page by page, so a 100-frame
    stack holds one frame in memory (the pixel budget applies per frame) and its first
    frame is ready after one page; any other file is read by :func:`read_micrographs`.
    ``frames`` (frame indices) keeps only those frames (of a page-by-page stack, the pages
    of the others are not decoded; any other file is read whole and filtered): several
    processes share the frames of one stack.

    Raises
    ------
    ImageReadError, CalibrationError
        As :func:`read_micrographs`; a page that cannot be decoded names its frame.
    """
    path = Path(path)
    stack = _tiff_stack(path)
    if stack is None:
        for mg in read_micrographs(path, px_um=px_um, magnification_table=magnification_table):
            if frames is None or mg.frame in frames:
                yield mg
        return
    import tifffile

    tif, pages = stack
    with tif:
        px, source, notes = _calibration(path, px_um, magnification_table=magnification_table)
        _check_pixel_budget(path, int(np.prod(pages[0].shape, dtype=np.float64)), pages[0].shape)
        for i, page in enumerate(pages):
            if frames is not None and i not in frames:
                continue
            try:
                with _tifffile_log() as log:
                    frame = page.asarray()
            except Exception as exc:  # tifffile raises many types on corrupt pages
                raise ImageReadError(f"{path}: frame {i} is not readable ({type(exc).__name__}: "
                                     f"{' '.join(str(exc).split())})") from None
            frame_notes = list(notes) + [f"tifffile: {m}" for m in log]
            key = getattr(page, "keyframe", None) or page  # a TiffFrame shares its key page's tags
            if key.photometric == tifffile.PHOTOMETRIC.PALETTE:  # as read_micrographs converts it
                frame = _tiff_frames(path, frame, "YX", key.colormap, frame_notes)[0]
            frame = _frame(path, i, frame, frame_notes)
            yield Micrograph(frame, px, str(path), i, len(pages), source, frame_notes)


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path``, moved onto ``path`` only when the block succeeds.

    An interrupted write (exception, SIGINT, SIGTERM) leaves no half-written ``path``.
    A write that fails (read-only folder, full disk, a folder named ``path``) raises
    :class:`~katimage.errors.OutputError` naming ``path``; the file it would have replaced
    is left as it was.
    """
    path = Path(path)
    tmp = _temp_beside(path)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are for everyone
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, KatimageError) and _is_write_failure(exc):
            raise _output_error(path, exc) from None
        raise


#: errno values of a write that cannot succeed where it was asked (not a bug)
_WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EISDIR, errno.ENOTDIR,
                 errno.EEXIST, errno.ENOENT, errno.EFBIG, errno.EIO, errno.ENAMETOOLONG, errno.EINVAL, errno.ENXIO}


def _is_write_failure(exc: OSError) -> bool:
    return exc.errno in _WRITE_ERRNOS


def _output_error(path: Path, exc: OSError) -> OutputError:
    why = exc.strerror or type(exc).__name__
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        fix = "free disk space or write elsewhere"
    elif exc.errno == errno.EISDIR:
        fix = "it is a folder: give a file name"
    else:
        fix = "choose a folder you can write to"
    return OutputError(f"{path}: cannot write ({why}); {fix}")


def check_writable(path: str | os.PathLike) -> Path:
    """Fail early, before any work, when the file ``path`` cannot be written.

    Creates the parent folder and a temporary file beside ``path`` (removed again);
    raises :class:`~katimage.errors.OutputError` naming the path otherwise.
    """
    path = Path(path)
    tmp = _temp_beside(path)
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    return path


def _temp_beside(path: Path) -> Path:
    """An empty hidden ``.NAME.*.part`` file beside ``path`` (parent created); OutputError naming ``path``."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "is a folder", str(path))
        if path.exists() and not path.is_file():  # a device, pipe or socket: never replaced by a file
            raise OSError(errno.EINVAL, "not a regular file (a device, pipe or socket)", str(path))
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
        os.close(fd)
    except OSError as exc:
        raise _output_error(path, exc) from None
    return Path(tmp)


def sweep_partial_files(folder: str | os.PathLike) -> int:
    """Delete the ``.NAME.*.part`` files an interrupted :func:`atomic_path` left in ``folder`` (recursively).

    Returns the number of files removed. Only names of that exact pattern are touched.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return 0
    n = 0
    for p in folder.rglob(".*.part"):
        if p.is_file() and not p.is_symlink():
            with contextlib.suppress(OSError):
                p.unlink()
                n += 1
    return n


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **open_kwargs) -> Iterator:
    """Open ``path`` for writing through :func:`atomic_path` (text mode by default)."""
    with atomic_path(path) as tmp:
        with open(tmp, mode, **open_kwargs) as fh:
            yield fh


def write_tiff(path: str | os.PathLike, image: np.ndarray, px_um: float, *, metadata: dict | None = None) -> None:
    """Write a 2-D image (or a stack of 2-D frames) as an ImageJ-calibrated TIFF, atomically.

    ImageJ (Image > Properties) and :func:`read_micrographs` read the pixel size back:
    ``XResolution = 1 / px_um`` pixels per micron, ``unit=um`` in the ImageJ description.

    Parameters
    ----------
    path : path-like
    image : (M, N) or (F, M, N) ndarray
        uint8, uint16 or float32 data.
    px_um : float
        Pixel size [um/px].
    metadata : dict, optional
        Extra ImageJ metadata (strings and numbers).
    """
    import tifffile

    if not (np.isfinite(px_um) and px_um > 0):
        raise CalibrationError(f"{path}: px_um = {px_um!r} must be a finite number > 0")
    image = np.asarray(image)
    if image.dtype.kind == "f" and not np.all(np.isfinite(image)):
        raise InputError(f"{path}: the image has NaN or inf pixels; an output file never stores them")
    if image.dtype == np.float64:
        image = image.astype(np.float32)
    meta = {"unit": "um"}
    if image.ndim == 3:
        meta["axes"] = "TYX"  # frames, not a z-stack
    meta.update(metadata or {})
    res = 1.0 / float(px_um)
    with atomic_path(path) as tmp:
        tifffile.imwrite(tmp, image, imagej=True, resolution=(res, res), metadata=meta)
