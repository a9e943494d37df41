"""Benchmark: katimage's default pipeline vs ImageJ 1.x vs a plain scikit-image chain, on crowded fields.

Scenes (``tests/_truth_fields.py``: numpy/scipy only, nothing shared with katimage; exact
diameters), 8-bit, ``--size`` squared (default 4096 x 4096 = 16.8 MP):

- **random 0 / 15 / 35 %**: about 5600 particles a field, diameters lognormal (median
  26 px, GSD 1.35, cut to 16-60 px), random placement, 0, 15 or 35 % of them in touching
  or overlapping pairs (overlap 0-15 % of the smaller diameter), dust, bright particles
  with highlight, texture, halo, PSF 0.1 d, gradient and vignetting, shot + read noise;
- **grid (best case)**: the same particles on a square grid, no pairs: every particle
  takes an isolated path (the scene the README's older "6.3x" came from);
- **count sweep**: 1e2, 1e3, 1e4, 1e5 particles per field, 8 px (GSD 1.1), 35 % in pairs:
  cost against particle count;
- **ISO TR 19672 A.2 10 px**: the working group's 100-frame stack (2048 x 2048, 50 disks
  a frame), from ``../shared/data/iso_tr19672/A.2/`` when present.

Tools, each as a whole process with its imports and file reading, in the same run,
interleaved run by run so that the load of other users hits all of them:

- katimage: ``katimage measure FILES --px-um 1 --csv OUT`` (the default pipeline); its disk
  cache of the edge-profile tables (:mod:`katimage._cache`) is warm from the second run on
  (the first run of a fresh install computes them: about 1 s of CPU per process more);
- ImageJ 1.x (``ij.jar`` under ``xvfb-run``, found as ``benchmarks/accuracy_vs_time.py``
  finds it): Gaussian Blur sigma=1, Otsu, Convert to Mask, Watershed, Analyze Particles
  (``stack`` for the ISO stack); the macro's own time (``getTime()``) is printed too;
- scikit-image chain: gaussian, threshold_otsu, distance transform, peak_local_max,
  watershed, regionprops (``python bench_segmentation.py --skimage-child``).

Reported: median wall time of ``--repeat`` runs and the median CPU time (user + system) of
each tool's process (on a shared machine the wall time follows the load; a multi-threaded
tool such as ImageJ gets a larger share of a crowded machine; ``--quick``: 3 runs on the
acceptance scene, 1 elsewhere, scikit-image on the acceptance scene only), ratios to katimage, particles per second, accuracy (median |ECD error|,
recall; matched one to one to the truth), katimage's in-process time per particle
against particle count, and the peak memory of one image (fresh subprocess, tracemalloc
and the growth of the resident set ``VmHWM``) relative to the image's bytes.

Usage: ``python benchmarks/bench_segmentation.py [--quick] [--repeat 5] [--size 4096] [--cache DIR]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
#: ``shared/data`` beside the checkout (a worktree may sit one level deeper), as tests/test_segment_real.py finds it
DATA = next((p / "shared" / "data" for p in HERE.parents[1:3] if (p / "shared" / "data").is_dir()),
            HERE.parents[1] / "shared" / "data")
ISO_STACK = DATA / "iso_tr19672" / "A.2" / "StrictMonodisperse_10px.tif"
SCENES = ("random 0 %", "random 15 %", "random 35 %", "grid (best case)")
ACCEPTANCE = "random 35 %"
COUNTS = (100, 1_000, 10_000, 100_000)


def _truth_fields():
    tests = str(HERE.parent / "tests")
    if tests not in sys.path:
        sys.path.insert(0, tests)
    import _truth_fields

    return _truth_fields


# ----------------------------------------------------------------------------- scenes


def render(scene: str, size: int, seed: int, n: int | None = None):
    """(uint8 image, truth dict) of one field of ``scene`` (see the module notes)."""
    tf = _truth_fields()
    if scene == "count":
        rng = np.random.default_rng(seed)
        d = tf.lognormal_diameters(rng, n, 8.0, 1.1, min_px=5.0)
        f = tf.render_field((size, size), diameters_px=d, touching=0.35, overlap=(0.0, 0.15), gap_px=1.0,
                            psf_sigma_px=0.8, seed=seed, **tf.CROWDED_LOOK)
        return f.image, f.truth
    touching = {"random 0 %": 0.0, "random 15 %": 0.15, "random 35 %": 0.35, "grid (best case)": 0.0}[scene]
    f = tf.crowded_field(seed, touching, size, placement="grid" if scene.startswith("grid") else "random")
    return f.image, f.truth


def scene_files(scene: str, size: int, fields: int, folder: Path, cache: Path | None, n: int | None = None):
    """Write the fields of a scene as TIFF files: (paths, truths, particle count)."""
    import tifffile

    folder.mkdir(parents=True, exist_ok=True)
    paths, truths, count = [], [], 0
    for k in range(fields):
        key = f"{scene.replace(' ', '_').replace('%', 'pc').replace('(', '').replace(')', '')}_{size}_{n or 0}_{k}"
        cached = cache / f"{key}.npz" if cache else None
        if cached is not None and cached.is_file():
            z = np.load(cached, allow_pickle=False)
            img = z["image"]
            truth = {c: z[c] for c in ("y_px", "x_px", "d_px", "is_dust", "edge", "partner", "overlap_px")}
        else:
            img, truth = render(scene, size, seed=11 + k, n=n)
            if cached is not None:
                cache.mkdir(parents=True, exist_ok=True)
                np.savez(cached, image=img, **truth)
        path = folder / f"{key}.tif"
        tifffile.imwrite(path, img)
        paths.append(path)
        truths.append(truth)
        count += int(np.sum(~truth["is_dust"]))
    return paths, truths, count


# ----------------------------------------------------------------------------- tools


#: CPU seconds (user + system) of each tool's whole process, per run: on a machine shared
#: with other users the wall time depends on the load; the CPU time much less
CPU: dict[str, list] = {"katimage": [], "ImageJ": [], "skimage": []}


def _children_cpu() -> float:
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_katimage(paths, out: Path):
    """Wall time of ``katimage measure`` on the files, and its detections per file."""
    exe = Path(sys.executable).with_name("katimage")
    cmd = [str(exe) if exe.exists() else "katimage", "measure", *map(str, paths), "--px-um", "1", "--csv", str(out)]
    c0 = _children_cpu()
    t0 = time.perf_counter()
    cp = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    CPU["katimage"].append(_children_cpu() - c0)
    if cp.returncode != 0 or not out.is_file():
        raise RuntimeError(f"katimage measure failed (exit {cp.returncode}): {cp.stderr.strip()[-400:]}")
    from katimage.table import read_csv

    t = read_csv(out)
    det = {}
    names = np.asarray(t["image"]).astype(str) if len(t) else np.zeros(0, str)
    for p in paths:
        sel = np.array([Path(n).stem == p.stem or n.startswith(p.stem) for n in names], bool)
        det[p.stem] = (np.asarray(t["y_um"], float)[sel] - 0.5, np.asarray(t["x_um"], float)[sel] - 0.5,
                       np.asarray(t["d_um"], float)[sel], np.asarray(t["edge"], bool)[sel])
    return wall, det


IJ_MACRO = """
// katimage benchmark: one ImageJ 1.x process over files. Argument: outdir|stack|file1|file2...
args = split(getArgument(), "|");
outdir = args[0]; stack = args[1];
setBatchMode(true);
setOption("BlackBackground", true);
run("Set Measurements...", "area centroid redirect=None decimal=4");
ms = 0;
for (i = 2; i < args.length; i++) {
  open(args[i]);
  name = getTitle();
  t0 = getTime();
  if (stack == "1") {
    run("Gaussian Blur...", "sigma=1 stack");
    run("Convert to Mask", "method=Otsu background=Light calculate black");
    run("Watershed", "stack");
    run("Analyze Particles...", "display clear stack");
  } else {
    run("Gaussian Blur...", "sigma=1");
    setAutoThreshold("Otsu dark");
    run("Convert to Mask");
    run("Watershed");
    run("Analyze Particles...", "display clear");
  }
  ms = ms + getTime() - t0;
  saveAs("Results", outdir + "/" + name + ".csv");
  close("*");
}
print("IJ_MS " + ms);
"""


def run_imagej(paths, outdir: Path, stack: bool = False):
    """(whole-process wall, macro time, detections per file) or None when ImageJ is missing."""
    from accuracy_vs_time import find_imagej

    cmd, why = find_imagej()
    if cmd is None:
        return None, why
    outdir.mkdir(parents=True, exist_ok=True)
    macro = outdir / "bench.ijm"
    macro.write_text(IJ_MACRO)
    arg = "|".join([str(outdir), "1" if stack else "0", *map(str, paths)])
    c0 = _children_cpu()
    t0 = time.perf_counter()
    cp = subprocess.run([*cmd, str(macro), arg], capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    CPU["ImageJ"].append(_children_cpu() - c0)  # java and Xvfb, waited for by xvfb-run
    ms = [ln for ln in (cp.stdout + cp.stderr).splitlines() if ln.startswith("IJ_MS")]
    if not ms:
        return None, f"ImageJ failed (exit {cp.returncode}): {(cp.stdout + cp.stderr).strip()[-400:]}"
    from katimage.table import read_csv

    det = {}
    for p in paths:
        res = outdir / f"{p.name}.csv"
        if not res.is_file():
            continue
        t = read_csv(res)
        if len(t) == 0:
            det[p.stem] = (np.zeros(0),) * 3 + (np.zeros(0, bool),)
            continue
        area = np.asarray(t["Area"], float)
        det[p.stem] = (np.asarray(t["Y"], float) - 0.5, np.asarray(t["X"], float) - 0.5, 2 * np.sqrt(area / np.pi),
                       np.zeros(len(t), bool))
    return (wall, float(ms[0].split()[1]) / 1e3, det), ""


def skimage_chain(img):
    """The plain scikit-image chain: (y, x, ECD) of each region."""
    from scipy import ndimage
    from skimage.feature import peak_local_max
    from skimage.filters import gaussian, threshold_otsu
    from skimage.measure import label, regionprops
    from skimage.segmentation import watershed

    sm = gaussian(img, sigma=1.0, preserve_range=True)
    mask = sm > threshold_otsu(sm)
    dist = ndimage.distance_transform_edt(mask)
    lab = label(mask)
    peaks = peak_local_max(dist, min_distance=5, labels=lab, exclude_border=False)
    markers = np.zeros(mask.shape, np.int32)
    markers[tuple(peaks.T)] = np.arange(1, len(peaks) + 1)
    ws = watershed(-dist, markers, mask=mask)
    props = regionprops(ws)
    return (np.array([p.centroid[0] for p in props]), np.array([p.centroid[1] for p in props]),
            np.array([p.equivalent_diameter_area for p in props]))


def _skimage_child(out: str, files: list[str]) -> None:
    import tifffile

    res = {}
    for f in files:
        y, x, d = skimage_chain(tifffile.imread(f))
        res[Path(f).stem] = [y.tolist(), x.tolist(), d.tolist()]
    Path(out).write_text(json.dumps(res))


def run_skimage(paths, out: Path):
    c0 = _children_cpu()
    t0 = time.perf_counter()
    cp = subprocess.run([sys.executable, __file__, "--skimage-child", str(out), *map(str, paths)],
                        capture_output=True, text=True)
    wall = time.perf_counter() - t0
    CPU["skimage"].append(_children_cpu() - c0)
    if cp.returncode != 0:
        raise RuntimeError(f"scikit-image chain failed: {cp.stderr.strip()[-400:]}")
    res = json.loads(out.read_text())
    return wall, {k: (np.array(v[0]), np.array(v[1]), np.array(v[2]), np.zeros(len(v[0]), bool)) for k, v in res.items()}


def accuracy(det: dict, paths, truths):
    """(median |ECD error|, recall, precision) pooled over the fields."""
    tf = _truth_fields()
    rel, matched, true, counted = [], 0, 0, 0
    for p, truth in zip(paths, truths):
        if p.stem not in det:
            continue
        y, x, d, edge = det[p.stem]
        m = tf.match_truth(truth, y, x, d, edge=edge)
        rel.append(m.rel_err)
        matched += len(m.truth_index)
        true += m.n_true
        counted += m.n_counted
    r = np.concatenate(rel) if rel else np.zeros(0)
    return (float(np.median(np.abs(r))) if r.size else float("nan"), matched / max(true, 1), matched / max(counted, 1))


# ----------------------------------------------------------------------------- memory, cost


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        return next(int(ln.split()[1]) for ln in fh if ln.startswith(key + ":"))


def _katimage_run(img):
    from katimage.segment import default_pipeline

    return default_pipeline().run(img, 1.0, keep_intermediates=False)


def _memory_child(tool: str, field: str) -> None:
    """In a fresh process: peak tracemalloc and peak-RSS growth of one tool on one image.

    ``ru_maxrss`` of a child starts at its parent's high-water mark (Linux keeps it across
    fork/exec), so the peak RSS is reset through ``/proc/self/clear_refs`` and read as
    ``VmHWM`` (growth over ``VmRSS`` before the run).
    """
    import tifffile

    fn = {"katimage": _katimage_run, "skimage": skimage_chain}[tool]
    img = tifffile.imread(field)
    fn(img[:256, :256])  # imports and first-call set-up outside the measurement
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")  # reset VmHWM to the current RSS
    rss0 = _status_kb("VmRSS")
    fn(img)  # RSS first, without tracemalloc's own bookkeeping
    rss = (_status_kb("VmHWM") - rss0) * 1024
    tracemalloc.start()
    fn(img)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(json.dumps({"tracemalloc": peak / img.nbytes, "rss": rss / img.nbytes}))


def peak_mem(tool: str, field: Path) -> dict:
    cp = subprocess.run([sys.executable, __file__, "--memory-child", tool, "--field", str(field)],
                        capture_output=True, text=True)
    if cp.returncode != 0:
        return {"error": cp.stderr.strip()[-300:]}
    return json.loads(cp.stdout.strip().splitlines()[-1])


def inprocess_time(img, repeats: int, *, cpu: bool = False):
    """Median wall time of the default pipeline on ``img``; with ``cpu``, ``(wall, process CPU)``."""
    times, cpus = [], []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        _katimage_run(img)
        times.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return (statistics.median(times), statistics.median(cpus)) if cpu else statistics.median(times)


# ----------------------------------------------------------------------------- main


def _katimage_version() -> str:
    import katimage

    try:
        rev = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    except OSError:
        rev = ""
    return f"{katimage.__version__} {rev}".strip()


def _med(xs):
    return statistics.median(xs) if xs else float("nan")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="3 runs on the acceptance scene, 1 elsewhere (scikit-image on the acceptance scene only)")
    ap.add_argument("--repeat", type=int, default=None, help="runs of each tool per scene (median reported; default 5)")
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--fields", type=int, default=2, help="fields per scene")
    ap.add_argument("--cache", type=Path, default=None, help="keep rendered fields here (npz)")
    ap.add_argument("--no-skimage", action="store_true")
    ap.add_argument("--no-iso", action="store_true")
    ap.add_argument("--memory-child", choices=("katimage", "skimage"), help=argparse.SUPPRESS)
    ap.add_argument("--field", help=argparse.SUPPRESS)
    ap.add_argument("--skimage-child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child:
        _memory_child(args.memory_child, args.field)
        return 0
    if args.skimage_child:
        _skimage_child(args.skimage_child[0], args.skimage_child[1:])
        return 0
    sys.path.insert(0, str(HERE))
    import cv2

    full = args.repeat or 5
    env = {k: os.environ.get(k, "unset") for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    print(f"threads: cv2 {cv2.getNumThreads()}, {env}, cpus {os.cpu_count()}, load {os.getloadavg()[0]:.1f}; "
          f"repeats {'quick (3 on ' + ACCEPTANCE + ', 1 elsewhere)' if args.quick else full}, "
          f"katimage {_katimage_version()}", flush=True)
    with tempfile.TemporaryDirectory(prefix="katimage-bench-seg-") as tmp:
        tmp = Path(tmp)
        # -- A: scenes x tools, whole process
        print("\n## Whole process, each tool on the fields of a scene (median of runs)\n")
        print(f"| scene | fields | particles | runs | katimage s | ImageJ s (macro s) | ImageJ / katimage | skimage s | skimage / katimage | "
              f"katimage particles/s | median abs ECD err % kat / IJ / sk | recall kat / IJ / sk |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        acc_field = None
        for scene in SCENES:
            t_sc = time.perf_counter()
            paths, truths, count = scene_files(scene, args.size, args.fields, tmp / scene.replace(" ", "_"), args.cache)
            if scene == ACCEPTANCE:
                acc_field = paths[0]
            reps = (3 if scene == ACCEPTANCE else 1) if args.quick else full
            for v in CPU.values():
                v.clear()
            tk, ti, tim, ts = [], [], [], []
            dk = di = ds = None
            ij_note = ""
            for r in range(reps):
                t, dk = run_katimage(paths, tmp / f"k_{r}.csv")
                tk.append(t)
                ij, why = run_imagej(paths, tmp / f"ij_{scene.replace(' ', '_')}_{r}")
                if ij is not None:
                    ti.append(ij[0])
                    tim.append(ij[1])
                    di = ij[2]
                else:
                    ij_note = why
                if not args.no_skimage and (scene == ACCEPTANCE or not args.quick):
                    t, ds = run_skimage(paths, tmp / f"s_{r}.json")
                    ts.append(t)
            k, i, s = _med(tk), _med(ti), _med(ts)
            ak = accuracy(dk, paths, truths)
            ai = accuracy(di, paths, truths) if di else (float("nan"),) * 3
            as_ = accuracy(ds, paths, truths) if ds else (float("nan"),) * 3
            f = lambda v, fmt: "—" if not np.isfinite(v) else format(v, fmt)  # noqa: E731
            print(f"| {scene} | {args.fields} x {args.size}^2 | {count} | {reps} | {k:.2f} | {f(i, '.2f')} ({f(_med(tim), '.2f')}) | "
                  f"{f(i / k, '.2f')} | {f(s, '.2f')} | {f(s / k, '.2f')} | {count / k:.0f} | "
                  f"{f(100 * ak[0], '.2f')} / {f(100 * ai[0], '.2f')} / {f(100 * as_[0], '.2f')} | "
                  f"{f(ak[1], '.3f')} / {f(ai[1], '.3f')} / {f(as_[1], '.3f')} |", flush=True)
            if ij_note:
                print(f"  ({ij_note})")
            print(f"  (scene {time.perf_counter() - t_sc:.0f} s, load {os.getloadavg()[0]:.1f}; katimage runs "
                  f"{', '.join(f'{x:.2f}' for x in tk)}; ImageJ {', '.join(f'{x:.2f}' for x in ti)}; "
                  f"skimage {', '.join(f'{x:.2f}' for x in ts)})", flush=True)
            ck, ci, cs = (_med(CPU[t]) for t in ("katimage", "ImageJ", "skimage"))
            print(f"  (CPU s, user + system, median: katimage {ck:.2f}, ImageJ {f(ci, '.2f')}, skimage {f(cs, '.2f')}; "
                  f"ImageJ / katimage {f(ci / ck, '.2f')}, skimage / katimage {f(cs / ck, '.2f')})", flush=True)
        # -- B: cost against particle count (in-process, katimage default pipeline)
        print(f"\n## katimage in-process time against particle count (one {args.size}^2 field, random, 35 % in pairs, "
              f"8 px; counts per 16.8 MP)\n")
        print("| particles / field | time s | us / particle | slope from previous, us / particle | CPU s | CPU slope, us / particle |")
        print("|---|---|---|---|---|---|")
        prev = None
        slopes, cpu_slopes = {}, {}
        for n in COUNTS:
            n_field = max(1, int(round(n * (args.size / 4096.0) ** 2)))  # n per 16.8 MP
            paths, _, count = scene_files("count", args.size, 1, tmp / "count", args.cache, n=n_field)
            import tifffile

            img = tifffile.imread(paths[0])
            _katimage_run(img[:256, :256])
            t, c = inprocess_time(img, 1 if args.quick else full, cpu=True)
            slope = cslope = ""
            if prev is not None:
                slopes[n] = (t - prev[1]) / (count - prev[0])
                cpu_slopes[n] = (c - prev[2]) / (count - prev[0])
                slope, cslope = f"{1e6 * slopes[n]:.1f}", f"{1e6 * cpu_slopes[n]:.1f}"
            print(f"| {count} | {t:.3f} | {1e6 * t / count:.1f} | {slope} | {c:.3f} | {cslope} |", flush=True)
            prev = (count, t, c)
        for what, sl in (("wall", slopes), ("CPU", cpu_slopes)):
            if 10_000 in sl and 100_000 in sl:
                r = sl[100_000] / sl[10_000]
                print(f"\n{what}: slope 1e4->1e5 / slope 1e3->1e4 = {r:.2f} (linear within 1.5x: "
                      f"{'yes' if 1 / 1.5 <= r <= 1.5 else 'no'})")
        # -- C: peak memory of one image
        if acc_field is not None:
            print(f"\n## Peak memory of one image ({ACCEPTANCE}, {args.size}^2 uint8), in units of the image's bytes\n")
            for tool in ("katimage",) + (() if args.no_skimage else ("skimage",)):
                m = peak_mem(tool, acc_field)
                print(f"- {tool}: " + (f"tracemalloc {m['tracemalloc']:.1f}x, RSS growth {m['rss']:.1f}x" if "rss" in m
                                       else m["error"]), flush=True)
        # -- D: ISO TR 19672 A.2 10 px stack
        if not args.no_iso:
            if not ISO_STACK.is_file():
                print(f"\nISO stack skipped: {ISO_STACK} not found")
            else:
                reps = 1 if args.quick else full
                tk, ti, tim = [], [], []
                for v in CPU.values():
                    v.clear()
                for r in range(reps):
                    t, dk = run_katimage([ISO_STACK], tmp / f"iso_{r}.csv")
                    tk.append(t)
                    ij, why = run_imagej([ISO_STACK], tmp / f"iso_ij_{r}", stack=True)
                    if ij is not None:
                        ti.append(ij[0])
                        tim.append(ij[1])
                        di = ij[2]
                # per-frame cost: the stack against one frame, in-process
                import tifffile

                frame = tifffile.imread(ISO_STACK, key=0)
                _katimage_run(frame[:256, :256])
                t1 = inprocess_time(frame, 3)
                k, i = _med(tk), _med(ti)
                d_k = dk[ISO_STACK.stem][2] if ISO_STACK.stem in dk else np.zeros(0)
                d_i = di[ISO_STACK.stem][2] if ti and ISO_STACK.stem in di else np.zeros(0)
                print(f"\n## ISO TR 19672 A.2 10 px, 100 frames 2048^2 (median of {reps} runs)\n")
                print("| tool | whole process s | macro s | tool / katimage | particles | median ECD px |")
                print("|---|---|---|---|---|---|")
                print(f"| katimage measure | {k:.2f} | | 1 | {d_k.size} | {np.median(d_k) if d_k.size else float('nan'):.3f} |")
                if ti:
                    print(f"| ImageJ stack macro | {i:.2f} | {_med(tim):.2f} | {i / k:.2f} | {d_i.size} | "
                          f"{np.median(d_i) if d_i.size else float('nan'):.3f} |")
                else:
                    print(f"ImageJ: {why}")
                if CPU["katimage"] and CPU["ImageJ"]:
                    print(f"\nCPU s (user + system), median: katimage {_med(CPU['katimage']):.2f}, ImageJ "
                          f"{_med(CPU['ImageJ']):.2f}: ImageJ / katimage {_med(CPU['ImageJ']) / _med(CPU['katimage']):.2f}")
                print(f"\nkatimage per frame: stack process {k / 100:.3f} s/frame (start-up included), one frame in-process "
                      f"{t1:.3f} s: ratio {k / 100 / t1:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
