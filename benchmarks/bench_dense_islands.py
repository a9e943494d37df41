"""Dense monolayer islands: hexagonally packed, nearly equal spheres (a latex-like TEM field).

Islands of touching spheres whose blurred, thresholded mask is one solid blob (the gaps
between three spheres fill in) have no distance-transform maximum per sphere, and their
outline is nearly convex: the shape-driven split (``plugins/stages/split.py``) alone leaves
most islands in pieces of several spheres (seed 0: 948 detections for 1561 spheres, 193 of
them larger than 1.5 d). The split's core pass (``core_split``) re-cuts them at the grey-level
cores of the spheres. The scene is drawn by ``tests/_truth_fields.dense_islands`` with
numpy/scipy only (shares nothing with katimage): spheres of 20 px (CV 3 %), islands of 2-7
diameters' radius placed at random, 4 x 4 area sampling, thickness shading (transmission:
darker at the centre), Gaussian PSF 1.5 px, an illumination gradient and vignetting, shot
and read noise, 8 bits. Nothing is told to the pipeline but the pixel size.

Reported per seed: the interior spheres, recall and precision (``match_truth``), the
median and p95 of the matched spheres' |ECD error|, the number-weighted median diameter
of the detections counted (resolved, not on the edge) against the truth's, and the
detections larger than 1.5 diameters (pieces of several spheres).

Usage: ``python benchmarks/bench_dense_islands.py [--seeds 0 1] [--size 1536]``
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from _truth_fields import dense_islands, islands_truth, match_truth  # noqa: E402  (the independent renderer, not part of the package)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--size", type=int, default=1536)
    args = ap.parse_args(argv)
    from katimage.segment import default_pipeline

    print("| seed | interior spheres | recall | precision | median / p95 abs ECD error | x50 found / true [px] "
          "| x50 error | detections > 1.5 d |")
    print("|---|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        img, c, d, interior = dense_islands(seed, size=args.size)
        t = default_pipeline().run(img, 1.0, keep_intermediates=False).table
        ok = np.asarray(t["resolved"]) & ~np.asarray(t["edge"])
        dd = np.asarray(t["d_um"])[ok]
        m = match_truth(islands_truth(c, d, interior), np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5,
                        np.asarray(t["d_um"]), edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"]))
        a = 100 * np.abs(m.rel_err)
        x50, x50_true = float(np.median(dd)), float(np.median(d[interior]))
        print(f"| {seed} | {int(interior.sum())} | {m.recall:.3f} | {m.precision:.3f} | "
              f"{np.median(a):.2f} / {np.percentile(a, 95):.2f} % | {x50:.2f} / {x50_true:.2f} | "
              f"{100 * (x50 / x50_true - 1):+.1f} % | {int(np.sum(dd > 1.5 * x50_true))} |")

if __name__ == "__main__":
    main()
