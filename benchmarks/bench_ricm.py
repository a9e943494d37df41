"""Accuracy and cost of the RICM edge methods on independently rendered contacts.

Contacts come from ``tests/_ricm_truth.py`` (shares nothing with katimage.ricm or
katimage.synth: 2-D supersampled field, s/p Fresnel over the illumination cone, 2-D PSF
convolution before the pixels, Poisson + read noise, 12 bit, a 316L index other than
katimage's). a0, R, the PSF sigma and the sub-pixel centre are drawn at random. Every
method is given what a user knows (pixel size, optics, materials, R) and finds the centre
itself (``measure_contacts``: detection, then the method).

Methods: ``first_ring``, ``threshold_area``, ``jkr_fit`` told the true PSF, ``jkr_fit`` with
the PSF estimated from the contact. Per case and method: median, 95th percentile and
median signed |a0 error|, contacts given a number, "not resolvable" among the resolvable
ones (true a0 / r1 >= 0.5), time per contact; for the estimated PSF: |PSF error| where
a0 / r1 >= 1, the coverage of the contact table's 90 % interval (``a0_p05_um`` ..
``a0_p95_um``) and of a0 +- k a0_err_um (k = 1, 1.645, 1.96).

``--baseline REF`` times today's ``jkr_fit`` at git ``REF`` (PSF given) on the same
contacts, in a subprocess, for the cost ratio.

Run: ``python benchmarks/bench_ricm.py [--n 25] [--quick] [--baseline GITREF]``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from _ricm_truth import random_contact  # noqa: E402

CASES = {
    "glass 0.1 um/px": dict(px_um=0.1, a0_um=(1.5, 6.0), R_um=(15.0, 35.0), sphere="glass"),
    "316L 0.1 um/px": dict(px_um=0.1, a0_um=(1.5, 6.0), R_um=(15.0, 35.0), sphere="316L"),
    "glass 0.3-1 um/px": dict(px_um=(0.3, 1.0), a0_um=(1.5, 6.0), R_um=(15.0, 35.0), sphere="glass"),
    "paper optics 0.93 um/px, a0 3-4 um": dict(px_um=0.93, a0_um=(3.0, 4.0), R_um=(20.0, 26.0), sphere="glass"),
}
METHODS = ("first_ring", "threshold_area", "jkr_fit, PSF known", "jkr_fit, PSF estimated")
PSF_UM = (0.15, 0.5)


def optics_for(sphere: str):
    from katimage.ricm.optics import Optics

    return Optics(n_sphere="316L", n_substrate=1.54) if sphere == "316L" else Optics()


def contacts(case: dict, n: int, seed: int):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        px = float(rng.uniform(*case["px_um"])) if np.ndim(case["px_um"]) else case["px_um"]
        img, truth = random_contact(rng, px_um=px, a0_um=case["a0_um"], R_um=case["R_um"], psf_um=PSF_UM,
                                    sphere=case["sphere"])
        out.append((img, truth))
    return out


def spec(method: str, truth: dict):
    if method == "jkr_fit, PSF known":
        return {"use": "jkr_fit", "psf_sigma_um": truth["psf_sigma_um"]}
    if method == "jkr_fit, PSF estimated":
        return {"use": "jkr_fit"}
    return {"use": method}


def run_case(case: dict, n: int, seed: int, methods=METHODS) -> dict:
    from katimage.ricm.measure import measure_contacts
    from katimage.ricm.optics import first_ring_radius_um

    optics = optics_for(case["sphere"])
    rows = {m: [] for m in methods}
    for img, truth in contacts(case, n, seed):
        r1 = float(first_ring_radius_um(truth["R_um"], optics))
        for m in methods:
            t0 = time.perf_counter()
            t = measure_contacts(img, truth["px_um"], R_um=truth["R_um"], optics=optics, method=spec(m, truth),
                                 max_contacts=1)
            dt = time.perf_counter() - t0
            st = str(t["status"][0]) if len(t) else "not resolvable: not detected"
            a0 = float(t["a0_um"][0]) if len(t) else 0.0
            rows[m].append(dict(a0_true=truth["a0_um"], ratio=truth["a0_um"] / r1, status=st, a0=a0,
                                err_um=float(t["a0_err_um"][0]) if len(t) else 0.0, t=dt,
                                lo=float(t["a0_p05_um"][0]) if len(t) else 0.0,
                                hi=float(t["a0_p95_um"][0]) if len(t) else 0.0,
                                psf_true=truth["psf_sigma_um"],
                                psf=float(t["psf_sigma_um"][0]) if len(t) else 0.0))
    return rows


def stats(rows: list[dict]) -> dict:
    got = [r for r in rows if not r["status"].startswith("not resolvable") and r["a0"] > 0]
    e = np.array([r["a0"] / r["a0_true"] - 1 for r in got])
    resolvable = [r for r in rows if r["ratio"] >= 0.5]
    unres = sum(1 for r in resolvable if r["status"].startswith("not resolvable"))
    out = dict(n=len(rows), given=len(got), ok=sum(1 for r in rows if r["status"] == "ok"),
               median_abs=float(np.median(np.abs(e))) if len(e) else math.nan,
               p95_abs=float(np.percentile(np.abs(e), 95)) if len(e) else math.nan,
               bias=float(np.median(e)) if len(e) else math.nan,
               unresolved_of_resolvable=(unres, len(resolvable)),
               t_median_s=float(np.median([r["t"] for r in rows])))
    big = [r for r in got if r["ratio"] >= 1 and r["psf"] > 0]
    if big:
        pe = np.array([abs(r["psf"] / r["psf_true"] - 1) for r in big])
        out["psf_err_median"] = float(np.median(pe))
        out["psf_within_20pct"] = float(np.mean(pe <= 0.2))
    z = np.array([abs(r["a0"] - r["a0_true"]) / r["err_um"] for r in got if r["err_um"] > 0])
    if len(z):
        out["coverage"] = {k: float(np.mean(z <= k)) for k in (1.0, 1.645, 1.96)}
        # the table's own interval (a0_p05_um .. a0_p95_um)
        out["interval_coverage"] = float(np.mean([r["lo"] <= r["a0_true"] <= r["hi"] for r in got if r["err_um"] > 0]))
    return out


BASELINE_SCRIPT = r"""
import importlib.util, json, sys, time, numpy as np
base = sys.argv[1]
sys.path.insert(0, base)
import katimage
spec = importlib.util.spec_from_file_location("katimage.plugins", base + "/plugins/__init__.py",
                                              submodule_search_locations=[base + "/plugins"])
mod = importlib.util.module_from_spec(spec); sys.modules["katimage.plugins"] = mod; spec.loader.exec_module(mod)
from katimage.ricm.measure import measure_contacts
from katimage.ricm.optics import Optics
cases = json.load(open(sys.argv[2]))
out = []
for c in cases:
    img = np.load(c["npy"])
    opt = Optics(n_sphere="316L", n_substrate=1.54) if c["sphere"] == "316L" else Optics()
    t0 = time.perf_counter()
    measure_contacts(img, c["px_um"], R_um=c["R_um"], optics=opt, max_contacts=1,
                     method={"use": "jkr_fit", "psf_sigma_um": c["psf_sigma_um"]})
    out.append(time.perf_counter() - t0)
print(json.dumps(out))
"""


def baseline_times(ref: str, items: list) -> list[float]:
    """Time of jkr_fit (PSF given) at git ``ref`` on the same contacts, in a subprocess."""
    with tempfile.TemporaryDirectory(prefix="katimage-ricm-base-") as tmp:
        tmp = Path(tmp)
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "katimage", "plugins"], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(tmp)], input=arch, check=True)
        cases = []
        for k, (img, truth, sphere) in enumerate(items):
            p = tmp / f"c{k}.npy"
            np.save(p, img)
            cases.append(dict(npy=str(p), px_um=truth["px_um"], R_um=truth["R_um"], sphere=sphere,
                              psf_sigma_um=truth["psf_sigma_um"]))
        (tmp / "cases.json").write_text(json.dumps(cases))
        (tmp / "run.py").write_text(BASELINE_SCRIPT)
        res = subprocess.run([sys.executable, str(tmp / "run.py"), str(tmp), str(tmp / "cases.json")], check=True,
                             capture_output=True, text=True, cwd=tmp)
        return json.loads(res.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=25, help="contacts per case (4 cases: --n 25 gives 100 contacts)")
    ap.add_argument("--quick", action="store_true", help="4 contacts per case")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--baseline", metavar="GITREF", help="time today's jkr_fit (PSF given) at this git ref too")
    ap.add_argument("--json", type=Path, help="write the figures as JSON")
    ap.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS), metavar="M",
                    help="methods to run (default all; quote names with spaces)")
    args = ap.parse_args(argv)
    n = 4 if args.quick else args.n
    report, all_est = {}, []
    for k, (name, case) in enumerate(CASES.items()):
        rows = run_case(case, n, args.seed + 1000 * k, args.methods)
        report[name] = {m: stats(rows[m]) for m in args.methods}
        all_est += rows.get("jkr_fit, PSF estimated", [])
        print(f"{name}  ({n} contacts, PSF sigma {PSF_UM[0]}-{PSF_UM[1]} um, centre detected)", flush=True)
        for m in args.methods:
            s = report[name][m]
            u, nr = s["unresolved_of_resolvable"]
            extra = ""
            if "psf_err_median" in s:
                extra += f"  PSF |err| median {100 * s['psf_err_median']:.1f} % (within 20 %: {100 * s['psf_within_20pct']:.0f} %)"
            if "coverage" in s:
                extra += "  cover " + "/".join(f"{100 * v:.0f}" for v in s["coverage"].values()) + " %"
            print(f"  {m:24s} given {s['given']:3d}/{s['n']} (ok {s['ok']:3d})  median|err| {100 * s['median_abs']:6.2f} %  "
                  f"p95 {100 * s['p95_abs']:6.2f} %  bias {100 * s['bias']:+6.2f} %  not resolvable {u}/{nr}  "
                  f"{s['t_median_s']:.2f} s/contact{extra}", flush=True)
    tot = stats(all_est) if all_est else {"given": 0, "n": 0}
    report["all, PSF estimated"] = tot
    from katimage.ricm.measure import A0_INTERVAL_LEVEL

    print(f"all cases, jkr_fit PSF estimated: {tot['given']}/{tot['n']} given; the table's "
          f"{100 * A0_INTERVAL_LEVEL:.0f} % interval (a0_p05_um..a0_p95_um) covers "
          f"{100 * tot.get('interval_coverage', math.nan):.0f} %; a0 +- k a0_err_um covers "
          + ", ".join(f"k = {k}: {100 * v:.0f} %" for k, v in tot.get("coverage", {}).items()))
    if args.baseline:
        rng_items = []
        for k, (name, case) in enumerate(CASES.items()):
            for img, truth in contacts(case, min(n, 4), args.seed + 1000 * k):
                rng_items.append((img, truth, case["sphere"]))
        tb = baseline_times(args.baseline, rng_items)
        from katimage.ricm.measure import measure_contacts

        tn = {"known": [], "estimated": []}
        for img, truth, sphere in rng_items:
            for key, sp in (("known", {"use": "jkr_fit", "psf_sigma_um": truth["psf_sigma_um"]}),
                            ("estimated", {"use": "jkr_fit"})):
                t0 = time.perf_counter()
                measure_contacts(img, truth["px_um"], R_um=truth["R_um"], optics=optics_for(sphere), method=sp,
                                 max_contacts=1)
                tn[key].append(time.perf_counter() - t0)
        report["cost"] = {"baseline_ref": args.baseline, "baseline_s": float(np.median(tb)),
                          "known_s": float(np.median(tn["known"])), "estimated_s": float(np.median(tn["estimated"]))}
        c = report["cost"]
        print(f"cost per contact (median of {len(tb)}): jkr_fit at {args.baseline} (PSF given) {c['baseline_s']:.2f} s; "
              f"now PSF given {c['known_s']:.2f} s ({c['known_s'] / c['baseline_s']:.2f}x), PSF estimated "
              f"{c['estimated_s']:.2f} s ({c['estimated_s'] / c['baseline_s']:.2f}x)")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
