"""Accuracy and coverage of the d_C estimators on synthetic KAT populations.

Populations from ``katimage.synth.kat`` (scene in ``tests/_dc_scenes.py``).
Run: ``python benchmarks/bench_dc.py [--seeds 20] [--fields same|other|both]``;
``--study N`` instead runs the coverage study of survival_fit's profile interval
(20 % scatter, same fields, N seeds from 100), one simulator layer at a time: ``ideal``
(the scene's diameters, labels drawn from the exact probit), ``truth`` (the simulator's
own sizes and fates), ``measured`` (particle tables: size noise, edge particles dropped,
ML weights, one-to-one matching) and ``detect`` (the full detector, floor test included).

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

from _dc_scenes import GAMMA, V, kat_case, scene  # noqa: E402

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


def coverage_study(seeds):
    import math

    import numpy as np
    from scipy.special import ndtr

    from katimage.dc import DcData, Sample, make_data
    from katimage.dc.model import fit_retention, profile_interval
    from katimage.synth.kat import kat_populations

    d_c, s = PAIR.dc_from_gamma(GAMMA, V) * 1e6, math.sqrt(math.log1p(0.2**2))

    def fit(d, kept, w=None):
        b = Sample(d, np.ones_like(d) if w is None else w, 1.0, name="before")
        m, th, nll = fit_retention(DcData(b, b.take(kept), retained=kept), floor_max=0.0)
        (lo, hi), _ = profile_interval(m, th, nll, 0, 0.9)
        return math.exp(th[0]), math.exp(lo), math.exp(hi)

    rows = {k: [] for k in ("ideal", "truth", "measured", "detect")}
    for seed in seeds:
        pops = kat_populations(scene(seed=seed, cv=0.2), seed=seed)
        rng = np.random.default_rng(seed + 555)
        rows["ideal"].append(fit(pops.d_um, rng.random(pops.d_um.size) < ndtr(-np.log(pops.d_um / d_c) / s)))
        rows["truth"].append(fit(pops.d_um, pops.stays("A")))
        data = make_data(*kat_case(seed, cv=0.2, same_fields=True)[:2], match=True)
        rows["measured"].append(fit(data.before.d_um, data.retained, data.before.weight))
        r = detect(data, pair=PAIR, v_m_s=V)
        rows["detect"].append((r.d_c_um, *r.d_c_interval_um))
    print(f"\n## coverage study: survival_fit profile interval, 20 % scatter, same fields, {len(seeds)} seeds")
    print(f"{'layer':10s} {'cover90':>8s} {'med err %':>9s} {'sd %':>6s} {'half-w %':>8s} {'half-w/sd':>9s}")
    for k, v in rows.items():
        est, lo, hi = np.array(v).T
        err = np.log(est / d_c)
        hw = float(np.median(np.log(hi / lo) / 2))
        print(f"{k:10s} {np.mean((lo <= d_c) & (d_c <= hi)):8.3f} {100 * np.median(err):+9.2f} {100 * err.std():6.2f} "
              f"{100 * hw:8.2f} {hw / err.std():9.2f}")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=20)
    p.add_argument("--fields", choices=("same", "other", "both"), default="both")
    p.add_argument("--study", type=int, default=0, metavar="N", help="Run the coverage study over N seeds instead.")
    args = p.parse_args(argv)
    if args.study:
        coverage_study(range(100, 100 + args.study))
        return
    seeds = range(args.seeds)
    for same in {"same": [True], "other": [False], "both": [True, False]}[args.fields]:
        scenario("zero Gamma scatter, ~1000 particles", seeds, same)
        scenario("20 % lognormal Gamma scatter", seeds, same, cv=0.2)
        nuisances(seeds, same)


if __name__ == "__main__":
    main()
