"""Synthetic KAT runs with known material, pixel-size, sizing and velocity errors (issue 19).

Drawn with numpy only: a lognormal powder, per-particle critical diameters from Eq. 12
written out here with the paper's printed constant 1.0107 and Eq. 4 likewise; nothing of
katimage.synth or katimage.physics makes the scene. Used by tests/test_budget.py and
benchmarks/bench_budget.py (see its docstring for what the simulation assumes).
"""

from __future__ import annotations

import math

import numpy as np

GAMMA = 17.5  # true median Gamma [J/m2]
CV = 0.10  # scatter of Gamma between particles
V = 1.4  # measured impact velocity [m/s]
SIGMA_V = 0.02
U_PX = 0.007
C_BARRIER = 1.0107  # the paper's printed T_crit / U_bar (Eq. 10), not katimage's computed one

# (rho, E, nu) class ranges, the scenes' own table (the literature katimage's built-ins cite)
RANGES = {"particle": ((7900.0, 8000.0), (1.93e11, 2.15e11), (0.27, 0.30)),
          "substrate": ((1300.0, 1450.0), (2.4e9, 4.1e9), (0.30, 0.40))}


def _K(E1, nu1, E2, nu2):
    return 4.0 / 3.0 / ((1 - nu1**2) / E1 + (1 - nu2**2) / E2)  # Eq. 4


def _dc_m(gamma, v, K, rho):
    """Eq. 12 inverted: d_C = 2 Gamma / (v^1.2 (8 K^2 rho^3 / (243 pi^2 c^3))^(1/5))."""
    return 2.0 * gamma / (v**1.2 * (8.0 * K**2 * rho**3 / (243.0 * math.pi**2 * C_BARRIER**3)) ** 0.2)


def _sizing_table(px_per_d):
    """Bias and median |error| (fractions) the drawn diameters carry at each px/d: the default
    pipeline's on the realistic independent scenes as docs/accuracy_vs_time.md gave them when
    this scene was written (commit bd7a570, "default pipeline | realistic" rows), 2-6 x
    today's: a harder case for the budget than the sizing it now has
    (katimage.physics.uncertainty.SIZING_ACCURACY)."""
    pts = np.log([5, 7, 10, 15, 20, 40.0])
    bias = np.array([6.53, 2.85, -0.17, 0.59, -1.83, 0.36])
    mae = np.array([7.35, 4.67, 4.43, 4.87, 3.57, 5.26])
    x = np.log(px_per_d)
    return np.interp(x, pts, bias) / 100, np.interp(x, pts, mae) / 100


def draw_run(seed: int, px_um: float, *, gamma: float = GAMMA, v_m_s: float = V, n_particles: int = 1500,
             true_materials=None, px_true_um=None):
    """(before Sample, after Sample, truth dict) of one run; the truth is drawn unless given."""
    from katimage.dc import Sample

    rng = np.random.default_rng(seed)
    true = true_materials or {role: [rng.uniform(*r) for r in RANGES[role]] for role in RANGES}
    rho_t, E1_t, nu1_t = true["particle"]
    _, E2_t, nu2_t = true["substrate"]
    K_t = _K(E1_t, nu1_t, E2_t, nu2_t)
    v_t = v_m_s + rng.normal(0.0, SIGMA_V)
    px_true = px_true_um or px_um * (1 + rng.uniform(-1, 1) * math.sqrt(3) * U_PX)
    d_true = rng.lognormal(math.log(42.0), math.log(1.35), n_particles)
    d_true = d_true[(d_true > 15) & (d_true < 90)]
    s = math.sqrt(math.log(1 + CV * CV))
    g_i = gamma * np.exp(s * rng.standard_normal(d_true.size))
    stays = d_true * 1e-6 < _dc_m(g_i, v_t, K_t, rho_t)
    def measure(d):
        bias, mae = _sizing_table(d / px_true)  # the particle's own px/d
        sd = mae / 0.6745  # median |N(0, sd)| = 0.6745 sd
        return d * (1 + bias) * (1 + sd * rng.standard_normal(d.size)) * px_um / px_true

    area = 10.0
    before = Sample(measure(d_true), np.ones(d_true.size), area, name="before")
    d_after = measure(d_true[stays])
    after = Sample(d_after, np.ones(d_after.size), area, name="after")
    return before, after, {"materials": true, "px_true_um": px_true, "v_true_m_s": v_t, "gamma_J_m2": gamma}


def one_seed(seed: int, px_um: float, *, gamma: float = GAMMA, v_m_s: float = V, label: str = "", **kw):
    """One run through katimage's detector and budget: the DcResult (None without a d_C)."""
    from katimage.dc import detect
    from katimage.dc.budget import attach_budget
    from katimage.physics import ContactPair, material

    before, after, _ = draw_run(seed, px_um, gamma=gamma, v_m_s=v_m_s, **kw)
    pair = ContactPair(material("316L"), material("UPVC"))
    res = detect(before, after, pair=pair, v_m_s=v_m_s, sigma_v_m_s=SIGMA_V, seed=seed, label=label)
    if not res.ok:
        return None
    attach_budget(res, pair, u_px_rel=U_PX, px_per_d=res.d_c_um / px_um, n_mc=2000, seed=seed)
    return res
