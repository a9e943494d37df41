"""The experiment folder: ``kat.toml`` parsed and validated, image files discovered.

A Kinetic Adhesion Test folder holds one ``kat.toml`` and image folders::

    experiment/
        kat.toml
        before/   field_00.tif ...
        after/    field_00.tif ...     (one folder per impact, as kat.toml names them)
        ricm/     contact_00.tif ...   (optional)

``kat.toml`` (every key checked; an unknown key is a :class:`ConfigError` naming it and
the valid ones)::

    title = "316L on UPVC, 1.4 m/s"          # optional
    [particle]
    material = "316L"                         # or rho_kg_m3 = ..., E_Pa = ..., nu = ...
    [substrate]
    material = "UPVC"
    [calibration]                             # optional when the images carry their pixel size
    px_um = 1.05                              # every image (wins over the files' own)
    u_px_rel = 0.007                          # optional: relative standard uncertainty of the pixel size
    [calibration.files]                       # optional, per file (wins over px_um)
    "before/field_07.png" = 0.93
    # magnification_table = "mag.csv"         # SEM/TEM files with a magnification but no pixel size
    # [roi]                                   # optional: the measured region of every image
    # rect = [0, 0, 420, 712]                 # y0, x0, y1, x1 [px] (or mask = "mask.png")
    # detect_data_bar = true                  # leave a burnt-in SEM data bar out (default)
    [before]
    images = "before"
    [[impact]]
    name = "A"
    velocity_m_s = 1.40                       # or drop_height_m = 0.1
    sigma_velocity_m_s = 0.02                 # optional (or sigma_drop_height_m)
    images = "after"
    reference = "before"                      # optional: the set this impact is compared to
    [pipeline]                                # optional: file = "pipeline.toml" or inline
    shared_threshold = true                   # optional: one level learned on the before fields
    [[pipeline.stages]]
    use = "gaussian"
    sigma_px = 1.0
    [dc]                                      # optional
    estimator = "removal_50"                  # + its parameters here, or {use = "removal_50", ...}
    compare = ["largest_attached"]            # optional: reported beside it (default: the other built-ins)
    match = true                              # optional: after fields = before fields, match particles
    [ricm]                                    # optional
    images = "ricm"                           # + the optics of katimage.ricm

Image folders and ``[pipeline] file`` are relative to the folder of ``kat.toml``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from katimage.errors import ConfigError, KatimageError

__all__ = [
    "CONFIG_NAME",
    "Experiment",
    "ImageSet",
    "Impact",
    "RicmConfig",
    "discover_images",
    "load_experiment",
    "template",
]

CONFIG_NAME = "kat.toml"

_TOP_KEYS = ("title", "particle", "substrate", "calibration", "before", "impact", "pipeline", "dc", "ricm", "roi")
_IMPACT_KEYS = ("name", "velocity_m_s", "drop_height_m", "sigma_velocity_m_s", "sigma_drop_height_m", "images", "reference")
_CAL_KEYS = ("px_um", "files", "u_px_rel", "magnification_table")
_ROI_KEYS = ("rect", "mask", "detect_data_bar")
_SET_KEYS = ("images",)
_PIPE_KEYS = ("file", "stages", "shared_threshold")
#: [dc] keys of the detector (katimage.dc.detect); other keys are the estimator's parameters
_DETECT_KEYS = ("match", "match_tol_um", "confidence", "min_above", "alpha", "min_retention", "false_share")
_DC_KEYS = ("estimator", "compare", *_DETECT_KEYS)


@dataclass(frozen=True)
class ImageSet:
    """One named set of image files (``before`` or an impact).

    Attributes
    ----------
    name : str
        "before" or the impact's name.
    folder : Path
        Absolute folder.
    files : tuple of Path
        Image files found there, sorted by name.
    ignored : tuple of str
        Files of that folder that are not images (by suffix), for the report.
    skipped : tuple of str
        Entries named like images that are not readable files (a folder ``x.tif``, a
        broken or looping symbolic link), each as ``"name: why"``, for the report.
    """

    name: str
    folder: Path
    files: tuple[Path, ...]
    ignored: tuple[str, ...] = ()
    skipped: tuple[str, ...] = ()


@dataclass(frozen=True)
class Impact:
    """One impact: velocity (with its standard uncertainty) and its images."""

    name: str
    velocity_m_s: float
    sigma_velocity_m_s: float
    images: ImageSet
    reference: str = "before"
    drop_height_m: float | None = None


@dataclass(frozen=True)
class RicmConfig:
    """The optional RICM contact images and their optics (passed to :mod:`katimage.ricm`)."""

    images: ImageSet
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Experiment:
    """A validated ``kat.toml`` with its discovered images.

    Attributes
    ----------
    folder : Path
        The experiment folder (image folders are relative to it).
    config_path : Path
    title : str
    pair : katimage.physics.ContactPair
        Particle and substrate materials.
    px_um : float or None
        Calibration override [um/px]; None when the files carry their pixel size.
    px_um_files : dict of Path to float
        Per-file overrides [um/px] (absolute paths), winning over ``px_um``.
    before : ImageSet
    impacts : tuple of Impact
    pipeline : dict or None
        The pipeline table (``{"stages": [...]}``), None for the default pipeline.
    dc : dict
        ``{"estimator": name or None, "params": {...}, "compare": [...], "detect": {...}}``
        (``detect``: keyword arguments of :func:`katimage.dc.detect`).
    ricm : RicmConfig or None
    u_px_rel : float or None
        Relative standard uncertainty of the pixel size (``[calibration] u_px_rel``), for
        the uncertainty budget of Gamma; None when not declared.
    magnification_table : Path or None
        ``[calibration] magnification_table``: magnification -> pixel size CSV for
        microscope files (:func:`katimage.imageio.read_magnification_table`).
    roi : tuple, str or None
        ``[roi] rect = [y0, x0, y1, x1]`` [px] or ``[roi] mask = "mask.png"`` (absolute
        path): the measured region of every image (:mod:`katimage.segment.roi`).
    detect_data_bar : bool
        ``[roi] detect_data_bar`` (default true): leave a burnt-in data bar out.
    shared_threshold : bool
        ``[pipeline] shared_threshold`` (default true): the threshold level is learned on
        the before fields and applied to every field (:mod:`katimage.batch.shared`).
    """

    folder: Path
    config_path: Path
    title: str
    pair: Any
    px_um: float | None
    px_um_files: dict[Path, float]
    before: ImageSet
    impacts: tuple[Impact, ...]
    pipeline: dict[str, Any] | None
    dc: dict[str, Any]
    ricm: RicmConfig | None
    u_px_rel: float | None = None
    magnification_table: Path | None = None
    roi: Any = None
    detect_data_bar: bool = True
    shared_threshold: bool = True

    @property
    def image_sets(self) -> tuple[ImageSet, ...]:
        """``before`` then every impact's set, in the kat.toml order."""
        return (self.before, *(imp.images for imp in self.impacts))

    def px_um_for(self, path: Path) -> float | None:
        """The calibration override of one image file [um/px] (None: read the file's)."""
        return self.px_um_files.get(Path(path), self.px_um)

    def effective_config(self, *, pipeline: Mapping[str, Any] | None = None, dc: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The configuration actually run, as a TOML-ready dict (provenance).

        Parameters
        ----------
        pipeline : mapping, optional
            The resolved pipeline (default pipeline included) to record instead of the
            kat.toml one.
        dc : mapping, optional
            The resolved estimator table to record.
        """
        rel = lambda s: os.path.relpath(s.folder, self.folder).replace(os.sep, "/")  # noqa: E731
        out: dict[str, Any] = {"title": self.title} if self.title else {}
        out["particle"] = self.pair.particle.to_dict(uncertainty=True)
        out["substrate"] = self.pair.substrate.to_dict(uncertainty=True)
        cal: dict[str, Any] = {} if self.px_um is None else {"px_um": self.px_um}
        if self.u_px_rel is not None:
            cal["u_px_rel"] = self.u_px_rel
        if self.px_um_files:
            cal["files"] = {os.path.relpath(p, self.folder).replace(os.sep, "/"): v for p, v in sorted(self.px_um_files.items())}
        if self.magnification_table is not None:
            cal["magnification_table"] = os.path.relpath(self.magnification_table, self.folder).replace(os.sep, "/")
        if cal:
            out["calibration"] = cal
        roi: dict[str, Any] = {}
        if isinstance(self.roi, tuple):
            roi["rect"] = list(self.roi)
        elif self.roi is not None:
            roi["mask"] = os.path.relpath(self.roi, self.folder).replace(os.sep, "/")
        if not self.detect_data_bar:
            roi["detect_data_bar"] = False
        if roi:
            out["roi"] = roi
        out["before"] = {"images": rel(self.before)}
        out["impact"] = []
        for imp in self.impacts:
            t: dict[str, Any] = {"name": imp.name}
            if imp.drop_height_m is None:
                t.update(velocity_m_s=imp.velocity_m_s, sigma_velocity_m_s=imp.sigma_velocity_m_s)
            else:  # re-loadable: the drop height, as given (the report has the velocity)
                t.update(drop_height_m=imp.drop_height_m,
                         sigma_drop_height_m=2.0 * imp.drop_height_m * imp.sigma_velocity_m_s / imp.velocity_m_s)
            t.update(images=rel(imp.images), reference=imp.reference)
            out["impact"].append(t)
        pipe = pipeline if pipeline is not None else self.pipeline
        if pipe is not None:
            out["pipeline"] = dict(pipe)
        if not self.shared_threshold:
            out.setdefault("pipeline", {})["shared_threshold"] = False
        out["dc"] = dict(dc) if dc is not None else _dc_table(self.dc)
        if self.ricm is not None:
            out["ricm"] = {"images": rel(self.ricm.images), **self.ricm.options}
        return out


def _dc_table(dc: Mapping[str, Any]) -> dict[str, Any]:
    t: dict[str, Any] = {}
    if dc.get("estimator"):
        t["estimator"] = dc["estimator"]
    t.update(dc.get("params", {}))
    t.update(dc.get("detect", {}))
    if dc.get("compare"):
        t["compare"] = list(dc["compare"])
    return t


def _check_keys(table: Any, allowed: tuple[str, ...], where: str, *, extra_ok: bool = False) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table, got {type(table).__name__} {table!r}")
    unknown = sorted(set(table) - set(allowed))
    if unknown and not extra_ok:
        raise ConfigError(f"{where} has unknown key(s) {', '.join(map(repr, unknown))}; valid keys are {', '.join(allowed)}")
    return table


def _number(value: Any, where: str, *, positive: bool = True, allow_zero: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where} = {value!r}: expected a finite number")
    if positive and (value < 0 or (value == 0 and not allow_zero)):
        raise ConfigError(f"{where} = {value!r} must be {'>= 0' if allow_zero else '> 0'}")
    return float(value)


def _physical(value: Any, where: str, quantity: str) -> float:
    """A finite number inside the physical range of ``quantity`` (katimage._validate.PHYSICAL_RANGES)."""
    from katimage._validate import in_physical_range

    return in_physical_range(where, _number(value, where), quantity)


#: [dc] detector keys: (low, high, low open, high open, whole number) of their valid range
_DETECT_RANGES = {
    "confidence": (0.0, 1.0, True, True, False),
    "alpha": (0.0, 1.0, True, True, False),
    "min_retention": (0.0, 1.0, False, True, False),
    "false_share": (0.0, 1.0, False, True, False),
    "min_above": (1, None, False, False, True),
}


def _detect_value(key: str, value: Any, where: str):
    """One [dc] detector value, checked against its range (ConfigError naming key and range)."""
    if key == "match_tol_um":
        return _physical(value, f"{where} {key}", "d_um")
    lo, hi, lo_open, hi_open, whole = _DETECT_RANGES[key]
    v = _number(value, f"{where} {key}", positive=False)
    bad = (v <= lo if lo_open else v < lo) or (hi is not None and (v >= hi if hi_open else v > hi))
    if bad or (whole and not float(v).is_integer()):
        rng = (f"{'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}" if hi is not None
               else f">= {lo}")
        raise ConfigError(f"{where} {key} = {value!r} must be {'a whole number ' if whole else ''}"
                          f"{'in ' if hi is not None else ''}{rng}")
    return int(v) if whole else value


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{where} = {value!r}: expected a non-empty string")
    return value.strip()


def discover_images(folder: Path, *, name: str, where: str) -> ImageSet:
    """The image files of a folder (TIFF, PNG, BMP, JPEG by suffix; hidden files skipped).

    Parameters
    ----------
    folder : Path
    name : str
        Name of the set ("before" or the impact's).
    where : str
        The kat.toml key that named the folder, for error messages.

    Raises
    ------
    ConfigError
        The folder does not exist or holds no image file.
    """
    from katimage.imageio import IMAGE_SUFFIXES

    if not folder.is_dir():
        raise ConfigError(f"{where}: image folder {folder} does not exist; create it or fix the path in kat.toml")
    files, ignored, skipped = [], [], []
    for p in sorted(folder.iterdir(), key=lambda p: p.name):
        if p.name.startswith("."):
            continue
        if not p.is_file():
            why = _not_a_file(p, p.suffix.lower() in IMAGE_SUFFIXES)
            if why:
                skipped.append(f"{p.name}: {why}")
            continue
        (files if p.suffix.lower() in IMAGE_SUFFIXES else ignored).append(p)
    if not files:
        raise ConfigError(
            f"{where}: no image in {folder} (katimage reads {', '.join(IMAGE_SUFFIXES)}"
            + (f"; found only {', '.join(p.name for p in ignored[:5])}" if ignored else "") + ")"
        )
    return ImageSet(name, folder.resolve(), tuple(p.resolve() for p in files), tuple(p.name for p in ignored),
                    tuple(skipped))


def _not_a_file(p: Path, image_name: bool) -> str | None:
    """Why an entry that is not a regular file is skipped (None: a plain sub-folder, not worth a note)."""
    if p.is_symlink():
        try:
            p.stat()
        except OSError as exc:
            return f"a symbolic link that cannot be followed ({exc.strerror or exc}); skipped"
    if p.is_dir():
        return "a folder named like an image, not an image file; skipped" if image_name else None
    return "not a regular file; skipped" if image_name else None


def _velocity(t: dict[str, Any], where: str) -> tuple[float, float, float | None]:
    from katimage.physics import velocity_from_drop_height

    has_v, has_h = "velocity_m_s" in t, "drop_height_m" in t
    if has_v == has_h:
        raise ConfigError(f"{where} needs exactly one of velocity_m_s (impact velocity [m/s]) or drop_height_m (drop from rest [m])")
    if has_v:
        if "sigma_drop_height_m" in t:
            raise ConfigError(f"{where}: sigma_drop_height_m needs drop_height_m; with velocity_m_s use sigma_velocity_m_s")
        v = _physical(t["velocity_m_s"], f"{where} velocity_m_s", "v_m_s")
        s = _number(t.get("sigma_velocity_m_s", 0.0), f"{where} sigma_velocity_m_s", allow_zero=True)
        _sigma_v(s, f"{where} sigma_velocity_m_s")
        return v, s, None
    if "sigma_velocity_m_s" in t:
        raise ConfigError(f"{where}: with drop_height_m give its uncertainty as sigma_drop_height_m")
    h = _number(t["drop_height_m"], f"{where} drop_height_m")
    sh = _number(t.get("sigma_drop_height_m", 0.0), f"{where} sigma_drop_height_m", allow_zero=True)
    v = _physical(float(velocity_from_drop_height(h)), f"{where} drop_height_m = {h!r} gives velocity_m_s", "v_m_s")
    sv = v * sh / (2.0 * h)  # v = sqrt(2 g h): sigma_v / v = sigma_h / (2 h)
    _sigma_v(sv, f"{where} sigma_drop_height_m = {sh!r} gives sigma_velocity_m_s")
    return v, sv, h


def _sigma_v(value: float, where: str) -> None:
    """An uncertainty of the velocity: at most the largest velocity of the physical range."""
    from katimage._validate import PHYSICAL_RANGES

    v_max = PHYSICAL_RANGES["v_m_s"][1]
    if value > v_max:
        raise ConfigError(f"{where} = {value!r} m/s must be <= {v_max:g} m/s (the physical range of the velocity)")  # v = sqrt(2 g h): sigma_v / v = sigma_h / (2 h)


def _pipeline(table: Any, base: Path, where: str) -> dict[str, Any] | None:
    if table is None:
        return None
    from katimage.tomlio import load_toml

    t = {k: v for k, v in _check_keys(table, _PIPE_KEYS, where).items() if k != "shared_threshold"}
    if not t:  # only the switch: the default pipeline
        return None
    if ("file" in t) == ("stages" in t):
        raise ConfigError(f"{where} needs either file = \"pipeline.toml\" or [[pipeline.stages]] tables, not {'both' if t else 'neither'}")
    if "file" in t:
        path = (base / _string(t["file"], f"{where} file")).resolve()
        data = load_toml(path)
        if "stages" not in data:
            raise ConfigError(f"{path}: a pipeline file needs [[stages]] tables (keys found: {', '.join(data) or 'none'})")
        return {k: v for k, v in data.items()}
    stages = t["stages"]
    if not isinstance(stages, list) or not all(isinstance(s, dict) for s in stages):
        raise ConfigError(f"{where} stages must be [[pipeline.stages]] tables")
    return {"stages": stages}


def _dc(table: Any, where: str) -> dict[str, Any]:
    if table is None:
        return {"estimator": None, "params": {}, "compare": [], "detect": {}}
    t = dict(_check_keys(table, _DC_KEYS, where, extra_ok=True))
    est = t.pop("estimator", None)
    if isinstance(est, dict):  # estimator = {use = "NAME", param = ...}
        if t.keys() - {"compare", *_DETECT_KEYS}:
            raise ConfigError(f"{where}: give the estimator's parameters either inside estimator = {{use = ...}} or beside it, not both")
        est = dict(est)
        if "use" not in est:
            raise ConfigError(f"{where} estimator = {{...}} needs use = \"NAME\"")
        t.update({k: v for k, v in est.items() if k != "use"})
        est = est["use"]
    if est is not None:
        est = _string(est, f"{where} estimator")
    compare = t.pop("compare", [])
    if isinstance(compare, str):
        compare = [compare]
    if not isinstance(compare, list) or not all(isinstance(c, str) for c in compare):
        raise ConfigError(f"{where} compare = {compare!r}: expected a list of estimator names")
    detect = {k: t.pop(k) for k in _DETECT_KEYS if k in t}
    if "match" in detect and not isinstance(detect["match"], bool):
        raise ConfigError(f"{where} match = {detect['match']!r}: expected true (the after fields are the before fields) or false")
    for k, v in detect.items():
        if k != "match":
            detect[k] = _detect_value(k, v, where)
    if t and est is None:
        raise ConfigError(f"{where}: parameters {', '.join(sorted(t))} need estimator = \"NAME\"")
    return {"estimator": est, "params": t, "compare": compare, "detect": detect}


def load_experiment(folder: str | os.PathLike, config: str | os.PathLike | None = None) -> Experiment:
    """Read and validate an experiment folder.

    Parameters
    ----------
    folder : path-like
        The experiment folder.
    config : path-like, optional
        A kat.toml elsewhere (default ``FOLDER/kat.toml``). Image folders are relative
        to ``folder``; ``[pipeline] file`` is relative to the config file.

    Returns
    -------
    Experiment

    Raises
    ------
    ConfigError
        Missing folder or kat.toml (the message holds a ready-to-edit template),
        unknown key, invalid value, missing image folder.
    """
    from katimage.physics import ContactPair, material_from_table
    from katimage.tomlio import load_toml

    folder = Path(folder)
    if not folder.is_dir():
        raise ConfigError(f"{folder}: not a folder; 'katimage FOLDER' runs the experiment folder that holds kat.toml")
    folder = folder.resolve()
    cfg_path = Path(config).resolve() if config is not None else folder / CONFIG_NAME
    if not cfg_path.is_file():
        raise ConfigError(
            f"{cfg_path}: no such file. An experiment folder needs a kat.toml; save this template "
            f"there and edit it (or pass --config FILE):\n\n{template(folder)}"
        )
    raw = load_toml(cfg_path)
    where = cfg_path.name
    _check_keys(raw, _TOP_KEYS, where)
    for key in ("particle", "substrate", "before", "impact"):
        if key not in raw:
            raise ConfigError(f"{where}: missing [{key if key != 'impact' else '[impact]'}] section; see the template with 'katimage run --template'")
    mats = []
    for role in ("particle", "substrate"):
        t = raw[role]
        if not isinstance(t, (dict, str)):
            raise ConfigError(f"{where} [{role}] must be a table (material = NAME or rho_kg_m3, E_Pa, nu)")
        try:
            mats.append(material_from_table(t, where=f"{where} {role}"))
        except KatimageError as exc:
            raise ConfigError(f"{where} [{role}]: {exc}") from None
    pair = ContactPair(*mats)

    px_um, px_files, u_px_rel, mag_table = None, {}, None, None
    if "calibration" in raw:
        w = f"{where} [calibration]"
        cal = _check_keys(raw["calibration"], _CAL_KEYS, w)
        if "px_um" in cal:
            px_um = _physical(cal["px_um"], f"{w} px_um", "px_um")
        if "u_px_rel" in cal:
            u_px_rel = _number(cal["u_px_rel"], f"{w} u_px_rel", allow_zero=True)
            if u_px_rel >= 0.5:
                raise ConfigError(f"{w} u_px_rel = {u_px_rel!r}: a relative uncertainty (0.007 for 0.7 %), below 0.5")
        for rel, value in _check_keys(cal.get("files", {}), tuple(cal.get("files", {})), f"{w} files").items():
            path = (folder / rel).resolve()
            if not path.is_file():
                raise ConfigError(f"{w} files: {rel!r} is not a file in {folder}; keys are paths relative to the experiment folder")
            px_files[path] = _physical(value, f"{w} files {rel!r}", "px_um")
        if "magnification_table" in cal:
            mag_table = (cfg_path.parent / _string(cal["magnification_table"], f"{w} magnification_table")).resolve()
            from katimage.imageio import read_magnification_table

            try:
                read_magnification_table(mag_table)  # validated before anything is measured
            except KatimageError as exc:
                raise ConfigError(f"{w} magnification_table: {exc}") from None
    roi, detect_bar = None, True
    if "roi" in raw:
        w = f"{where} [roi]"
        r = _check_keys(raw["roi"], _ROI_KEYS, w)
        if "rect" in r and "mask" in r:
            raise ConfigError(f"{w}: give rect = [y0, x0, y1, x1] or mask = \"FILE\", not both")
        from katimage.segment.roi import parse_roi

        if "rect" in r:
            roi = parse_roi(r["rect"] if not isinstance(r["rect"], str) else r["rect"], where=f"{w} rect")
            if isinstance(roi, str):
                raise ConfigError(f"{w} rect = {r['rect']!r}: give [y0, x0, y1, x1] in pixels")
        if "mask" in r:
            roi = (cfg_path.parent / _string(r["mask"], f"{w} mask")).resolve()
            if not roi.is_file():
                raise ConfigError(f"{w} mask = {r['mask']!r}: no such file (paths are relative to {cfg_path.name})")
            roi = str(roi)
        if "detect_data_bar" in r:
            if not isinstance(r["detect_data_bar"], bool):
                raise ConfigError(f"{w} detect_data_bar = {r['detect_data_bar']!r}: expected true or false")
            detect_bar = r["detect_data_bar"]

    b = _check_keys(raw["before"], _SET_KEYS, f"{where} [before]")
    if "images" not in b:
        raise ConfigError(f"{where} [before] needs images = \"FOLDER\" (the micrographs before the impact)")
    before = discover_images(folder / _string(b["images"], f"{where} [before] images"), name="before", where=f"{where} [before] images")

    impacts_raw = raw["impact"]
    if isinstance(impacts_raw, dict):
        impacts_raw = [impacts_raw]
    if not isinstance(impacts_raw, list) or not impacts_raw:
        raise ConfigError(f"{where}: [[impact]] must be one or more tables")
    impacts: list[Impact] = []
    names = {"before"}
    for i, t in enumerate(impacts_raw, start=1):
        w = f"{where} [[impact]] #{i}"
        _check_keys(t, _IMPACT_KEYS, w)
        name = _string(t.get("name", f"impact_{i}"), f"{w} name")
        if name in names:
            raise ConfigError(f"{w}: name {name!r} is used twice (or is reserved); give each impact its own name")
        if "images" not in t:
            raise ConfigError(f"{w} needs images = \"FOLDER\" (the micrographs after this impact)")
        v, sv, h = _velocity(t, w)
        ref = _string(t.get("reference", "before"), f"{w} reference")
        if ref not in names:
            raise ConfigError(f"{w} reference = {ref!r}: must be 'before' or the name of an earlier impact ({', '.join(sorted(names))})")
        names.add(name)
        imgs = discover_images(folder / _string(t["images"], f"{w} images"), name=name, where=f"{w} images")
        impacts.append(Impact(name, v, sv, imgs, ref, h))

    pipeline = _pipeline(raw.get("pipeline"), cfg_path.parent, f"{where} [pipeline]")
    shared = raw.get("pipeline", {}).get("shared_threshold", True) if isinstance(raw.get("pipeline"), dict) else True
    if not isinstance(shared, bool):
        raise ConfigError(f"{where} [pipeline] shared_threshold = {shared!r}: expected true or false")
    dc = _dc(raw.get("dc"), f"{where} [dc]")

    ricm = None
    if "ricm" in raw:
        r = dict(_check_keys(raw["ricm"], ("images",), f"{where} [ricm]", extra_ok=True))
        if "images" not in r:
            raise ConfigError(f"{where} [ricm] needs images = \"FOLDER\" (the RICM contact images)")
        imgs = discover_images(folder / _string(r.pop("images"), f"{where} [ricm] images"), name="ricm", where=f"{where} [ricm] images")
        ricm = RicmConfig(imgs, r)

    title = raw.get("title", "")
    if not isinstance(title, str):
        raise ConfigError(f"{where} title = {title!r}: expected a string")
    return Experiment(folder, cfg_path, title, pair, px_um, px_files, before, tuple(impacts), pipeline, dc, ricm,
                      shared_threshold=shared, u_px_rel=u_px_rel, magnification_table=mag_table, roi=roi,
                      detect_data_bar=detect_bar)


def template(folder: str | os.PathLike | None = None) -> str:
    """A ready-to-edit kat.toml, with the image folders found in ``folder`` filled in.

    Parameters
    ----------
    folder : path-like, optional
        When given, its sub-folders named like ``before``/``after*``/``ricm`` are used.
    """
    from katimage.imageio import IMAGE_SUFFIXES

    subs: list[str] = []
    if folder is not None and Path(folder).is_dir():
        subs = sorted(
            p.name for p in Path(folder).iterdir()
            if p.is_dir() and not p.name.startswith(".") and any(q.suffix.lower() in IMAGE_SUFFIXES for q in p.iterdir())
        )
    before = next((s for s in subs if s.lower().startswith("before")), "before")
    afters = [s for s in subs if s not in (before, "ricm") and not s.startswith("katimage-results")] or ["after"]
    lines = [
        "# kat.toml: one Kinetic Adhesion Test experiment (see 'katimage run --help')",
        "title = \"my experiment\"",
        "",
        "[particle]",
        "material = \"316L\"          # built-in: 316L, borosilicate, UPVC; or rho_kg_m3 = ..., E_Pa = ..., nu = ...",
        "",
        "[substrate]",
        "material = \"UPVC\"",
        "",
        "[calibration]              # delete when the images carry their pixel size (ImageJ/OME TIFF)",
        "px_um = 1.05               # micrometres per pixel",
        "# u_px_rel = 0.007         # relative standard uncertainty of the pixel size (stage micrometer)",
        "",
        "[before]",
        f"images = \"{before}\"",
    ]
    for i, a in enumerate(afters):
        lines += [
            "",
            "[[impact]]",
            f"name = \"{chr(ord('A') + i) if i < 26 else f'impact_{i + 1}'}\"",
            "velocity_m_s = 1.40         # or drop_height_m = 0.1",
            "sigma_velocity_m_s = 0.0    # standard uncertainty of the velocity",
            f"images = \"{a}\"",
        ]
    lines += ["", "# [dc]", "# estimator = \"removal_50\"   # see 'katimage plugins'"]
    if "ricm" in subs:
        lines += ["", "[ricm]", "images = \"ricm\""]
    return "\n".join(lines) + "\n"
