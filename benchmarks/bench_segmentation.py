"""Benchmark: katimage's default pipeline vs a plain scikit-image chain vs ImageJ 1.x.

One 4096 x 4096 uint8 field with about 5000 particles (exact-coverage disks from
katimage.synth.shapes, PSF blur sigma = 1 px, Gaussian noise) is measured by

- katimage: ``default_pipeline().run(..., keep_intermediates=False)``;
- (a) scikit-image: gaussian, threshold_otsu, distance_transform_edt, peak_local_max,
  watershed, regionprops;
- (b) ImageJ 1.x (``/usr/share/java/ij.jar`` under ``xvfb-run``): Gaussian Blur sigma=1,
  Otsu, Convert to Mask, Watershed, Analyze Particles. Its time is the macro's own
  (``getTime()`` around the processing, JVM start and file reading excluded) and the
  whole process wall time.

Wall times are measured in the same run on the same machine with every tool's default
threading (stated in the output); the Python tools are timed ``--repeat`` times,
interleaved, and the median is reported. Peak memory of the Python chains is measured in
a fresh subprocess per tool, by tracemalloc (numpy allocations, including arrays cv2
returns) and by the growth of ``ru_maxrss`` (everything, including cv2's internal
buffers), both relative to the image size.
Accuracy: median |relative ECD error| of the interior particles matched to the truth.

Usage: ``python benchmarks/bench_segmentation.py [--size 4096] [--out benchmarks/out]``
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np


def make_field(size: int, seed: int = 0):
    """uint8 field (bright disks on dark), truth (y, x, d) in px."""
    from scipy import ndimage

    from katimage.synth.shapes import ParticleSet, rasterize

    rng = np.random.default_rng(seed)
    pitch = size / 71.0
    n_side = int(size // pitch)
    g = (np.arange(n_side) + 0.5) * pitch
    y, x = np.meshgrid(g, g, indexing="ij")
    d = rng.uniform(12.0, 30.0, y.size)
    y = y.ravel() + rng.uniform(-0.15, 0.15, y.size) * pitch
    x = x.ravel() + rng.uniform(-0.15, 0.15, x.size) * pitch
    cov, _, _ = rasterize(ParticleSet(y, x, d), (size, size))
    cov = ndimage.gaussian_filter(cov, 1.0, truncate=5.0)
    img = 40.0 + 160.0 * cov + rng.normal(0, 4.0, cov.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8), (y, x, d)


def accuracy(cy, cx, ecd, truth, shape, tol=3.0):
    from scipy.spatial import cKDTree

    y, x, d = truth
    interior = (y - d / 2 > 2) & (x - d / 2 > 2) & (y + d / 2 < shape[0] - 2) & (x + d / 2 < shape[1] - 2)
    dist, idx = cKDTree(np.c_[cy, cx]).query(np.c_[y, x][interior])
    ok = dist < tol
    err = ecd[idx[ok]] / d[interior][ok] - 1.0
    return float(np.median(np.abs(err))), float(np.median(err)), int(ok.sum()), int(interior.sum())


def run_katimage(img):
    from katimage.segment import default_pipeline

    p = default_pipeline()
    t0 = time.perf_counter()
    res = p.run(img, 1.0, keep_intermediates=False)
    t = time.perf_counter() - t0
    tb = res.table
    return t, (tb["y_um"] - 0.5, tb["x_um"] - 0.5, tb["d_um"])


def run_skimage(img):
    from scipy import ndimage
    from skimage.feature import peak_local_max
    from skimage.filters import gaussian, threshold_otsu
    from skimage.measure import label, regionprops
    from skimage.segmentation import watershed

    t0 = time.perf_counter()
    sm = gaussian(img, sigma=1.0, preserve_range=True)
    mask = sm > threshold_otsu(sm)
    dist = ndimage.distance_transform_edt(mask)
    lab = label(mask)
    peaks = peak_local_max(dist, min_distance=5, labels=lab, exclude_border=False)
    markers = np.zeros(mask.shape, np.int32)
    markers[tuple(peaks.T)] = np.arange(1, len(peaks) + 1)
    ws = watershed(-dist, markers, mask=mask)
    props = regionprops(ws)
    cy = np.array([p.centroid[0] for p in props])
    cx = np.array([p.centroid[1] for p in props])
    ecd = np.array([p.equivalent_diameter_area for p in props])
    return time.perf_counter() - t0, (cy, cx, ecd)


MACRO = """
args = split(getArgument(), ",");
open(args[0]);
t0 = getTime();
run("Gaussian Blur...", "sigma=1");
setAutoThreshold("Otsu dark");
setOption("BlackBackground", true);
run("Convert to Mask");
run("Watershed");
run("Set Measurements...", "area centroid redirect=None decimal=4");
run("Analyze Particles...", "display clear");
t1 = getTime();
saveAs("Results", args[1]);
print("IJ_MS " + (t1 - t0));
"""


def run_imagej(img, tmp: Path):
    import tifffile

    jar = Path("/usr/share/java/ij.jar")
    if not jar.exists() or shutil.which("xvfb-run") is None:
        return None
    src = tmp / "field.tif"
    tifffile.imwrite(src, img)
    macro = tmp / "bench.ijm"
    macro.write_text(MACRO)
    out = tmp / "ij.csv"
    t0 = time.perf_counter()
    cp = subprocess.run(["xvfb-run", "-a", "java", "-jar", str(jar), "-batch", str(macro), f"{src},{out}"],
                        capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t0
    ms = [ln for ln in (cp.stdout + cp.stderr).splitlines() if ln.startswith("IJ_MS")]
    if not ms or not out.exists():
        print("ImageJ failed:", cp.stdout[-500:], cp.stderr[-500:])
        return None
    from katimage.table import read_csv

    t = read_csv(out)
    area = np.asarray(t["Area"], float)
    return float(ms[0].split()[1]) / 1e3, wall, (np.asarray(t["Y"], float) - 0.5, np.asarray(t["X"], float) - 0.5, 2 * np.sqrt(area / np.pi))


TOOLS = {"katimage": run_katimage, "skimage": run_skimage}


def _status_kb(key: str) -> int:
    with open("/proc/self/status") as fh:
        return next(int(ln.split()[1]) for ln in fh if ln.startswith(key + ":"))


def _memory_child(tool: str, field: str) -> None:
    """In a fresh process: peak tracemalloc and peak-RSS growth of one tool on the field.

    ``ru_maxrss`` of a child starts at its parent's high-water mark (Linux keeps it across
    fork/exec), so the peak RSS is reset through ``/proc/self/clear_refs`` and read as
    ``VmHWM`` (growth over ``VmRSS`` before the run).
    """
    import json
    import resource

    img = np.load(field)
    TOOLS[tool](img[:256, :256])  # imports and first-call set-up outside the measurement
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")  # reset VmHWM to the current RSS
        rss0 = _status_kb("VmRSS")
        hwm = lambda: _status_kb("VmHWM")  # noqa: E731
    except OSError:  # pragma: no cover - not Linux: ru_maxrss (may include the parent's peak)
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        hwm = lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # noqa: E731
    TOOLS[tool](img)  # RSS first, without tracemalloc's own bookkeeping
    rss = (hwm() - rss0) * 1024
    tracemalloc.start()
    TOOLS[tool](img)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    print(json.dumps({"tracemalloc": peak, "rss": rss}))


def peak_mem(tool: str, field: Path) -> dict:
    """{"tracemalloc": bytes, "rss": bytes} of ``tool`` measured in a subprocess."""
    import json
    import sys

    cp = subprocess.run([sys.executable, __file__, "--memory-child", tool, "--field", str(field)],
                        capture_output=True, text=True, check=True)
    return json.loads(cp.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=3, help="timed runs of each Python tool (median reported)")
    ap.add_argument("--memory-child", choices=sorted(TOOLS), help=argparse.SUPPRESS)
    ap.add_argument("--field", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.memory_child:
        _memory_child(args.memory_child, args.field)
        return
    import cv2

    env = {k: os.environ.get(k, "unset") for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    print(f"threads: cv2.getNumThreads() = {cv2.getNumThreads()}, {env}, os.cpu_count() = {os.cpu_count()}, "
          f"katimage measure stage: row strips in the calling thread + Feret/hull in 1 worker thread; ImageJ default (multi-threaded filters)")
    img, truth = make_field(args.size)
    print(f"field {img.shape} uint8, {truth[2].size} particles, d 12-30 px")
    run_katimage(img[:512, :512])  # warm-up (imports, registry)
    run_skimage(img[:512, :512])
    t_k, t_s = [], []
    for _ in range(args.repeat):  # interleaved, so that load from other users hits both
        t, k_res = run_katimage(img)
        t_k.append(t)
        t, s_res = run_skimage(img)
        t_s.append(t)
    t_k, t_s = float(np.median(t_k)), float(np.median(t_s))
    with tempfile.TemporaryDirectory() as tmp:
        field = Path(tmp) / "field.npy"
        np.save(field, img)
        mem = {tool: peak_mem(tool, field) for tool in TOOLS}
        ij = run_imagej(img, Path(tmp))
    rows = [("katimage default", t_k, mem["katimage"], accuracy(*k_res, truth, img.shape)),
            ("scikit-image chain", t_s, mem["skimage"], accuracy(*s_res, truth, img.shape))]
    print(f"{'tool':<20} {'time s':>8} {'x kat':>7} {'tracemalloc/img':>16} {'rss/img':>8} {'med|err|':>9} {'bias':>8} matched")
    for name, t, m, (mae, bias, nm, ni) in rows:
        print(f"{name:<20} {t:8.3f} {t / t_k:7.1f} {m['tracemalloc'] / img.nbytes:16.1f} {m['rss'] / img.nbytes:8.1f} "
              f"{mae:9.4f} {bias:+8.4f} {nm}/{ni}")
    if ij is not None:
        t_ij, wall_ij, ij_res = ij
        mae, bias, nm, ni = accuracy(*ij_res, truth, img.shape)
        print(f"{'ImageJ (macro)':<20} {t_ij:8.3f} {t_ij / t_k:7.1f} {'n/a':>16} {'n/a':>8} {mae:9.4f} {bias:+8.4f} {nm}/{ni}")
        print(f"{'ImageJ (process)':<20} {wall_ij:8.3f} {wall_ij / t_k:7.1f}   (JVM start + file read included)")


if __name__ == "__main__":
    main()
