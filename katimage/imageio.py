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
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from katimage.errors import CalibrationError, ImageReadError, InputError

__all__ = [
    "IMAGE_SUFFIXES",
    "MicroscopeCalibration",
    "Micrograph",
    "atomic_path",
    "atomic_write",
    "microscope_calibration",
    "read_calibration",
    "read_magnification_table",
    "read_micrographs",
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


def read_calibration(path: str | os.PathLike, *, magnification_table: str | os.PathLike | None = None
                     ) -> tuple[float | None, str, list[str]]:
    """The pixel size a file carries.

    Parameters
    ----------
    path : str or path-like
        Image file. Only TIFF files carry calibration katimage reads.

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
        with tifffile.TiffFile(path) as tif:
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


def _read_pixels(path: Path) -> tuple[list[np.ndarray], list[str]]:
    """Frames of a file as 2-D arrays (RGB converted)."""
    notes: list[str] = []
    if not path.is_file():
        raise ImageReadError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise ImageReadError(f"{path}: the file is empty (0 bytes)")
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        import tifffile

        try:
            with tifffile.TiffFile(path) as tif:
                series = tif.series[0]
                arr = series.asarray()
                axes = series.axes
        except Exception as exc:  # tifffile raises many types on corrupt files
            raise ImageReadError(f"{path}: not a readable TIFF ({type(exc).__name__}: {exc})") from None
        if "Z" in axes and arr.shape[axes.index("Z")] > 1:
            raise ImageReadError(
                f"{path}: a 3-D z-stack (axes {axes}, shape {arr.shape}); katimage sizes 2-D fields: "
                "save the focused plane or a projection as a 2-D image"
            )
        if axes.endswith("S") and arr.shape[-1] in (3, 4):  # samples (RGB) last
            arr = _to_grey(arr, notes)
            axes = axes[:-1]
        if arr.ndim == 2:
            return [arr], notes
        if arr.ndim == 3:
            return [arr[i] for i in range(arr.shape[0])], notes
        raise ImageReadError(f"{path}: a {arr.ndim}-D image (axes {axes}, shape {arr.shape}); expected 2-D frames")
    if suffix in (".png", ".bmp", ".jpg", ".jpeg"):
        import cv2

        arr = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if arr is None:
            raise ImageReadError(f"{path}: not a readable {suffix[1:].upper()} image (corrupt or wrong extension)")
        if arr.ndim == 3:
            arr = arr[..., ::-1] if arr.shape[-1] == 3 else arr[..., [2, 1, 0, 3]]  # BGR(A) -> RGB(A)
            arr = _to_grey(np.ascontiguousarray(arr), notes)
        return [arr], notes
    raise ImageReadError(f"{path}: unsupported file type {suffix!r}; katimage reads {', '.join(IMAGE_SUFFIXES)}")


def read_micrographs(path: str | os.PathLike, px_um: float | None = None, *,
                     magnification_table: str | os.PathLike | None = None) -> list[Micrograph]:
    """Read an image file as calibrated 2-D micrographs (one per frame).

    Parameters
    ----------
    path : str or path-like
        TIFF (single or multi-page, 8/16-bit/float, ImageJ or OME calibration), PNG, BMP
        or JPEG.
    px_um : float, optional
        Pixel size [um/px] overriding the file's.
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
    frames, notes = _read_pixels(path)
    if px_um is not None:
        if not (np.isfinite(px_um) and px_um > 0):
            raise CalibrationError(f"{path}: px_um = {px_um!r} must be a finite number > 0")
        px, source = float(px_um), "override"
    else:
        px, source, cal_notes = read_calibration(path, magnification_table=magnification_table)
        notes += cal_notes
        if px is None:
            raise CalibrationError(
                f"{path}: no pixel size in the file. Give it with --px-um X (um per pixel) or "
                "[calibration] px_um = X in kat.toml, or save the image with ImageJ calibration "
                "(Image > Properties)"
            )
    out = []
    for i, frame in enumerate(frames):
        if frame.ndim != 2 or min(frame.shape) < 1:
            raise ImageReadError(f"{path}: frame {i} has shape {frame.shape}; expected a 2-D image")
        out.append(Micrograph(frame, px, str(path), i, len(frames), source, list(notes)))
    return out


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path beside ``path``, moved onto ``path`` only when the block succeeds.

    An interrupted write (exception, SIGINT, SIGTERM) leaves no half-written ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are for everyone
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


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
