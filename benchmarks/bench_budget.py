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

The particles are drawn here with numpy (lognormal powder, per-particle critical diameter
from Eq. 12 written out in this file with the paper's constant 1.0107, Eq. 4 likewise):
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
import math
import sys
import time

import numpy as np

GAMMA = 17.5  # true median Gamma [J/m2]
CV = 0.10  # scatter of Gamma between particles
V = 1.4  # measured impact velocity [m/s]
SIGMA_V = 0.02
U_PX = 0.007
C_BARRIER = 1.0107  # the paper's printed T_crit / U_bar (Eq. 10), not katimage's computed one

# (rho, E, nu) nominal and class ranges, as the benchmark's own table (same literature as katimage's built-ins)
NOMINAL = {"particle": (7980.0, 2.11e11, 0.3), "substrate": (1440.0, 3.0e9, 0.3)}
RANGES = {"particle": ((7900.0, 8000.0), (1.93e11, 2.15e11), (0.27, 0.30)),
          "substrate": ((1300.0, 1450.0), (2.4e9, 4.1e9), (0.30, 0.40))}


def _K(E1, nu1, E2, nu2):
    return 4.0 / 3.0 / ((1 - nu1**2) / E1 + (1 - nu2**2) / E2)  # Eq. 4


def _dc_m(gamma, v, K, rho):
    """Eq. 12 inverted: d_C = 2 Gamma / (v^1.2 (8 K^2 rho^3 / (243 pi^2 c^3))^(1/5))."""
    return 2.0 * gamma / (v**1.2 * (8.0 * K**2 * rho**3 / (243.0 * math.pi**2 * C_BARRIER**3)) ** 0.2)


def _sizing_table(px_per_d):
    """Bias and median |error| [%] of the default pipeline (docs/accuracy_vs_time.md, standard scenes)."""
    pts = np.array([5, 7, 10, 15, 20, 40.0])
    bias = np.array([1.73, 0.49, 0.19, 0.09, 0.03, -0.02])
    mae = np.array([2.04, 0.87, 0.48, 0.19, 0.12, 0.05])
    x = math.log(px_per_d)
    return float(np.interp(x, np.log(pts), bias)) / 100, float(np.interp(x, np.log(pts), mae)) / 100


def one_seed(seed: int, px_um: float, n_particles: int = 1500):
    from katimage.dc import Sample, detect
    from katimage.dc.budget import attach_budget
    from katimage.physics import ContactPair, material

    rng = np.random.default_rng(seed)
    true = {role: [rng.uniform(*r) for r in RANGES[role]] for role in RANGES}
    rho_t, E1_t, nu1_t = true["particle"]
    _, E2_t, nu2_t = true["substrate"]
    K_t = _K(E1_t, nu1_t, E2_t, nu2_t)
    v_t = V + rng.normal(0.0, SIGMA_V)
    px_true = px_um * (1 + rng.uniform(-1, 1) * math.sqrt(3) * U_PX)
    d_true = rng.lognormal(math.log(42.0), math.log(1.35), n_particles)
    d_true = d_true[(d_true > 15) & (d_true < 90)]
    s = math.sqrt(math.log(1 + CV * CV))
    g_i = GAMMA * np.exp(s * rng.standard_normal(d_true.size))
    stays = d_true * 1e-6 < _dc_m(g_i, v_t, K_t, rho_t)
    bias, mae = _sizing_table(47.0 / px_um)
    sd = mae / 0.6745  # median |N(0, sd)| = 0.6745 sd

    def measure(d):
        return d * (1 + bias) * (1 + sd * rng.standard_normal(d.size)) * px_um / px_true

    area = 10.0
    before = Sample(measure(d_true), np.ones(d_true.size), area, name="before")
    d_after = measure(d_true[stays])
    after = Sample(d_after, np.ones(d_after.size), area, name="after")
    pair = ContactPair(material("316L"), material("UPVC"))
    res = detect(before, after, pair=pair, v_m_s=V, sigma_v_m_s=SIGMA_V, seed=seed)
    if not res.ok:
        return None
    attach_budget(res, pair, u_px_rel=U_PX, px_per_d=res.d_c_um / px_um, n_mc=2000, seed=seed)
    return res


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
