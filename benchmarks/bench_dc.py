"""Accuracy and coverage of the d_C estimators on synthetic KAT populations.

Populations from ``katimage.synth.kat`` (scene in ``tests/_dc_scenes.py``).
Run: ``python benchmarks/bench_dc.py [--seeds 20] [--fields same|other|both]``.

For each scenario and estimator, over seeds: the median and worst relative error of
Gamma (against the median Gamma of the population), the coverage of the 90 % interval,
the recovered Gamma CV (survival_fit) and the shift caused by nuisances (dust specks in
the after set, 2 % of large particles that never detach). Time per detection is reported
as a ratio to ``removal_50`` in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _dc_scenes import V, kat_case  # noqa: E402

from katimage.dc import detect  # noqa: E402
from katimage.physics import ContactPair, material  # noqa: E402

PAIR = ContactPair(material("316L"), material("UPVC"))

ESTIMATORS = {
    "survival_fit": "survival_fit",
    "removal_50": {"use": "removal_50", "n_boot": 200},
    "largest_attached(k=5)": {"use": "largest_attached", "k": 5, "n_boot": 200},
    "largest_attached(k=1)": {"use": "largest_attached", "k": 1, "n_boot": 0},
}


def run_case(seed, same, est, **pop):
    b, a, truth = kat_case(seed, same_fields=same, **pop)
    t0 = time.perf_counter()
    r = detect(b, a, pair=PAIR, v_m_s=V, estimator=est, match=same, seed=seed)
    return r, truth, time.perf_counter() - t0


def scenario(name, seeds, same, **pop):
    print(f"\n## {name} ({'same fields, matched' if same else 'other fields, densities'}; {len(seeds)} seeds)")
    print(f"{'estimator':24s} {'ok':>3s} {'med|err|%':>9s} {'max|err|%':>9s} {'cover90':>8s} {'cv med':>7s} {'cv range':>13s} {'t/t_r50':>7s}")
    times = {}
    rows = {}
    for label, est in ESTIMATORS.items():
        errs, cover, cvs, ts = [], 0, [], []
        for seed in seeds:
            r, truth, dt = run_case(seed, same, est, **pop)
            ts.append(dt)
            if not r.ok:
                continue
            errs.append(abs(r.gamma_J_m2 / truth["gamma"] - 1) * 100)
            lo, hi = r.gamma_interval_J_m2 or (None, None)
            cover += int(lo is not None and hi is not None and lo <= truth["gamma"] <= hi)
            if r.gamma_cv is not None:
                cvs.append(r.gamma_cv)
        times[label] = statistics.mean(ts)
        rows[label] = (len(errs), errs, cover, cvs)
    for label, (n, errs, cover, cvs) in rows.items():
        med = statistics.median(errs) if errs else float("nan")
        mx = max(errs) if errs else float("nan")
        cvm = f"{statistics.median(cvs):.3f}" if cvs else "-"
        cvr = f"{min(cvs):.3f}-{max(cvs):.3f}" if cvs else "-"
        print(f"{label:24s} {n:3d} {med:9.2f} {mx:9.2f} {cover:4d}/{len(seeds):<3d} {cvm:>7s} {cvr:>13s} "
              f"{times[label] / times['removal_50']:7.2f}")


def nuisances(seeds, same):
    print(f"\n## nuisances: 1 dust speck per after field + 2 % of large particles stuck ({'same' if same else 'other'} fields)")
    print(f"{'estimator':24s} {'med shift %':>11s} {'max shift %':>11s}")
    for label, est in ESTIMATORS.items():
        shifts = []
        for seed in seeds:
            r0, _, _ = run_case(seed, same, est)
            r1, _, _ = run_case(seed, same, est, dust_per_field=1, stuck_fraction=0.02)
            if r0.ok and r1.ok:
                shifts.append(abs(r1.d_c_um / r0.d_c_um - 1) * 100)
        print(f"{label:24s} {statistics.median(shifts):11.2f} {max(shifts):11.2f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--fields", choices=("same", "other", "both"), default="both")
    args = p.parse_args(argv)
    seeds = range(args.seeds)
    for same in {"same": [True], "other": [False], "both": [True, False]}[args.fields]:
        scenario("zero Gamma scatter, ~1000 particles", seeds, same)
        scenario("20 % lognormal Gamma scatter", seeds, same, cv=0.2)
        nuisances(seeds, same)


if __name__ == "__main__":
    main()
