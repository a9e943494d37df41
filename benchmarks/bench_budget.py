"""Coverage of Gamma's 90 % interval: d_C statistics only (before) vs the full budget (after).

Each seed simulates one KAT experiment (316L on UPVC, median Gamma 17.5 J/m2 with 10 %
scatter between particles, 1.4 m/s) whose *true* conditions differ from the nominal ones
the analyst uses:

- materials: every true E, nu, rho drawn uniformly in the class range that katimage's
  built-in material declares (the analyst uses the paper's Table 1 values);
- pixel size: the true size differs from the nominal by a uniform error of half-width
  sqrt(3) * 0.7 % (the analyst declares ``u_px_rel = 0.007``);
- sizing: every measured diameter carries the bias the project's accuracy table gives at
  that px/d plus a per-particle error of that table's size (``--px-um`` sets the px/d);
- velocity: the true velocity differs from the measured one by N(0, 0.02 m/s)
  (declared as ``sigma_velocity``).

The particles are drawn with numpy (tests/_budget_scenes.py) (lognormal powder, per-particle critical diameter
from Eq. 12 written out there with the paper's constant 1.0107, Eq. 4 likewise):
nothing of katimage.synth and nothing of katimage.physics makes the scene. katimage then
runs its real d_C detector (survival_fit, bootstrap/profile interval) on the measured
diameters, Eq. 12 at the nominal inputs, and :func:`katimage.dc.budget.attach_budget`.
Coverage counts how often each 90 % interval holds the true median Gamma.

What it assumes: the analyst's declared uncertainties describe the true errors' scale
(ranges for materials, u_px_rel, sigma_v), the errors are independent, the PSD after is a
truncation of the one before (no dust, no stuck particles), and the sizing error is the
table's. Image analysis itself is not simulated (see benchmarks/accuracy_vs_time.py).

Run: ``python benchmarks/bench_budget.py [--seeds 100] [--quick]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _budget_scenes import CV, GAMMA, one_seed  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--px-um", type=float, default=4.0, help="nominal pixel size [um] (4: about 12 px per d_C)")
    ap.add_argument("--quick", action="store_true", help="30 seeds")
    args = ap.parse_args(argv)
    n = 30 if args.quick else args.seeds
    t0 = time.perf_counter()
    cover_stat = cover_full = ok = 0
    errs, widths_stat, widths_full, doms = [], [], [], {}
    for seed in range(n):
        res = one_seed(seed, args.px_um)
        if res is None or res.budget is None:
            continue
        ok += 1
        lo, hi = res.gamma_interval_stat_J_m2
        cover_stat += lo <= GAMMA <= hi
        lo2, hi2 = res.gamma_interval_J_m2
        cover_full += lo2 <= GAMMA <= hi2
        errs.append(res.gamma_J_m2 / GAMMA - 1)
        widths_stat.append((hi - lo) / res.gamma_J_m2)
        widths_full.append((hi2 - lo2) / res.gamma_J_m2)
        doms[res.uncertainty["dominant"]] = doms.get(res.uncertainty["dominant"], 0) + 1
    dt = time.perf_counter() - t0
    print(f"# Gamma interval coverage, {n} seeds ({ok} with a d_C), 316L on UPVC, true median Gamma {GAMMA} J/m2, "
          f"CV {CV}, nominal px {args.px_um} um (~{47 / args.px_um:.0f} px per d_C), {dt:.0f} s")
    print(f"median |Gamma error| {100 * np.median(np.abs(errs)):.2f} %, worst {100 * np.max(np.abs(errs)):.2f} %")
    print(f"90 % interval, d_C statistics only (before): coverage {100 * cover_stat / ok:.0f} %, "
          f"median width {100 * np.median(widths_stat):.1f} % of Gamma")
    print(f"90 % expanded interval, full budget (after):  coverage {100 * cover_full / ok:.0f} %, "
          f"median width {100 * np.median(widths_full):.1f} % of Gamma")
    print(f"dominant term: {doms}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
