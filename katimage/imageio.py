"""Reading micrographs with their pixel size, and writing calibrated TIFFs.

Calibration sources, in order of precedence:

1. an explicit override (``px_um=`` argument: CLI ``--px-um`` or ``kat.toml``),
2. OME-TIFF ``PhysicalSizeX`` / ``PhysicalSizeXUnit``,
3. ImageJ TIFF: ``XResolution`` (pixels per unit) with ``unit=`` in the ImageJ
   description (micron, um, nm, mm, cm, inch),
4. plain TIFF ``XResolution`` with ``ResolutionUnit`` centimetre or inch; 72 and 96 dpi
   are the defaults of many programs, not a measurement, and are ignored with a warning.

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
    "Micrograph",
    "atomic_path",
    "atomic_write",
    "iter_micrographs",
    "read_calibration",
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
_DEFAULT_DPI = (72.0, 96.0)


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


def read_calibration(path: str | os.PathLike) -> tuple[float | None, str, list[str]]:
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
        "OME", "ImageJ", "TIFF resolution" or "" when none.
    warnings : list of str
    """
    path = Path(path)
    notes: list[str] = []
    if path.suffix.lower() not in (".tif", ".tiff"):
        return None, "", notes
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            page = tif.pages[0]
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
            if xres and xres > 0 and runit in (2, 3):
                if runit == 2 and any(abs(xres - d) < 1e-6 for d in _DEFAULT_DPI):
                    notes.append(f"resolution {xres:g} dpi looks like a software default, not a calibration; ignored")
                    return None, "", notes
                return (25400.0 if runit == 2 else 1e4) / xres, "TIFF resolution", notes
    except (tifffile.TiffFileError, OSError, ValueError, KeyError, IndexError) as exc:
        raise ImageReadError(f"{path}: cannot read TIFF tags ({exc})") from None
    return None, "", notes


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


def _calibration(path: Path, px_um: float | None) -> tuple[float, str, list[str]]:
    """Pixel size [um/px], its source and notes: the override, else the file's (CalibrationError if none)."""
    if px_um is not None:
        if not (np.isfinite(px_um) and px_um > 0):
            raise CalibrationError(f"{path}: px_um = {px_um!r} must be a finite number > 0")
        return float(px_um), "override", []
    px, source, notes = read_calibration(path)
    if px is None:
        raise CalibrationError(
            f"{path}: no pixel size in the file. Give it with --px-um X (um per pixel) or "
            "[calibration] px_um = X in kat.toml, or save the image with ImageJ calibration "
            "(Image > Properties)"
        )
    return px, source, notes


def read_micrographs(path: str | os.PathLike, px_um: float | None = None) -> list[Micrograph]:
    """Read an image file as calibrated 2-D micrographs (one per frame).

    Parameters
    ----------
    path : str or path-like
        TIFF (single or multi-page, 8/16-bit/float, ImageJ or OME calibration), PNG, BMP
        or JPEG.
    px_um : float, optional
        Pixel size [um/px] overriding the file's.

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
    px, source, cal_notes = _calibration(path, px_um)
    notes += cal_notes
    out = []
    for i, frame in enumerate(frames):
        if frame.ndim != 2 or min(frame.shape) < 1:
            raise ImageReadError(f"{path}: frame {i} has shape {frame.shape}; expected a 2-D image")
        out.append(Micrograph(frame, px, str(path), i, len(frames), source, list(notes)))
    return out


def _page_stack(path: Path):
    """(TiffFile, pages) when ``path`` is a TIFF of 2-D grey pages of one shape (frames), else None."""
    import tifffile

    try:
        tif = tifffile.TiffFile(path)
    except Exception:  # corrupt files: read_micrographs gives the error
        return None
    try:
        series = tif.series[0]
        pages = list(series.pages)
        ok = (len(series.shape) == 3 and series.axes[0] not in "ZS" and series.axes[1:] == "YX"
              and len(pages) == series.shape[0] and all(p is not None and p.shape == series.shape[1:] for p in pages))
    except Exception:
        ok = False
    if not ok:
        tif.close()
        return None
    return tif, pages


def iter_micrographs(path: str | os.PathLike, px_um: float | None = None) -> Iterator[Micrograph]:
    """The micrographs of :func:`read_micrographs`, one frame at a time.

    A multi-page TIFF stack of 2-D grey pages is decoded page by page, so a 100-frame
    stack holds one frame in memory and its first frame is ready after one page; any
    other file is read by :func:`read_micrographs`.

    Raises
    ------
    ImageReadError, CalibrationError
        As :func:`read_micrographs`; a page that cannot be decoded names its frame.
    """
    path = Path(path)
    stack = _page_stack(path) if path.suffix.lower() in (".tif", ".tiff") and path.is_file() else None
    if stack is None:
        yield from read_micrographs(path, px_um=px_um)
        return
    tif, pages = stack
    with tif:
        px, source, notes = _calibration(path, px_um)
        for i, page in enumerate(pages):
            try:
                frame = page.asarray()
            except Exception as exc:  # tifffile raises many types on corrupt pages
                raise ImageReadError(f"{path}: frame {i} is not readable ({type(exc).__name__}: {exc})") from None
            yield Micrograph(frame, px, str(path), i, len(pages), source, list(notes))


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
