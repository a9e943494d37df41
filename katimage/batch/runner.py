"""The whole Kinetic Adhesion Test of one experiment folder, end to end.

:func:`run_batch` reads ``kat.toml``, measures every image (cached, in parallel),
estimates d_C and Gamma per impact (Eq. 12), measures the RICM contacts when the
experiment has them (Eq. 14), and writes into the results folder::

    report.json      numbers, per-image status, counts, exclusions, warnings, provenance
    report.html      the same with every figure, one self-contained page
    particles.csv    every particle of every image, with its set, file and flag
    psd.csv          Q0/Q3 per set (ISO 9276)
    contacts.csv     RICM contacts (when [ricm])
    config.toml      the effective configuration (pipeline and estimator included)
    figures/         psd_<impact>.png, retention_<impact>.png, gamma_vs_velocity.png,
                     overlays/<set>/<file>[_<frame>].png
    .cache/          per-image results (content hash + pipeline + version)

Re-runs are deterministic: every output is identical except the ``run`` field of
report.json (timestamps, duration, workers, cache hits), the one field that records
the circumstances of a run rather than its results.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from katimage.batch.cache import CACHE_DIR, entry_paths
from katimage.batch.experiment import Experiment, load_experiment
from katimage.batch.images import make_tasks, run_tasks
from katimage.overlay import flag_of
from katimage.jsonio import json_safe, write_json
from katimage.table import Table, read_csv

__all__ = ["RESULTS_DIR", "BatchResult", "run_batch", "read_truth"]

RESULTS_DIR = "katimage-results"
#: seed of every bootstrap of the batch (results must not depend on the run)
BOOTSTRAP_SEED = 20240419


@dataclass
class BatchResult:
    """What :func:`run_batch` returns.

    Attributes
    ----------
    report : dict
        The content of report.json.
    out_dir : Path
    exit_code : int
        0 every image processed, 1 some failed.
    """

    report: dict[str, Any]
    out_dir: Path
    exit_code: int


def _versions() -> dict[str, str]:
    import matplotlib
    import numpy
    import scipy
    import skimage

    from katimage import __version__

    return {"katimage": __version__, "numpy": numpy.__version__, "scipy": scipy.__version__,
            "scikit-image": skimage.__version__, "matplotlib": matplotlib.__version__,
            "python": ".".join(map(str, sys.version_info[:3]))}


def read_truth(folder: Path) -> dict[str, Any] | None:
    """The synthetic truth of a generated scene (``truth.json``), or None.

    Returns the scalar truth values katimage compares against (Gamma, d_C per impact),
    labelled as synthetic: a real experiment has no truth.json.
    """
    path = Path(folder) / "truth.json"
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    out: dict[str, Any] = {"source": "truth.json (synthetic scene)"}
    for key in ("gamma_J_m2", "d_c_um", "gamma_cv"):
        if isinstance(data.get(key), (int, float)):
            out[key] = float(data[key])
    impacts = data.get("impacts")
    if isinstance(impacts, list):
        out["impacts"] = [
            {k: v for k, v in imp.items() if k in ("name", "velocity_m_s", "d_c_um", "gamma_J_m2") and isinstance(v, (int, float, str))}
            for imp in impacts if isinstance(imp, dict)
        ]
        if "gamma_J_m2" not in out:
            gs = [i["gamma_J_m2"] for i in out["impacts"] if isinstance(i.get("gamma_J_m2"), float)]
            if gs:
                out["gamma_J_m2"] = gs[0]
    return out if len(out) > 1 else None


def _resolve_pipeline(exp: Experiment):
    from katimage.segment import Pipeline, default_pipeline

    if exp.pipeline is None:
        return default_pipeline()
    return Pipeline.from_dict(exp.pipeline, where=f"{exp.config_path.name} [pipeline]")


def _safe_name(rel_path: str, frame: int, n_frames: int) -> str:
    stem = rel_path.replace("/", "__")
    return f"{stem}_{frame}.png" if n_frames > 1 else f"{stem}.png"


class _Progress:
    """tqdm bars on a TTY, silence otherwise."""

    def __init__(self, enabled: bool | None) -> None:
        self.enabled = sys.stderr.isatty() if enabled is None else enabled

    def bar(self, total: int, desc: str):
        from tqdm import tqdm

        return tqdm(total=total, desc=desc, unit="img" if desc == "measure" else "step", disable=not self.enabled,
                    file=sys.stderr, leave=False, dynamic_ncols=True)


def run_batch(
    folder: str | os.PathLike,
    *,
    out: str | os.PathLike | None = None,
    config: str | os.PathLike | None = None,
    workers: int | None = None,
    force: bool = False,
    progress: bool | None = None,
    overlay_max_px: int = 1024,
) -> BatchResult:
    """Run the Kinetic Adhesion Test of one experiment folder and write the results.

    Parameters
    ----------
    folder : path-like
        Experiment folder with ``kat.toml`` (see :mod:`katimage.batch.experiment`).
    out : path-like, optional
        Results folder (default ``FOLDER/katimage-results``).
    config : path-like, optional
        A kat.toml elsewhere.
    workers : int, optional
        Processes measuring images (default: the number of cores; 1: serial).
    force : bool
        Re-measure every image, ignoring the cache.
    progress : bool, optional
        Progress bars (default: when stderr is a terminal).
    overlay_max_px : int
        Longest side of the QA overlays [px].

    Returns
    -------
    BatchResult

    Raises
    ------
    ConfigError
        Invalid kat.toml, pipeline or estimator (nothing is measured).
    """
    from katimage import __version__
    from katimage.errors import ConfigError
    from katimage.tomlio import dumps_toml

    t0 = time.time()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0))
    exp = load_experiment(folder, config)
    out_dir = Path(out).resolve() if out is not None else exp.folder / RESULTS_DIR
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"--out {out_dir}: exists and is not a folder")
    pipeline = _resolve_pipeline(exp)
    if exp.shared_threshold:  # one level for every field, learned on the before fields
        from katimage.batch.shared import learn_threshold

        pipeline, _ = learn_threshold(pipeline, [(str(p), exp.px_um_for(p)) for p in exp.before.files])
    pipeline_toml = pipeline.dumps()
    estimators = _resolve_estimators(exp)  # validate before measuring anything
    from katimage.batch.contacts import analyse_ricm, ricm_settings

    ricm_cfg = ricm_settings(exp)
    bars = _Progress(progress)
    _start_outputs(out_dir, started)

    # 1. images
    tasks = make_tasks(exp, pipeline_toml, __version__)
    cache_dir = out_dir / CACHE_DIR
    with bars.bar(len(tasks), "measure") as bar:
        metas, n_hits = run_tasks(tasks, pipeline_toml, cache_dir, workers=workers, force=force,
                                  progress=bar.update, overlay_max_px=overlay_max_px)

    # 2. particle tables, per set
    images, frames_by_set, tables, warnings = [], {}, [], []
    for s in exp.image_sets + ((exp.ricm.images,) if exp.ricm is not None else ()):
        rel = os.path.relpath(s.folder, exp.folder).replace(os.sep, "/")
        warnings += [f"{rel}/{note}" for note in s.skipped]
    overlays: dict[str, str] = {}
    for task, meta in zip(tasks, metas):
        n_frames = len(meta.get("frames", []))
        reason = meta.get("error") or ("; ".join(meta["warnings"]) if meta.get("warnings") else None)
        images.append({"path": task.rel_path, "set": task.set_name, "status": meta["status"], "error": meta.get("error"),
                       "verdict": meta.get("verdict", "refused" if meta["status"] == "failed" else "ok"),
                       "findings": [d for f in meta.get("frames", []) for d in f.get("findings", [])],
                       "reason": reason, "warnings": list(meta.get("warnings", [])),
                       "n_particles": sum(f["n_particles"] for f in meta.get("frames", [])),
                       "frames": [{k: f[k] for k in ("frame", "name", "px_um", "calibration_source", "h_px", "w_px", "n_particles")}
                                  for f in meta.get("frames", [])]})
        for w in meta.get("warnings", []):
            warnings.append(f"{task.rel_path}: {w}")
        for fr in meta.get("frames", []):
            frames_by_set.setdefault(task.set_name, []).append(fr)
            csv_path, png_path = entry_paths(cache_dir, meta.get("key", task.key), fr["frame"])
            t = read_csv(csv_path)
            n = len(t)
            t = Table({"set": np.full(n, task.set_name, dtype=object), "file": np.full(n, task.rel_path, dtype=object),
                       **{c: t[c] for c in t.columns}})
            if n:
                t = t.with_column("flag", flag_of(t["edge"], t["resolved"]).astype(object))
            tables.append(t)
            if fr.get("overlay") and png_path.is_file():
                rel = f"figures/overlays/{_safe_name(task.rel_path, fr['frame'], n_frames)}"
                _copy_atomic(png_path, out_dir / rel)
                overlays[f"{task.rel_path}" + (f" [{fr['frame']}]" if n_frames > 1 else "")] = rel
    particles = _concat(tables)
    counts = _counts(exp, images, frames_by_set, particles)
    for role, mat in (("particle", exp.pair.particle), ("substrate", exp.pair.substrate)):
        if "(overridden:" in mat.name:
            warnings.append(f"[{role}] {mat.name}: built-in properties overridden in {exp.config_path.name}")

    # 3. d_C and Gamma per impact
    truth = read_truth(exp.folder)
    figures: dict[str, Any] = {}
    impacts = []
    with bars.bar(len(exp.impacts), "d_C") as bar:
        for imp in exp.impacts:
            rows, figs, warns = _analyse_impact(exp, imp, particles, counts, estimators, out_dir)
            impacts += rows
            figures.update(figs)
            warnings += warns
            bar.update(1)
    from katimage.batch.figures import plot_gamma_vs_velocity

    if plot_gamma_vs_velocity(impacts, out_dir / "figures" / "gamma_vs_velocity.png",
                              truth_J_m2=(truth or {}).get("gamma_J_m2")):
        figures["gamma_vs_velocity"] = "figures/gamma_vs_velocity.png"

    # 4. RICM
    ricm = None
    if ricm_cfg is not None:
        ricm, ricm_images, ricm_warns = analyse_ricm(exp, ricm_cfg, out_dir, force=force)
        images += ricm_images
        warnings += ricm_warns
    from katimage.batch.consistency import consistency_section, ricm_budget

    ricm_budget(exp, ricm, (ricm_cfg or {}).get("R_um"), seed=BOOTSTRAP_SEED,
                own_calibration=(ricm_cfg or {}).get("px_um") is not None)
    consistency = consistency_section(impacts, ricm, out_dir, figures, truth_J_m2=(truth or {}).get("gamma_J_m2"))
    warnings += [f"consistency: {f['message']}" for f in consistency["findings"]]

    # 5. PSD table, particles, config
    psd_written = _write_psd(exp, particles, counts, out_dir, getattr(pipeline.measure, "min_px_per_d", None))
    particles.to_csv(out_dir / "particles.csv")
    effective = exp.effective_config(pipeline=pipeline.to_dict(), dc=_dc_effective(exp, estimators))
    config_toml = dumps_toml(effective)
    from katimage.imageio import atomic_write

    with atomic_write(out_dir / "config.toml", "w", encoding="utf-8") as fh:
        fh.write(config_toml)

    n_failed = sum(1 for im in images if im["status"] == "failed")
    exit_code = 1 if n_failed else 0
    from katimage.verdict import STATUS_ORDER

    verdicts = [im.get("verdict", "ok") for im in images if im["status"] != "failed"]
    verdicts += ["warning" if r.get("status") == "warning" else "ok" for r in impacts if r.get("primary")]
    verdict = STATUS_ORDER[max((STATUS_ORDER.index(v) for v in verdicts if v in STATUS_ORDER), default=0)]
    figures["overlays"] = overlays
    report = {
        "katimage_report": 1,
        "title": exp.title,
        "folder": exp.folder.name,
        "status": "ok" if not n_failed else f"{n_failed} of {len(images)} images failed (listed under images)",
        "exit_code": exit_code,
        "verdict": verdict,
        "materials": {"particle": exp.pair.particle.to_dict(uncertainty=True),
                      "substrate": exp.pair.substrate.to_dict(uncertainty=True), "K_Pa": exp.pair.K_Pa},
        "impacts": impacts,
        "ricm": ricm,
        "consistency": consistency,
        "synthetic_truth": truth,
        "counts": counts,
        "exclusions": {s: {"unresolved": c["unresolved"], "edge": c["edge"], "failed_images": c["failed_images"]}
                       for s, c in counts["sets"].items()},
        "images": images,
        "warnings": warnings,
        "figures": figures,
        "outputs": sorted(["report.json", "report.html", "particles.csv", "config.toml"]
                          + (["psd.csv"] if psd_written else []) + (["contacts.csv"] if ricm else [])),
        "provenance": {"config_file": os.path.relpath(exp.config_path, exp.folder).replace(os.sep, "/"),
                       "config": effective, "config_toml": config_toml, "versions": _versions(),
                       "bootstrap_seed": BOOTSTRAP_SEED},
        "run": {"note": "the only field that differs between re-runs of the same inputs",
                "started_utc": started, "finished_utc": None, "duration_s": None,
                "workers": workers or (os.cpu_count() or 1), "images_measured": len(tasks) - n_hits, "cache_hits": n_hits},
    }
    t1 = time.time()
    report["run"].update(finished_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t1)), duration_s=round(t1 - t0, 3))
    report = json_safe(report)
    from katimage.batch.html import write_html

    write_html(report, out_dir, out_dir / "report.html")
    write_json(out_dir / "report.json", report, indent=2)  # last: report.json present = this run is complete
    (out_dir / INCOMPLETE_NAME).unlink(missing_ok=True)
    return BatchResult(report, out_dir, exit_code)


#: marker of a run that started writing its outputs and has not finished
INCOMPLETE_NAME = "RUN-INCOMPLETE.txt"


def _start_outputs(out_dir: Path, started: str) -> None:
    """Before the first output: the folder is writable, no leftover ``*.part``, the old report stale.

    The report of an earlier run is removed and a marker written, so a run killed halfway
    (after a kat.toml edit, say) never leaves an old report.json beside new figures: the
    folder then holds ``RUN-INCOMPLETE.txt`` and no report until a run completes. The
    per-image cache is kept (every entry is whole), so the next run resumes.
    """
    from katimage.imageio import atomic_write, check_writable, sweep_partial_files

    check_writable(out_dir / "report.json")
    check_writable(out_dir / CACHE_DIR / "entry.json")  # a file named .cache is in the way: say so now
    sweep_partial_files(out_dir)
    with atomic_write(out_dir / INCOMPLETE_NAME, "w", encoding="utf-8") as fh:
        fh.write(f"A katimage run started at {started} (UTC) and has not finished writing this folder: the files "
                 "here may mix two runs and report.json is absent until one completes. Run katimage again on the "
                 "experiment folder; measured images are reused from .cache/.\n")
    for name in ("report.json", "report.html"):
        (out_dir / name).unlink(missing_ok=True)


def _copy_atomic(src: Path, dst: Path) -> None:
    from katimage.imageio import atomic_path

    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _concat(tables: list[Table]) -> Table:
    """Stack per-frame tables; frames without particles keep the columns of the others."""
    full = [t for t in tables if len(t)]
    if not full:
        return Table({"set": np.array([], dtype=object), "file": np.array([], dtype=object)})
    return Table.concat(full)


def _counts(exp: Experiment, images, frames_by_set, particles: Table) -> dict[str, Any]:
    sets = {}
    for s in exp.image_sets:
        frames = frames_by_set.get(s.name, [])
        sel = particles["set"] == s.name if len(particles) else np.zeros(0, dtype=bool)
        flags = particles["flag"][sel] if "flag" in particles else np.zeros(0, dtype=object)
        sets[s.name] = {
            "images": len(s.files),
            "failed_images": sum(1 for im in images if im["set"] == s.name and im["status"] == "failed"),
            "frames": len(frames),
            "area_mm2": sum(f["h_px"] * f["w_px"] * f["px_um"] ** 2 for f in frames) * 1e-6,
            "particles": int(np.count_nonzero(sel)),
            "accepted": int(np.count_nonzero(flags == "accepted")),
            "unresolved": int(np.count_nonzero(flags == "unresolved")),
            "edge": int(np.count_nonzero(flags == "edge")),
        }
    return {"images": len(images), "ok": sum(1 for im in images if im["status"] == "ok"),
            "empty": sum(1 for im in images if im["status"] == "empty"),
            "failed": sum(1 for im in images if im["status"] == "failed"), "sets": sets}


#: the estimator run when kat.toml names none (the dc module's default)
DEFAULT_ESTIMATOR = "survival_fit"


def _resolve_estimators(exp: Experiment) -> list[Any]:
    """The primary estimator (first) and the ones reported beside it, as plugin instances.

    Unknown names or parameters raise ConfigError before anything is measured.
    """
    from katimage.dc import resolve_estimator
    from katimage.errors import ConfigError
    from katimage.registry import available

    where = f"{exp.config_path.name} [dc]"
    name = exp.dc["estimator"] or DEFAULT_ESTIMATOR
    try:
        primary = resolve_estimator({"use": name, **exp.dc["params"]})
        compare = exp.dc["compare"] or [n for n in ("survival_fit", "removal_50", "largest_attached") if n != name]
        others = [resolve_estimator(n) for n in compare if n != name]
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if not exp.dc["compare"]:
        others = [e for e in others if e.name in available("estimator")]
    return [primary, *others]


def _dc_effective(exp: Experiment, estimators: list[Any]) -> dict[str, Any]:
    primary = estimators[0].to_dict()
    return {"estimator": primary, "compare": [e.name for e in estimators[1:]], **exp.dc.get("detect", {})}


def _set_table(particles: Table, name: str) -> Table:
    if not len(particles):
        return particles
    return particles.filter(particles["set"] == name)


def _analyse_impact(exp: Experiment, imp, particles: Table, counts: dict, estimators: list[Any], out_dir: Path):
    """Report rows (one per estimator), figures and warnings of one impact."""
    from katimage.dc import detect, make_data
    from katimage.errors import KatimageError

    ref, after_name = imp.reference, imp.name
    area_b, area_a = counts["sets"][ref]["area_mm2"], counts["sets"][after_name]["area_mm2"]
    base = {"name": imp.name, "velocity_m_s": imp.velocity_m_s, "sigma_velocity_m_s": imp.sigma_velocity_m_s,
            "reference": ref}
    blank = {"d_c_um": None, "d_c_interval_um": None, "gamma_J_m2": None, "gamma_interval_J_m2": None}
    missing = [s for s, a in ((ref, area_b), (after_name, area_a)) if a <= 0]
    if missing:
        reason = f"no image of {' and '.join(missing)} could be measured"
        return [{**base, "estimator": e.name, "primary": i == 0, "status": "no_images", "reason": reason, **blank}
                for i, e in enumerate(estimators)], {}, [f"impact {imp.name}: {reason}"]
    detect_kw = dict(exp.dc.get("detect", {}))
    match = detect_kw.pop("match", False)
    match_tol = detect_kw.pop("match_tol_um", None)
    try:
        data = make_data(_set_table(particles, ref), _set_table(particles, after_name), area_before_mm2=area_b,
                         area_after_mm2=area_a, match=match, match_tol_um=match_tol, after_name=after_name)
    except KatimageError as exc:
        reason = f"cannot compare {ref} and {after_name}: {exc}"
        return [{**base, "estimator": e.name, "primary": i == 0, "status": "invalid_input", "reason": reason, **blank}
                for i, e in enumerate(estimators)], {}, [f"impact {imp.name}: {reason}"]
    rows, results, warnings = [], [], []
    for i, est in enumerate(estimators):
        try:
            res = detect(data, pair=exp.pair, v_m_s=imp.velocity_m_s, sigma_v_m_s=imp.sigma_velocity_m_s, estimator=est,
                         seed=BOOTSTRAP_SEED, label=imp.name, **detect_kw)
        except KatimageError as exc:
            rows.append({**base, "estimator": est.name, "primary": i == 0, "status": "invalid_input", "reason": str(exc), **blank})
            results.append(None)
            continue
        except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
            # a bug of one estimator must not cost the other estimators and the report
            reason = f"internal error of estimator {est.name} ({type(exc).__name__}: {exc}); please report it"
            rows.append({**base, "estimator": est.name, "primary": i == 0, "status": "error", "reason": reason, **blank})
            results.append(None)
            warnings.append(f"impact {imp.name}: {reason}")
            continue
        from katimage.batch.consistency import impact_budget

        impact_budget(exp, res, _set_table(particles, ref), seed=BOOTSTRAP_SEED)
        results.append(res)
        d = res.to_dict()
        row = {**base, "estimator": est.name, "primary": i == 0,
               **{k: d.get(k) for k in ("status", "reason", "d_c_um", "d_c_interval_um", "gamma_J_m2", "gamma_interval_J_m2",
                                        "confidence", "n_before", "n_after", "area_before_mm2", "area_after_mm2", "gamma_cv",
                                        "gamma_cv_interval", "gamma_mean_J_m2", "gamma_sd_J_m2", "gamma_quantiles_J_m2",
                                        "gamma_interval_stat_J_m2", "budget", "uncertainty")},
               "estimator_params": d.get("estimator_params"), "diagnostics": d.get("diagnostics", {}),
               "warnings": d.get("warnings", []), "findings": d.get("findings", []),
               "interval_open": d.get("interval_open", [])}
        rows.append(row)
        if i == 0:
            warnings += [f"impact {imp.name}: {w}" for w in row["warnings"]]
            warnings += [f"impact {imp.name}: {f.line()}" for f in res.findings]
    figures = _impact_figures(exp, imp, data, results, out_dir)
    return rows, figures, warnings


def _impact_figures(exp: Experiment, imp, data, results, out_dir: Path) -> dict[str, str]:
    """PSD (Q3/Q0 before/after with d_C) and retention figures of the primary estimator."""
    from katimage.batch.figures import new_figure, save_figure
    from katimage.dc.plot import draw_psd, draw_retention

    primary = results[0]
    tag = "".join(c if c.isalnum() or c in "-_" else "_" for c in imp.name)
    out = {}
    for key, draw in (("psd", draw_psd), ("retention", draw_retention)):
        fig = new_figure(6.4, 4.4)
        ax = fig.add_subplot(1, 1, 1)
        draw(ax, data, primary)
        if key == "psd":
            ax.set_title(f"impact {imp.name} (v = {imp.velocity_m_s:.3g} m/s): cumulative Q3 and Q0, "
                         f"{imp.reference} and after", fontsize=9)
        rel = f"figures/{key}_{tag}.png"
        save_figure(fig, out_dir / rel)
        out[f"{key}_{imp.name}"] = rel
    return out


def _write_psd(exp: Experiment, particles: Table, counts: dict, out_dir: Path, min_px_per_d: float | None = None) -> bool:
    """psd.csv: Q0/Q3 and number per mm2 per size class, one block per set, common classes.

    Also adds the ISO 9276 summary of each set to ``counts["sets"][name]["psd"]``.
    """
    from katimage.psd import class_table, geometric_edges, psd, select

    if not len(particles):
        return False
    d_all, _, _ = select(particles)
    if not len(d_all):
        return False
    edges = geometric_edges(d_all)
    blocks = []
    for s in exp.image_sets:
        t = _set_table(particles, s.name)
        area = counts["sets"][s.name]["area_mm2"]
        d, w, _ = select(t) if len(t) else (np.zeros(0), np.zeros(0), None)
        ct = class_table(d, w, edges, area_mm2=area)
        blocks.append(Table({"set": np.full(len(ct), s.name, dtype=object), **{c: ct[c] for c in ct.columns}}))
        if len(t):
            summary = psd(t, min_px_per_d=min_px_per_d).as_dict()
            summary["area_mm2"] = area  # fields without particles count too
            if summary["stats"]:
                summary["stats"]["number_per_mm2"] = float(np.sum(w) / area)
            counts["sets"][s.name]["psd"] = summary
    Table.concat(blocks).to_csv(out_dir / "psd.csv")
    return True

