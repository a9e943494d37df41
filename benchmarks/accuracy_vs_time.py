#!/usr/bin/env python
"""What accuracy costs in time: measurement choices against exact synthetic truth.

Usage::

    python benchmarks/accuracy_vs_time.py [--quick] [--out docs] [--no-imagej]

Writes ``OUT/accuracy_vs_time.md`` (tables) and ``OUT/pareto.png`` (error vs time).

Sections
--------
1. **Particle sizing**: fields drawn by ``tests/_truth_fields.py`` (numpy/scipy only,
   nothing shared with katimage; exact projected diameters): spheres with a specular
   highlight, a bright or dark halo, surface texture, limb shading, illumination gradient
   and vignetting, a Gaussian PSF of 0.10-0.25 d applied before the pixel binning, shot +
   read noise, 12 bits, random placement with 35 % of the particles in touching pairs
   (size ratio down to 1 : 5) and dust specks ("realistic", at 5-40 px per diameter, four
   fields: bright and dark particles, bright and dark halos); and, at 10 px/d, one effect
   at a time on flat discs, and near-empty fields. Measured by segmentation pipelines built
   from registered stages (:class:`katimage.segment.pipeline.Pipeline`, told the pixel
   size only) and by ImageJ 1.x (Otsu, Convert to Mask, [Watershed], Analyze Particles)
   on the same TIFF files when ``java``, ``xvfb-run`` and ``ij.jar`` are installed.
   Error: ``d_measured / d_true - 1`` over interior particles matched one to one by
   centroid (``_truth_fields.match_truth``); recall = matched / true interior particles,
   precision = matched / counted detections (a resolved dust speck is a false particle).
   Time: median wall time of ``Pipeline.run`` over repeats, per megapixel (ImageJ: time
   inside the macro, JVM start excluded).
2. **Critical diameter**: table-level KAT truth (:func:`katimage.synth.kat.kat_populations`,
   Eq. 12 fates), measured diameters with a relative error of 0-5 %, every registered
   d_C estimator through :func:`katimage.dc.detect`. Error of d_C and of Gamma (Eq. 12)
   against the scene's, time per estimate.
3. **RICM contact radius**: ``first_ring``, ``threshold_area`` and ``jkr_fit`` with the PSF
   known and estimated, on contacts of the independent renderer ``tests/_ricm_truth.py``
   at 0.1-1 um/px: a0 error, Gamma error (Eq. 14), time per contact.

All timings come from one run on one machine (thread settings printed in the report).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

RESOLUTIONS = (5, 7, 10, 15, 20, 40)  # px per median diameter
MEDIAN_UM = 20.0  # population median diameter [um]; px_um = MEDIAN_UM / ppd

#: (polarity, halo, PSF sd / median d) of the four fields of the "realistic" condition
LOOKS = (("dark", "bright", 0.10), ("bright", "dark", 0.15), ("dark", "dark", 0.20), ("bright", "bright", 0.25))

#: flat discs: the reference the one-effect conditions add to (render_field keywords)
FLAT = dict(halo="none", highlight=0.0, texture=0.0, limb=0.0, gradient=0.0, vignetting=0.0, touching=0.0, dust=0.0)

#: condition -> render_field keywords ("realistic": every effect, at every resolution;
#: the others at 10 px/d, PSF 0.1 d unless said, dark particles)
QUALITIES = {
    "realistic": {},
    "flat discs": dict(FLAT),
    "highlight": dict(FLAT, highlight=0.6),
    "bright halo": dict(FLAT, halo="bright"),
    "dark halo": dict(FLAT, halo="dark"),
    "texture": dict(FLAT, texture=0.12),
    "limb -0.3 / +0.4": dict(FLAT, limb=(-0.3, 0.4)),
    "gradient + vignetting": dict(FLAT, gradient=0.3, vignetting=0.25),
    "PSF 0.25 d": dict(FLAT, psf=0.25),
    "touching 35 %": dict(FLAT, touching=0.35),
    "dust": dict(FLAT, dust=0.1),
    "near-empty 0.5 %": dict(coverage=0.005, touching=0.0, photons=None, read_sd=0.0125, bits=8, dust=0.5),
}


def seg_methods(ppd: float) -> dict[str, list[dict]]:
    """Segmentation pipelines (stage tables) compared, by display name."""
    label = {"use": "label", "connectivity": 2, "fill_holes": True, "min_size_px": 5}
    edge = {"use": "measure", "min_px_per_d": 0.0, "shape": False}  # diameter = "edge" (the default)
    meas = dict(edge, diameter="subpixel")
    count = dict(meas, diameter="count")
    contour = {"use": "measure_contour", "min_px_per_d": 0.0, "shape": False}
    ws = {"use": "watershed", "h_px": 1.0}
    bg = {"use": "background", "radius_px": max(50.0, 1.5 * ppd)}
    otsu = {"use": "otsu"}
    return {
        "count (Otsu)": [otsu, label, count],
        "count + watershed": [otsu, ws, label, count],
        "subpixel": [otsu, label, meas],
        "subpixel + watershed": [otsu, ws, label, meas],
        "edge fit + watershed": [otsu, ws, label, edge],
        "contour + watershed": [otsu, ws, label, contour],
        "background + subpixel + ws": [bg, otsu, ws, label, meas],
        "default pipeline": None,  # katimage.segment.pipeline.default_pipeline(), min_px_per_d kept
    }


# ---------------------------------------------------------------------------- helpers


@dataclass
class Row:
    section: str
    method: str
    condition: str
    ppd: float | None
    err_median: float | None  # median |relative error|
    err_p95: float | None
    bias: float | None  # median signed relative error
    time_s: float | None  # per megapixel (sizing) or per estimate / contact
    time_unit: str
    extra: dict = field(default_factory=dict)


def timed(fn, repeats: int):
    """(median wall time [s], last result) of ``fn()`` over ``repeats`` calls."""
    times, out = [], None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def rel_stats(rel: np.ndarray) -> tuple[float | None, float | None, float | None]:
    """(median |e|, 95th percentile |e|, median e) of relative errors, None when empty."""
    rel = np.asarray(rel, dtype=np.float64)
    rel = rel[np.isfinite(rel)]
    if rel.size == 0:
        return None, None, None
    a = np.abs(rel)
    return float(np.median(a)), float(np.percentile(a, 95)), float(np.median(rel))


def _truth_module():
    """tests/_truth_fields.py: the independent renderer and matcher (not part of the package)."""
    tests = str(Path(__file__).resolve().parents[1] / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    import _truth_fields

    return _truth_fields


def sizing_errors(truth, d_um, y_um, x_um, edge, px_um, resolved=None):
    """Relative errors of matched interior particles, recall, precision, matched and counted counts.

    ``y_um``/``x_um`` put a pixel centre at +0.5 px (katimage and ImageJ); the truth's at 0.
    """
    m = _truth_module().match_truth(truth, np.asarray(y_um, float) / px_um - 0.5, np.asarray(x_um, float) / px_um - 0.5,
                                    np.asarray(d_um, float) / px_um, edge=edge, resolved=resolved)
    return m.rel_err, m.recall, m.precision, (len(m.truth_index), m.n_true, m.n_counted)


# ---------------------------------------------------------------------------- scenes


@dataclass
class Scene:
    name: str
    quality: str
    ppd: float
    px_um: float
    image: np.ndarray
    truth: object
    path: Path | None = None


def field_scene(ppd: float, quality: str, look: int, seed: int, side_px: int):
    """One TruthField of ``quality`` at ``ppd`` px per median diameter (look: index in LOOKS)."""
    kw = dict(QUALITIES[quality])
    pol, halo, psf = LOOKS[look]
    psf = kw.pop("psf", psf if quality == "realistic" else 0.10)
    if quality != "realistic":
        pol = "dark"
        kw.setdefault("halo", halo)
    else:
        kw["halo"] = halo
    limb = kw.pop("limb", None)
    if isinstance(limb, tuple):
        limb = limb[seed % 2]
    return _truth_module().render_field((side_px, side_px), d_median_px=ppd, gsd=1.15, polarity=pol, limb=limb,
                                        psf_sigma_px=psf * ppd, seed=1000 * seed + 37 * look + int(ppd), **kw)


def make_scenes(quick: bool, outdir: Path) -> list[Scene]:
    from katimage.imageio import write_tiff

    seeds = (1,) if quick else (1, 2, 3)
    grid = [(ppd, "realistic", look) for ppd in RESOLUTIONS for look in range(len(LOOKS))]
    grid += [(10, q, 0) for q in QUALITIES if q != "realistic"]
    scenes = []
    for seed in seeds:
        for ppd, quality, look in grid:
            # enough particles for a p95 at every resolution: side grows with ppd
            side = int(max(384 if quick else 768, min(2048, 9 * ppd * (2.2 if quick else 3.2))))
            if quality != "realistic":
                side = 512 if quick else 1024
            if quality.startswith("near-empty"):
                side = 1024 if quick else 2048
            f = field_scene(ppd, quality, look, seed, side)
            px_um = MEDIAN_UM / ppd
            # the polarity in the name: the ImageJ macro is told it (its user ticks "dark background")
            name = f"q{list(QUALITIES).index(quality):02d}_p{ppd:02d}_l{look}_s{seed}_{f.params['polarity']}.tif"
            path = outdir / name
            write_tiff(path, f.image, px_um)
            scenes.append(Scene(name, quality, ppd, px_um, f.image, f.truth, path))
    return scenes


# ---------------------------------------------------------------------------- section 1


def run_sizing(scenes: list[Scene], repeats: int) -> list[Row]:
    from katimage.segment.pipeline import Pipeline, default_pipeline

    groups: dict[tuple, list] = {}
    for sc in scenes:
        for method, stages in seg_methods(sc.ppd).items():
            pipe = default_pipeline() if stages is None else Pipeline.from_dict({"stages": stages}, where=method)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                t, res = timed(lambda: pipe.run(sc.image, sc.px_um, keep_intermediates=False), repeats)
            tab = res.table
            rel, _, _, counts = sizing_errors(sc.truth, tab["d_um"], tab["y_um"], tab["x_um"], tab["edge"], sc.px_um,
                                              tab["resolved"])
            g = groups.setdefault((method, sc.quality, sc.ppd), [[], [], [], []])
            g[0].append(rel)
            g[1].append(counts)
            g[3].append(t / (sc.image.size / 1e6))
    return [_sizing_row("sizing", m, q, p, g) for (m, q, p), g in groups.items()]


def _sizing_row(section, method, quality, ppd, g) -> Row:
    """Pooled over the fields of a cell: errors, recall = matched / true, precision = matched / counted."""
    med, p95, bias = rel_stats(np.concatenate(g[0]) if g[0] else np.zeros(0))
    matched, true, counted = (sum(c[i] for c in g[1]) for i in range(3))
    return Row(section, method, quality, ppd, med, p95, bias, float(np.median(g[3])), "s/MP",
               {"recall": matched / true if true else None, "precision": matched / counted if counted else None,
                "n": int(true), "false": int(counted - matched)})


IMAGEJ_MACRO = r"""
// katimage benchmark: ImageJ 1.x chain. Argument: indir|outdir|threshold|watershed|gauss|repeats
args = split(getArgument(), "|");
indir = args[0]; outdir = args[1]; method = args[2]; ws = args[3]; gauss = args[4]; reps = parseInt(args[5]);
setBatchMode(true);
setOption("BlackBackground", true);
run("Set Measurements...", "area centroid redirect=None decimal=6");
list = getFileList(indir);
timing = "";
for (i = 0; i < list.length; i++) {
  if (!endsWith(list[i], ".tif")) continue;
  for (r = 0; r < reps; r++) {
    open(indir + "/" + list[i]);
    t0 = getTime();
    if (gauss != "0") run("Gaussian Blur...", "sigma=" + gauss);
    if (indexOf(list[i], "_bright") >= 0) setAutoThreshold(method + " dark"); else setAutoThreshold(method);
    run("Convert to Mask");
    if (ws == "1") run("Watershed");
    run("Analyze Particles...", "display exclude clear");
    t1 = getTime();
    if (r == 0) saveAs("Results", outdir + "/" + list[i] + ".csv");
    timing = timing + list[i] + "," + (t1 - t0) + "\n";
    close("*");
  }
}
File.saveString(timing, outdir + "/timing.csv");
"""

IMAGEJ_CHAINS = {
    "ImageJ Otsu": ("Otsu", "0", "0"),
    "ImageJ Gauss 1 + Otsu + Watershed": ("Otsu", "1", "1"),
}


def find_imagej() -> tuple[list[str] | None, str]:
    """The command prefix running ImageJ 1.x headless, or None and the reason."""
    jar = next((p for p in (os.environ.get("IMAGEJ_JAR", ""), "/usr/share/java/ij.jar") if p and Path(p).is_file()), None)
    missing = [n for n, ok in (("java", shutil.which("java")), ("xvfb-run", shutil.which("xvfb-run")), ("ij.jar", jar)) if not ok]
    if missing:
        return None, f"ImageJ skipped: {', '.join(missing)} not found (Debian: apt install imagej xvfb)"
    return ["xvfb-run", "-a", "java", "-jar", jar, "-batch"], ""


def run_imagej(scenes: list[Scene], workdir: Path, repeats: int) -> tuple[list[Row], str]:
    cmd, why = find_imagej()
    if cmd is None:
        return [], why
    from katimage.table import read_csv

    macro = workdir / "chain.ijm"
    macro.write_text(IMAGEJ_MACRO)
    by_name = {sc.name: sc for sc in scenes}
    rows = []
    for chain, (method, ws, gauss) in IMAGEJ_CHAINS.items():
        out = workdir / f"ij_{ws}{gauss}"
        out.mkdir(exist_ok=True)
        arg = "|".join([str(scenes[0].path.parent), str(out), method, ws, gauss, str(repeats)])
        try:
            proc = subprocess.run([*cmd, str(macro), arg], capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return rows, f"ImageJ failed to run ({exc})"
        if not (out / "timing.csv").is_file():
            return rows, f"ImageJ wrote no results (exit {proc.returncode}: {proc.stderr.strip()[-300:]})"
        times: dict[str, list[float]] = {}
        for line in (out / "timing.csv").read_text().split():
            name, ms = line.rsplit(",", 1)
            times.setdefault(name, []).append(float(ms) / 1e3)
        groups: dict[tuple, list] = {}
        for name, sc in by_name.items():
            res = out / f"{name}.csv"
            if not res.is_file():
                continue
            t = read_csv(res)
            n = len(t)
            area = np.asarray(t["Area"], float) if n else np.zeros(0)
            d = 2.0 * np.sqrt(area / np.pi)
            # ImageJ centroids are calibrated, pixel centre at +0.5 px (as katimage)
            y = np.asarray(t["Y"], float) if n else np.zeros(0)
            x = np.asarray(t["X"], float) if n else np.zeros(0)
            rel, _, _, counts = sizing_errors(sc.truth, d, y, x, np.zeros(n, bool), sc.px_um)
            g = groups.setdefault((sc.quality, sc.ppd), [[], [], [], []])
            g[0].append(rel)
            g[1].append(counts)
            g[3].append(statistics.median(times.get(name, [math.nan])) / (sc.image.size / 1e6))
        rows += [_sizing_row("sizing", chain, q, p, g) for (q, p), g in groups.items()]
    return rows, ""


# ---------------------------------------------------------------------------- section 2


def run_dc(quick: bool, repeats: int) -> tuple[list[Row], str]:
    from katimage import registry
    from katimage.dc import DcData, Sample, detect
    from katimage.synth.kat import kat_populations, load

    scene = load({
        "scene": {"type": "kat", "shape_px": [1024, 1024], "px_um": 1.0, "seed": 11, "fields": 1},
        "population": {"distribution": "lognormal", "median_um": 40.0, "gsd": 1.4, "count": 100},
        "particle": {"material": "316L"}, "substrate": {"material": "UPVC"},
        "adhesion": {"gamma_J_m2": 17.0, "gamma_cv": 0.15},
        "impact": [{"name": "A", "velocity_m_s": 1.4}],
        "nuisance": {"dust_per_field": 3, "stuck_fraction": 0.01},
    })
    imp = scene.impacts[0]
    dc_true, gamma_true = scene.dc_um(imp), scene.gamma_J_m2
    counts = (1000,) if quick else (300, 1000, 3000)
    size_errors = (0.0, 0.05) if quick else (0.0, 0.02, 0.05)
    seeds = range(2 if quick else 10)
    rows = []
    for est_name in registry.available("estimator"):
        spec = {"use": est_name}
        for n in counts:
            for meas_sd in size_errors:
                errs, gerrs, times, verdicts = [], [], [], 0
                for seed in seeds:
                    pops = kat_populations(scene, seed=100 + seed, n_particles=n)
                    rng = np.random.default_rng(seed)
                    d_before = pops.before_d_um() * (1 + meas_sd * rng.standard_normal(pops.d_um.size))
                    d_after = pops.after_d_um("A") * (1 + meas_sd * rng.standard_normal(pops.after_d_um("A").size))
                    data = DcData(Sample(np.abs(d_before), np.ones(d_before.size), 1.0, name="before"),
                                  Sample(np.abs(d_after), np.ones(d_after.size), 1.0, name="after"))
                    t, res = timed(lambda: detect(data, pair=scene.pair, v_m_s=imp.v_m_s, estimator=spec, seed=seed), repeats)
                    times.append(t)
                    if res.status != "ok":
                        verdicts += 1
                        continue
                    errs.append(res.d_c_um / dc_true - 1)
                    gerrs.append(res.gamma_J_m2 / gamma_true - 1)
                med, p95, bias = rel_stats(np.array(errs))
                gmed, _, gbias = rel_stats(np.array(gerrs))
                rows.append(Row("dc", est_name, f"n={n}, size error {meas_sd:.0%}", None, med, p95, bias,
                                float(np.median(times)), "s/estimate",
                                {"gamma_err_median": gmed, "gamma_bias": gbias, "verdicts": verdicts,
                                 "runs": len(seeds), "dc_true_um": dc_true}))
    note = (f"316L on UPVC, v = {imp.v_m_s} m/s, Gamma = {gamma_true} J/m2 (per-particle CV 15 %), "
            f"true d_C = {dc_true:.2f} um (Eq. 12); 1 % stuck particles and dust specks after the impact; "
            f"{len(seeds)} seeds per cell")
    return rows, note


# ---------------------------------------------------------------------------- section 3


def run_ricm(quick: bool, repeats: int) -> tuple[list[Row], str]:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from _ricm_truth import render_contact  # the independent renderer (shares nothing with katimage.ricm)

    from katimage.physics import ContactPair, material
    from katimage.ricm.measure import measure_contacts

    R_um = 23.0
    pixel_sizes = (0.1, 0.3, 1.0) if quick else (0.1, 0.2, 0.3, 0.5, 0.7, 1.0)
    radii = (2.0, 3.5) if quick else (1.5, 2.0, 3.0, 4.0, 5.0)
    seeds = (1,) if quick else (1, 2, 3)
    pair = ContactPair(material("borosilicate"), material("borosilicate"))
    rows = []
    for px in pixel_sizes:
        cases = []
        for a0 in radii:
            for seed in seeds:
                rng = np.random.default_rng(1000 * seed + int(10 * a0) + int(100 * px))
                psf = float(rng.uniform(0.15, 0.5))
                image, truth = render_contact(px, a0, R_um, psf, centre_frac=tuple(rng.uniform(-0.5, 0.5, 2)),
                                              seed=int(rng.integers(2**31)))
                cases.append((image, truth))
        # what a user knows: pixel size, optics, materials, R; the centre comes from the
        # detector, the PSF is told only to "jkr_fit (PSF known)"
        variants = {"first_ring": lambda t: "first_ring", "threshold_area": lambda t: "threshold_area",
                    "jkr_fit (PSF known)": lambda t: {"use": "jkr_fit", "psf_sigma_um": t["psf_sigma_um"]},
                    "jkr_fit (PSF estimated)": lambda t: {"use": "jkr_fit"}}
        for name, spec in variants.items():
            errs, gerrs, times, unresolved = [], [], [], 0
            for image, truth in cases:
                t, tab = timed(lambda: measure_contacts(image, px, R_um=R_um, method=spec(truth), max_contacts=1),
                               repeats)
                times.append(t)
                if not len(tab) or str(tab["status"][0]).startswith("not resolvable") or not tab["a0_um"][0] > 0:
                    unresolved += 1
                    continue
                a0m, a0 = float(tab["a0_um"][0]), truth["a0_um"]
                errs.append(a0m / a0 - 1)
                gerrs.append(pair.gamma_from_a0(a0m * 1e-6, R_um * 1e-6) / pair.gamma_from_a0(a0 * 1e-6, R_um * 1e-6) - 1)
            med, p95, bias = rel_stats(np.array(errs))
            gmed, _, _ = rel_stats(np.array(gerrs))
            rows.append(Row("ricm", name, f"{px:g} um/px", None, med, p95, bias, float(np.median(times)), "s/contact",
                            {"gamma_err_median": gmed, "unresolved": unresolved, "n": len(cases)}))
    note = (f"Independent renderer tests/_ricm_truth.py (2-D supersampled field, s/p Fresnel over the INA 0.5 cone, "
            f"2-D PSF convolution before the pixels, Poisson + read noise, 12 bit): glass sphere (R = {R_um:g} um) on "
            f"glass in air, 546 nm, a0 = {', '.join(f'{a:g}' for a in radii)} um, PSF sigma drawn in 0.15-0.5 um, "
            "random sub-pixel centre. The methods are told R and the optics; the centre is detected; only "
            "'jkr_fit (PSF known)' is told the PSF. Gamma by Eq. 14 (error about 3x that of a0).")
    return rows, note


# ---------------------------------------------------------------------------- report


def _pct(x, digits=1):
    return "—" if x is None else f"{100 * x:.{digits}f}"


def _t(row: Row) -> str:
    if row.time_s is None or not math.isfinite(row.time_s):
        return "—"
    if row.time_unit == "s/MP":
        return f"{1e3 * row.time_s:.0f}"
    return f"{1e3 * row.time_s:.1f}"


def headline_table(rows: list[Row]) -> str:
    """Methods x resolutions (realistic scenes): median / p95 |error| %, recall %, ms/MP."""
    sz = [r for r in rows if r.section == "sizing" and r.condition == "realistic"]
    methods = list(dict.fromkeys(r.method for r in sz))
    ppds = sorted({r.ppd for r in sz})
    head = "| method | " + " | ".join(f"{p:g} px/d: med / p95 % · recall % · ms/MP" for p in ppds) + " |"
    lines = [head, "|---|" + "---|" * len(ppds)]
    for m in methods:
        cells = []
        for p in ppds:
            r = next((r for r in sz if r.method == m and r.ppd == p), None)
            cells.append("—" if r is None else
                         f"{_pct(r.err_median)} / {_pct(r.err_p95)} · {_pct(r.extra['recall'], 0)} · {_t(r)}")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def detail_table(rows: list[Row], section: str) -> str:
    sel = [r for r in rows if r.section == section]
    if section == "sizing":
        lines = ["| method | scene | px/d | median abs err % | p95 abs err % | bias % | recall % | precision % | n true | false | ms/MP |",
                 "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in sorted(sel, key=lambda r: (list(QUALITIES).index(r.condition), r.ppd, r.method)):
            e = r.extra
            lines.append(f"| {r.method} | {r.condition} | {r.ppd:g} | {_pct(r.err_median, 2)} | {_pct(r.err_p95, 2)} | "
                         f"{_pct(r.bias, 2)} | {_pct(e['recall'])} | {_pct(e['precision'])} | {e['n']} | {e['false']} | {_t(r)} |")
    elif section == "dc":
        lines = ["| estimator | data | d_C median abs err % | d_C p95 abs err % | d_C bias % | Gamma median abs err % | verdicts | ms/estimate |",
                 "|---|---|---|---|---|---|---|---|"]
        for r in sel:
            e = r.extra
            lines.append(f"| {r.method} | {r.condition} | {_pct(r.err_median)} | {_pct(r.err_p95)} | {_pct(r.bias)} | "
                         f"{_pct(e['gamma_err_median'])} | {e['verdicts']}/{e['runs']} | {_t(r)} |")
    else:
        lines = ["| method | pixel size | a0 median abs err % | a0 p95 abs err % | a0 bias % | Gamma median abs err % | not resolved | ms/contact |",
                 "|---|---|---|---|---|---|---|---|"]
        for r in sel:
            e = r.extra
            lines.append(f"| {r.method} | {r.condition} | {_pct(r.err_median)} | {_pct(r.err_p95)} | {_pct(r.bias)} | "
                         f"{_pct(e['gamma_err_median'])} | {e['unresolved']}/{e['n']} | {_t(r)} |")
    return "\n".join(lines)


def write_report(rows, notes, path: Path, quick: bool, wall_s: float) -> None:
    from katimage import __version__
    from katimage.imageio import atomic_write

    for r in rows:  # no NaN/inf in the report
        for v in (r.err_median, r.err_p95, r.bias, r.time_s):
            assert v is None or math.isfinite(v), r
    threads = os.environ.get("OMP_NUM_THREADS", "unset")
    text = f"""# Accuracy versus time

Generated by `python benchmarks/accuracy_vs_time.py{' --quick' if quick else ''}` (katimage {__version__},
Python {platform.python_version()}, {platform.machine()}, {os.cpu_count()} logical CPUs, OMP_NUM_THREADS={threads};
whole run {wall_s:.0f} s). All numbers are measured in this run against exact synthetic truth; times are
median wall times over repeats on this machine, so compare rows with each other, not with other machines.

## Particle sizing: error, recall and time per megapixel (realistic scenes)

Cell: median / 95th percentile of |d_measured / d_true - 1| in %, recall in %, then ms per megapixel.
Scenes (`tests/_truth_fields.py`, code that shares nothing with katimage): lognormal diameters
(median {MEDIAN_UM:g} um = the column's px/d, GSD 1.15, 15 % coverage), 35 % of the particles in
touching pairs (ratio down to 1 : 5), dust specks (5 % of the particles, 1-3 px); spheres with a specular
highlight, limb shading, surface texture and a halo; illumination gradient (30 %) and vignetting
(25 %); four fields per cell: dark particles with a bright halo (Gaussian PSF sigma 0.10 d), bright / dark
halo (0.15 d), dark / dark (0.20 d), bright / bright (0.25 d); PSF and pixel box applied before binning;
shot noise (2000 e- at the background) + read noise, 12-bit. Pipelines are told the pixel size only.
Interior particles, matched one to one by centroid (within 0.35 d).

{headline_table(rows)}

Notes: the pixel-count ECD's error is set by the threshold level and the pixel grid; the sub-pixel
grey-level ECD integrates the grey values around each particle, so whatever is not flat disc
(halo, limb shading, a wide PSF) enters it; the edge fit (the default measure) locates the step of
each particle's radial profile with the image's fitted blur, halo and limb shading, and falls back to the
integral where no edge is seen (blur sd above r / 1.5); the contour ECD follows the half-intensity iso-line.
Without watershed, touching pairs are merged and lost (recall). The table below separates the
effects: each added alone to flat discs at 10 px/d. {notes.get('imagej', '')}

![error vs time](pareto.png)

## Particle sizing: every scene (realistic at each resolution, then one effect at a time on flat discs at 10 px/d)

{detail_table(rows, 'sizing')}

## Critical diameter d_C and Gamma (Eq. 12)

{notes.get('dc', '')}

{detail_table(rows, 'dc')}

Gamma is linear in d_C (Eq. 12), so its relative error equals that of d_C. "verdicts" counts runs
that ended in a verdict (no number) instead of a d_C.

## RICM contact radius a0 and Gamma (Eq. 14)

{notes.get('ricm', '')}

{detail_table(rows, 'ricm') if any(r.section == 'ricm' for r in rows) else ''}
"""
    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(text)


def plot_pareto(rows: list[Row], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from katimage.imageio import atomic_path

    sz = [r for r in rows if r.section == "sizing" and r.condition == "realistic" and r.err_p95 is not None]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    for ax, ppd_sel, title in ((axes[0], 10, "10 px per diameter"), (axes[1], None, "all resolutions")):
        for m in dict.fromkeys(r.method for r in sz):
            pts = sorted((r.ppd, r.time_s * 1e3, r.err_p95 * 100) for r in sz if r.method == m and (ppd_sel is None or r.ppd == ppd_sel))
            if not pts:
                continue
            t = [p[1] for p in pts]
            e = [p[2] for p in pts]
            style = "s--" if m.startswith("ImageJ") else "o-"
            ax.plot(t, e, style, label=m, alpha=0.85)
            if ppd_sel is None:
                for p in pts:
                    ax.annotate(f"{p[0]:g}", (p[1], p[2]), fontsize=7, alpha=0.7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("time [ms per megapixel]")
        ax.set_ylabel("95th percentile |relative diameter error| [%]")
        ax.set_title(title + (" (labels: px per diameter)" if ppd_sel is None else ""))
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="one seed, small fields, few repeats (< 2 min)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs", help="output folder")
    ap.add_argument("--no-imagej", action="store_true", help="skip the ImageJ rows")
    ap.add_argument("--repeats", type=int, default=None, help="timing repeats per configuration")
    args = ap.parse_args(argv)
    repeats = args.repeats or (3 if args.quick else 5)
    t0 = time.perf_counter()
    notes: dict[str, str] = {}
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="katimage-bench-") as tmp:
        tmp = Path(tmp)
        scene_dir = tmp / "scenes"
        scene_dir.mkdir()
        scenes = make_scenes(args.quick, scene_dir)
        print(f"{len(scenes)} scenes rendered ({time.perf_counter() - t0:.0f} s)", flush=True)
        rows += run_sizing(scenes, repeats)
        print(f"sizing done ({time.perf_counter() - t0:.0f} s)", flush=True)
        if args.no_imagej:
            notes["imagej"] = "ImageJ skipped (--no-imagej)."
        else:
            ij_rows, why = run_imagej(scenes, tmp, repeats)
            rows += ij_rows
            notes["imagej"] = why or ("ImageJ 1.x rows: the same TIFF files through Otsu, Convert to Mask, "
                                      "[Watershed], Analyze Particles (exclude edges); time measured inside the macro. "
                                      "ImageJ is told each field's polarity (\"Otsu dark\" for bright particles, "
                                      "as its user would set it); katimage's pipelines are not.")
            print(f"imagej done ({time.perf_counter() - t0:.0f} s) {why}", flush=True)
    dc_rows, notes["dc"] = run_dc(args.quick, 1)
    rows += dc_rows
    print(f"d_C done ({time.perf_counter() - t0:.0f} s)", flush=True)
    ricm_rows, notes["ricm"] = run_ricm(args.quick, 1)
    rows += ricm_rows
    args.out.mkdir(parents=True, exist_ok=True)
    write_report(rows, notes, args.out / "accuracy_vs_time.md", args.quick, time.perf_counter() - t0)
    plot_pareto(rows, args.out / "pareto.png")
    print(f"wrote {args.out / 'accuracy_vs_time.md'} and {args.out / 'pareto.png'} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
