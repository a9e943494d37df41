"""The RICM part of a batch: every contact of the ``[ricm]`` images, Gamma by Eq. 14.

``[ricm]`` keys (all but ``images`` optional)::

    [ricm]
    images = "ricm"
    px_um = 0.1                 # RICM pixel size; the global [calibration] px_um does NOT
                                # apply (contact images are taken at another magnification)
    diameter_um = 46.0          # particle diameter (R = d/2), or fit_R = true
    sigma_diameter_um = 1.0
    method = "jkr_fit"          # or {use = "jkr_fit", psf_sigma_um = 0.2}, "first_ring", ...
    fit_R = false
    psf_sigma_um = 0.2          # PSF sigma of the optics (jkr_fit); leave out: estimated per contact
    psf_err_um = 0.0            # its standard uncertainty (propagated to a0)
    a0_max_um = 8.0
    wavelength_um = 0.546       # optics: katimage.ricm.optics.Optics
    n_substrate = 1.52
    n_medium = 1.0
    n_sphere = "1.51"
    ina = 0.5

Contact images are measured in this process (they are few), cached like the sizing
images (key: file content + these settings + version).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np

from katimage.errors import ConfigError

__all__ = ["ricm_settings", "analyse_ricm"]

#: smallest side of a RICM contact image [px]: a contact with its first ring needs more
MIN_CONTACT_SIDE_PX = 8

_OWN_KEYS = ("px_um", "diameter_um", "sigma_diameter_um", "method", "fit_R", "psf_sigma_um", "psf_err_um", "a0_max_um")


def _optics_keys() -> tuple[str, ...]:
    from katimage.ricm.optics import Optics

    return tuple(f.name for f in dataclasses.fields(Optics))


def ricm_settings(exp) -> dict[str, Any] | None:
    """Validated settings of ``[ricm]`` (ConfigError naming the key), or None without it.

    Returns
    -------
    dict
        ``px_um, R_um, R_err_um, optics, method, a0_max_um`` and ``canonical`` (the
        settings as TOML text, for the cache key).
    """
    if exp.ricm is None:
        return None
    from katimage.errors import KatimageError
    from katimage.ricm.optics import Optics
    from katimage.tomlio import dumps_toml

    where = f"{exp.config_path.name} [ricm]"
    opts = dict(exp.ricm.options)
    optic_keys = _optics_keys()
    unknown = sorted(set(opts) - set(_OWN_KEYS) - set(optic_keys))
    if unknown:
        raise ConfigError(f"{where} has unknown key(s) {', '.join(map(repr, unknown))}; valid keys are "
                          f"{', '.join(('images', *_OWN_KEYS, *optic_keys))}")
    try:
        optics = Optics(**{k: opts[k] for k in optic_keys if k in opts})
    except (KatimageError, TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    from katimage.batch.experiment import _number, _physical

    px = _physical(opts["px_um"], f"{where} px_um", "px_um") if "px_um" in opts else None
    fit_R = opts.get("fit_R", False)
    if not isinstance(fit_R, bool):
        raise ConfigError(f"{where} fit_R = {fit_R!r}: expected true or false")
    d = _physical(opts["diameter_um"], f"{where} diameter_um", "d_um") if "diameter_um" in opts else None
    sd = _number(opts.get("sigma_diameter_um", 0.0), f"{where} sigma_diameter_um", allow_zero=True)
    if d is None and not fit_R:
        raise ConfigError(f"{where}: Eq. 14 needs the particle radius: give diameter_um = D (um) or fit_R = true")
    method = opts.get("method", "jkr_fit")
    method = {"use": method} if isinstance(method, str) else dict(method)
    if method.get("use") == "jkr_fit":
        method.setdefault("fit_R", fit_R)
        if "psf_sigma_um" in opts:
            method.setdefault("psf_sigma_um", _number(opts["psf_sigma_um"], f"{where} psf_sigma_um", allow_zero=True))
        if "psf_err_um" in opts:
            method.setdefault("psf_err_um", _number(opts["psf_err_um"], f"{where} psf_err_um", allow_zero=True))
    elif fit_R:
        raise ConfigError(f"{where}: fit_R = true needs method = \"jkr_fit\"")
    from katimage.registry import create

    method_plugin = create("edge_method", method, where=f"{where} method")
    a0_max = _number(opts.get("a0_max_um", 8.0), f"{where} a0_max_um")
    canonical = dumps_toml({"px_um": px, "R_um": None if d is None else d / 2, "R_err_um": sd / 2,
                            "optics": optics.to_dict(), "method": method_plugin.to_dict(), "a0_max_um": a0_max})
    return {"px_um": px, "R_um": None if d is None else d / 2, "R_err_um": sd / 2, "optics": optics,
            "method": method_plugin, "a0_max_um": a0_max, "canonical": canonical}


def _measure_file(path: Path, px_um, settings: dict, pair, data: bytes | None = None) -> dict[str, Any]:
    from katimage.errors import KatimageError
    from katimage.imageio import check_measurable, read_micrographs
    from katimage.ricm.measure import measure_contacts
    from katimage.table import Table

    try:
        tables, warns = [], []
        for mg in read_micrographs(path, px_um=px_um, data=data):
            check_measurable(mg, min_side_px=MIN_CONTACT_SIDE_PX, what="RICM contact image")
            warns += [w for w in mg.warnings if w not in warns]
            tables.append(measure_contacts(mg.data, mg.px_um, R_um=settings["R_um"], R_err_um=settings["R_err_um"],
                                           pair=pair, optics=settings["optics"], method=settings["method"],
                                           image_name=mg.name, a0_max_um=settings["a0_max_um"]))
        table = Table.concat(tables)
        return {"status": "ok" if len(table) else "empty", "error": None, "table": table,
                "warnings": warns + ([] if len(table) else ["no contact detected in this image"])}
    except KatimageError as exc:
        return {"status": "failed", "error": str(exc), "table": None, "warnings": []}


def analyse_ricm(exp, settings: dict, out_dir: Path, *, force: bool = False):
    """Measure the RICM images; write contacts.csv; return (summary, image rows, warnings).

    The summary has ``n`` (ok contacts), ``gamma_mean_J_m2``, ``gamma_sd_J_m2``,
    ``gamma_median_J_m2``, ``gamma_interval_J_m2`` (Student-t interval of the mean, over
    the ok contacts only), the a0 summary, counts per status (``n_ok``, ``n_flagged``,
    ``n_not_resolvable``) and per reason (``flag_reasons``, ``not_resolvable_reasons``),
    the verdicts of :func:`katimage.ricm.measure.summarize` (``findings``, ``verdict``,
    ``verdict_status``) and ``status``/``reason``: with no accepted contact (or an image
    set that does not look like RICM) the Gamma fields are None and ``reason`` is the verdict.
    """
    from katimage import __version__
    from katimage.batch.cache import CACHE_DIR, bytes_sha256, cache_key, load_entry, store_meta
    from katimage.ricm.measure import summarize
    from katimage.table import Table, read_csv

    cache_dir = out_dir / CACHE_DIR
    images, tables, warnings = [], [], []
    for path in exp.ricm.images.files:
        rel = os.path.relpath(path, exp.folder).replace(os.sep, "/")
        px = exp.px_um_files.get(path, settings["px_um"])
        try:  # read once: the key is the hash of the bytes measured
            raw = path.read_bytes()
        except OSError as exc:
            raw, digest = None, f"unreadable:{exc}"
        else:
            digest = bytes_sha256(raw)
        key = cache_key(digest, "ricm\n" + settings["canonical"] + exp.pair.particle.name
                        + repr(exp.pair.K_Pa), px, __version__)
        meta = None if force else load_entry(cache_dir, key)
        csv_path = cache_dir / f"{key}.0.csv"
        if meta is None:
            res = _measure_file(path, px, settings, exp.pair, raw)
            meta = {k: res[k] for k in ("status", "error", "warnings")}
            meta["frames"] = []
            if res["table"] is not None:
                text = res["table"].to_csv(csv_path)
                meta["frames"] = [{"frame": 0, "n_contacts": len(res["table"]), "overlay": False,
                                   "csv_sha256": bytes_sha256(text.encode("utf-8", "surrogateescape"))}]
            store_meta(cache_dir, key, meta)
        n = 0
        if meta["frames"]:
            t = read_csv(csv_path)
            n = len(t)
            if n:
                tables.append(Table({"file": np.full(n, rel, dtype=object), **{c: t[c] for c in t.columns}}))
        warnings += [f"{rel}: {w}" for w in meta["warnings"]]
        images.append({"path": rel, "set": "ricm", "status": meta["status"], "error": meta["error"],
                       "reason": meta["error"] or ("; ".join(meta["warnings"]) or None), "warnings": meta["warnings"],
                       "n_particles": n, "frames": []})
    table = Table.concat(tables) if tables else None
    summary: dict[str, Any] = {"method": settings["method"].name, "optics": settings["optics"].to_dict(),
                               "n_contacts": 0 if table is None else len(table)}
    if table is None:
        summary.update(status="no_contacts", reason="no contact measured in the RICM images", n=0,
                       gamma_mean_J_m2=None, gamma_sd_J_m2=None, gamma_median_J_m2=None, gamma_interval_J_m2=None)
        return summary, images, warnings
    table.to_csv(out_dir / "contacts.csv")
    s = summarize(table)
    a0 = summarize(table, column="a0_um")
    # counts per status and per reason, the findings (katimage.verdict) and the verdict line
    summary.update({k: s[k] for k in ("n_ok", "n_flagged", "n_not_resolvable", "flag_reasons",
                                      "not_resolvable_reasons", "findings", "verdict")})
    summary.update(n=s["n"], level=s["level"], a0_mean_um=a0["mean"] if a0["n"] else None,
                   a0_sd_um=a0["sd"] if a0["n"] else None, verdict_status=s["status"])
    if s["n"] == 0:
        summary.update(status="no_ok_contacts", reason=s["verdict"] or "no contact passed the checks",
                       gamma_mean_J_m2=None, gamma_sd_J_m2=None, gamma_median_J_m2=None, gamma_interval_J_m2=None)
    else:
        summary.update(status="ok", reason=f"{s['n']} ok contact(s) of {s['n_total']}"
                       + (f"; {s['verdict']}" if s["verdict"] else ""), gamma_mean_J_m2=s["mean"],
                       gamma_sd_J_m2=s["sd"] if s["n"] > 1 else None, gamma_median_J_m2=s["median"],
                       gamma_interval_J_m2=[s["ci_low"], s["ci_high"]] if s["n"] > 1 else None)
    return summary, images, warnings
