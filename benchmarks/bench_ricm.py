"""Accuracy of the RICM edge methods on synthetic contacts with exact truth.

Cases (issue 6 acceptance): dielectric sphere at 0.1 um/px (a0 2-6 um, R 15-35 um,
PSF blur, shot noise, 12 bit), the paper's 0.93 um/px with a0 3-4 um, and a 316L sphere
on UPVC at 0.1 um/px. For every method: median and 95th percentile of |a0 error|, the
median signed error (bias) and the fraction of contacts given a number; plus the time
per jkr_fit contact. Run: ``python benchmarks/bench_ricm.py [--n 12]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from katimage.registry import create
from katimage.ricm.measure import measure_contact, window_radius_um
from katimage.ricm.optics import Optics
from katimage.synth.ricm import RicmScene, render

CASES = {
    "dielectric 0.1 um/px": dict(px=0.1, a0=(2.0, 6.0), R=(15.0, 35.0), optics=Optics(), blur_um=0.2),
    "dielectric 0.93 um/px": dict(px=0.93, a0=(3.0, 4.0), R=(20.0, 26.0), optics=Optics(), blur_um=0.0),
    # the paper's optics with the PSF given: an optical PSF (on the intensity, before the
    # pixels), not the pixel-image 'blur' effect, which differs from it at sigma ~ 1 px
    "dielectric 0.93 um/px, PSF 0.4 um": dict(px=0.93, a0=(3.0, 4.0), R=(20.0, 26.0), optics=Optics(), blur_um=0.0,
                                              psf_um=0.4),
    "316L on glass 0.93 um/px, PSF 0.4 um": dict(px=0.93, a0=(3.0, 4.0), R=(20.0, 26.0), optics=Optics(n_sphere="316L"),
                                                 blur_um=0.0, psf_um=0.4),
    "316L on UPVC 0.1 um/px": dict(px=0.1, a0=(2.5, 5.0), R=(18.0, 30.0), optics=Optics(n_sphere="316L", n_substrate=1.54),
                                   blur_um=0.2),
}
METHODS = ("jkr_fit", "first_ring", "threshold_area")


def run_case(case: dict, n: int, seed: int) -> dict:
    rng = np.random.default_rng(seed)
    errs = {m: [] for m in METHODS}
    given = {m: 0 for m in METHODS}
    t_fit = 0.0
    for k in range(n):
        a0, R = rng.uniform(*case["a0"]), rng.uniform(*case["R"])
        L = 2 * window_radius_um(R, 8.0) + 4
        npx = int(L / case["px"])
        eff = ([{"use": "blur", "sigma_px": case["blur_um"] / case["px"]}] if case["blur_um"] else []) + [
            {"use": "shot_noise", "photons": 2000.0}, {"use": "bit_depth", "bits": 12}]
        cy, cx = npx * case["px"] / 2 + rng.uniform(-0.5, 0.5, 2) * case["px"]
        sc = RicmScene(shape_px=(npx, npx), px_um=case["px"], seed=seed + k, optics=case["optics"], effects=eff,
                       psf_sigma_um=case.get("psf_um", 0.0),
                       contacts=[dict(y_um=float(cy), x_um=float(cx), R_um=float(R), a0_um=float(a0))])
        img, truth = render(sc)
        for m in METHODS:
            spec = {"use": m, "psf_sigma_um": case["blur_um"] + case.get("psf_um", 0.0)} if m == "jkr_fit" else m
            t0 = time.perf_counter()
            res, _, _ = measure_contact(img, (truth["y_px"][0], truth["x_px"][0]), case["px"], R_um=R,
                                        optics=case["optics"], method=create("edge_method", spec))
            if m == "jkr_fit":
                t_fit += time.perf_counter() - t0
            if res.resolved:
                given[m] += 1
                errs[m].append(res.a0_um / a0 - 1)
    out = {}
    for m in METHODS:
        e = np.array(errs[m])
        out[m] = dict(n=given[m], median_abs=float(np.median(np.abs(e))) if len(e) else np.nan,
                      p95_abs=float(np.percentile(np.abs(e), 95)) if len(e) else np.nan,
                      bias=float(np.median(e)) if len(e) else np.nan)
    out["t_fit_s"] = t_fit / n
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=12, help="contacts per case")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    for name, case in CASES.items():
        r = run_case(case, args.n, args.seed)
        print(f"{name}  (jkr_fit {r['t_fit_s']:.2f} s/contact)")
        for m in METHODS:
            s = r[m]
            print(f"  {m:15s} n={s['n']:3d}/{args.n}  median|err| {100 * s['median_abs']:6.2f} %  "
                  f"p95|err| {100 * s['p95_abs']:6.2f} %  bias {100 * s['bias']:+6.2f} %")


if __name__ == "__main__":
    main()
