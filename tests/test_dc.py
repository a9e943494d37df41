"""The truncation detector (katimage.dc): accuracy, coverage, robustness, verdicts, API."""

from __future__ import annotations

import json
import math
import statistics

import numpy as np
import pytest

from _dc_scenes import GAMMA, V, kat_case
from katimage.dc import (
    DcData,
    Estimator,
    Sample,
    detect,
    detect_impacts,
    gamma_distribution,
    make_data,
    match_fields,
    plot_dc,
    sample_from_table,
)
from katimage.errors import ConfigError, InputError
from katimage.physics import ContactPair, material
from katimage.registry import available, create
from katimage.table import Table

PAIR = ContactPair(material("316L"), material("UPVC"))
FAST_R50 = {"use": "removal_50", "n_boot": 60}
FAST_LA = {"use": "largest_attached", "n_boot": 60}


def rel_err(r, truth=GAMMA):
    return abs(r.gamma_J_m2 / truth - 1)


# --- accuracy: zero scatter ----------------------------------------------------------

@pytest.mark.parametrize("same", [False, True], ids=["other_fields", "same_fields"])
def test_zero_scatter_gamma_within_2_percent(same):
    b, a, truth = kat_case(3, same_fields=same)
    assert 900 < len(b) < 1100
    # 10 px per diameter at the cut or better
    assert truth["d_c_um"] / b["px_um"][0] >= 10
    out = {}
    for est in ("survival_fit", FAST_R50, FAST_LA):
        r = detect(b, a, pair=PAIR, v_m_s=V, estimator=est, match=same)
        assert r.status == "ok", r.reason
        out[r.estimator] = r
    assert rel_err(out["survival_fit"]) <= 0.02
    assert rel_err(out["removal_50"]) <= 0.02
    # largest_attached (k = 5) is reported beside: close for a sharp cut, biased low
    assert rel_err(out["largest_attached"]) <= 0.03
    assert out["largest_attached"].d_c_um <= truth["d_c_um"] * 1.01
    # a sharp cut: the spread sits at its lower bound (the ~1 % size noise)
    assert out["survival_fit"].gamma_cv < 0.03


def test_sharp_cut_without_noise_is_stable():
    """s -> 0: the fit stays finite (no RuntimeWarning, which pytest turns into an error)."""
    b, a, truth = kat_case(5, d_rel_sd=0.0, same_fields=True)
    r = detect(b, a, pair=PAIR, v_m_s=V, match=True)
    assert r.ok and rel_err(r) < 0.01
    assert r.diagnostics["spread_at_lower_bound"]
    lo, hi = r.d_c_interval_um
    assert lo <= r.d_c_um <= hi and hi / lo < 1.05


# --- accuracy: 20 % lognormal scatter over 20 seeds ------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("same", [True, False], ids=["same_fields", "other_fields"])
def test_scatter_coverage_and_cv(same):
    errs, cover, cvs = [], 0, []
    for seed in range(20):
        b, a, truth = kat_case(100 + seed, cv=0.2, same_fields=same)
        r = detect(b, a, pair=PAIR, v_m_s=V, match=same)
        assert r.ok, r.reason
        errs.append(rel_err(r))
        lo, hi = r.gamma_interval_J_m2
        cover += lo <= GAMMA <= hi
        cvs.append(r.gamma_cv)
        assert set(r.gamma_quantiles_J_m2) >= {"q05", "q50", "q95"}
    assert cover >= 16, cover
    assert statistics.median(errs) <= 0.05, statistics.median(errs)
    within = [1 / 1.5 <= cv / 0.2 <= 1.5 for cv in cvs]
    assert sum(within) >= 16, cvs
    assert 1 / 1.5 <= statistics.median(cvs) / 0.2 <= 1.5


def test_removal_50_median_under_scatter():
    errs = []
    for seed in range(6):
        b, a, _ = kat_case(200 + seed, cv=0.2, same_fields=True)
        r = detect(b, a, pair=PAIR, v_m_s=V, estimator=FAST_R50, match=True)
        errs.append(rel_err(r))
    assert statistics.median(errs) <= 0.05


# --- robustness to nuisances -------------------------------------------------------------

@pytest.mark.parametrize("same", [False, True], ids=["other_fields", "same_fields"])
def test_nuisances_move_robust_estimators_little_and_break_the_naive_rule(same):
    """Dust specks after the impact and 2 % of large particles that never detach.

    The paper's literal rule (the single largest attached particle) jumps to one of the
    stuck particles; the retention-based estimators hardly move. This is why d_C needs
    a robust definition.
    """
    naive = {"use": "largest_attached", "k": 1, "n_boot": 0}
    for seed in (11, 12):
        clean = kat_case(seed, same_fields=same)
        dirty = kat_case(seed, same_fields=same, dust_per_field=1, stuck_fraction=0.02)
        moves = {}
        for est in ("survival_fit", FAST_R50, naive):
            r0 = detect(*clean[:2], pair=PAIR, v_m_s=V, estimator=est, match=same)
            r1 = detect(*dirty[:2], pair=PAIR, v_m_s=V, estimator=est, match=same)
            # the naive estimate may land so high that the verdict is "too_few_above"
            d1 = r1.d_c_um if r1.ok else r1.diagnostics["d_c_estimate_um"]
            moves[r0.estimator if est != naive else "naive"] = abs(d1 / r0.d_c_um - 1)
        assert moves["survival_fit"] <= 0.03, moves
        assert moves["removal_50"] <= 0.03, moves
        assert moves["naive"] > 0.10, moves


# --- verdicts ------------------------------------------------------------------------------

def test_verdict_no_truncation():
    b, a, _ = kat_case(21, gamma=60.0)  # d_C ~ 160 um, above every particle
    r = detect(b, a, pair=PAIR, v_m_s=V)
    assert r.status == "no_truncation"
    assert r.d_c_um is None and r.gamma_J_m2 is None and r.gamma_interval_J_m2 is None
    assert "measured range" in r.reason
    assert r.diagnostics["d_c_lower_bound_um"] > 60
    json.dumps(r.to_dict(), allow_nan=False)


@pytest.mark.parametrize("dust", [0, 1])
def test_verdict_all_detached(dust):
    b, a, truth = kat_case(22, gamma=4.0, dust_per_field=dust)  # d_C ~ 11 um, below every particle
    if dust == 0:
        # an empty after table carries no image sizes: the area must be given, never guessed
        assert len(a) == 0
        with pytest.raises(InputError, match="area"):
            detect(b, a, pair=PAIR, v_m_s=V)
    for est in ("survival_fit", FAST_R50, FAST_LA):
        r = detect(b, a, pair=PAIR, v_m_s=V, estimator=est, area_after_mm2=truth["area_after_mm2"])
        assert r.status == "all_detached", (est, r.status, r.reason)
        assert r.d_c_um is None
        assert r.diagnostics["gamma_upper_bound_J_m2"] < GAMMA
        json.dumps(r.to_dict(), allow_nan=False)


def test_verdict_too_few_above():
    # cut at 76 um: only a handful of the before particles are larger
    gamma = GAMMA * 76.0 / (PAIR.dc_from_gamma(GAMMA, V) * 1e6)
    b, a, _ = kat_case(23, gamma=gamma, same_fields=True)
    n_above = int(np.sum(b["d_um"] > 76.5))
    assert 1 <= n_above < 10
    r = detect(b, a, pair=PAIR, v_m_s=V, match=True)
    assert r.status == "too_few_above", r.reason
    assert f"only {r.diagnostics['n_before_above_cut']} particle" in r.reason
    assert r.d_c_um is None
    # with a lower bar the same data give a number
    r2 = detect(b, a, pair=PAIR, v_m_s=V, match=True, min_above=1)
    assert r2.ok and abs(r2.d_c_um / 76 - 1) < 0.03


def test_warning_when_after_is_not_a_truncated_before():
    b, a, _ = kat_case(24)
    a = a.with_column("d_um", 1.10 * a["d_um"])  # a 10 % calibration mismatch
    r = detect(b, a, pair=PAIR, v_m_s=V)
    assert any("not a truncated version" in w for w in r.warnings), r.warnings
    b, a, _ = kat_case(24)
    r = detect(b, a, pair=PAIR, v_m_s=V)
    assert not any("not a truncated version" in w for w in r.warnings), r.warnings


def test_no_particles_before():
    empty = Sample(np.zeros(0), np.zeros(0), 1.0, name="before")
    after = Sample(np.array([30.0]), np.ones(1), 1.0, name="after")
    r = detect(empty, after, pair=PAIR, v_m_s=V)
    assert r.status == "no_particles" and r.d_c_um is None


# --- Gamma, intervals, impacts ----------------------------------------------------------

def _eq12_by_hand(d_c_um: float, v_m_s: float) -> float:
    """Eq. 12 written out from Table 1 (316L on UPVC), sharing no code with katimage.physics.

    Gamma = v^(6/5) R_c (2^3 K^2 rho^3 / (3^5 pi^2 1.0107^3))^(1/5), K = 4/3 / sum (1 - nu^2) / E.
    The barrier is the paper's rounded 1.0107 (katimage computes 1.0106793): 1.2e-5 relative.
    """
    rho, E1, nu1, E2, nu2 = 7980.0, 2.11e11, 0.3, 3.0e9, 0.3
    K = (4.0 / 3.0) / ((1 - nu1**2) / E1 + (1 - nu2**2) / E2)
    return v_m_s ** 1.2 * (d_c_um * 1e-6 / 2) * (8 * K**2 * rho**3 / (243 * math.pi**2 * 1.0107**3)) ** 0.2


def test_gamma_interval_exact_in_dc_and_widened_by_velocity():
    b, a, _ = kat_case(31, same_fields=True)
    r0 = detect(b, a, pair=PAIR, v_m_s=V, match=True)
    lo, hi = r0.d_c_interval_um
    g_lo, g_hi = r0.gamma_interval_J_m2
    assert g_lo == pytest.approx(_eq12_by_hand(lo, V), rel=5e-5)
    assert g_hi == pytest.approx(_eq12_by_hand(hi, V), rel=5e-5)
    assert r0.gamma_J_m2 == pytest.approx(_eq12_by_hand(r0.d_c_um, V), rel=5e-5)
    assert _eq12_by_hand(46.0, 1.40) == pytest.approx(17.18, abs=0.005)  # Sec. 4.1 computed (README table)
    r1 = detect(b, a, pair=PAIR, v_m_s=V, sigma_v_m_s=0.05, match=True)
    assert r1.gamma_interval_J_m2[0] < g_lo and r1.gamma_interval_J_m2[1] > g_hi
    assert r1.d_c_interval_um == r0.d_c_interval_um


def test_several_impacts_gamma_per_impact():
    vs = (1.4, 1.8, 2.2)  # d_C ~ 47, 35, 27 um
    rng_seed = 40
    afters = []
    for name in "ABC":  # other fields, impacts in order A, B, C
        before, a, _ = kat_case(rng_seed, per_field=150, velocities=vs, impact=name)
        afters.append(a)
    res = detect_impacts(before, afters, pair=PAIR, velocities_m_s=vs, estimator=FAST_R50)
    assert [r.label for r in res] == ["impact1", "impact2", "impact3"]
    assert all(r.ok for r in res), [r.reason for r in res]
    d_c = [r.d_c_um for r in res]
    assert d_c[0] > d_c[1] > d_c[2]  # faster impacts detach smaller particles
    for r in res:
        assert rel_err(r) < 0.03, (r.v_m_s, r.gamma_J_m2)
    with pytest.raises(ConfigError, match="velocities_m_s"):
        detect_impacts(before, afters, pair=PAIR, velocities_m_s=(1.4, 2.0))


# --- inputs ---------------------------------------------------------------------------------

def test_areas_from_image_sizes_or_explicit_never_guessed():
    b, a, truth = kat_case(50)
    s = sample_from_table(b)
    assert s.area_mm2 == pytest.approx(truth["area_before_mm2"], rel=1e-9)
    assert s.area_source == "image sizes"
    bare = Table({"d_um": b["d_um"]})
    with pytest.raises(InputError, match="area"):
        sample_from_table(bare, name="before")
    s2 = sample_from_table(bare, area_mm2=12.5)
    assert s2.area_mm2 == 12.5 and s2.n == len(b)
    # edge particles dropped, unresolved dropped, others ML-weighted
    assert s.n == int(np.sum(~b["edge"] & b["resolved"]))
    assert s.n_weighted > s.n


def test_density_not_counts():
    """Twice the imaged area after (same deposit): no spurious retention of 2."""
    b, a, truth = kat_case(51, after_fields=20)
    assert truth["area_after_mm2"] == pytest.approx(2 * truth["area_before_mm2"])
    r = detect(b, a, pair=PAIR, v_m_s=V, area_after_mm2=truth["area_after_mm2"], estimator=FAST_R50)
    assert r.ok and rel_err(r) < 0.02
    assert r.diagnostics["plateau"] == pytest.approx(1.0, abs=0.15)


def test_matching_recovers_labels_under_drift():
    b, a, _ = kat_case(52, same_fields=True)
    a2 = a.with_column("y_um", a["y_um"] + 7.0).with_column("x_um", a["x_um"] - 4.0)
    sb, sa = sample_from_table(b), sample_from_table(a2, name="after")
    data = match_fields(sb, sa)
    assert data.retained.sum() == pytest.approx(sa.n, abs=0.01 * sa.n)
    assert data.n_unmatched_after <= 0.01 * sa.n
    assert data.retained.sum() <= sb.n


def test_estimator_plugins_registered_and_round_trip():
    names = available("estimator")
    assert {"largest_attached", "removal_50", "survival_fit"} <= set(names)
    est = create("estimator", {"use": "largest_attached", "k": 3})
    assert isinstance(est, Estimator) and est.k == 3
    assert create("estimator", est.to_dict()) == est
    with pytest.raises(ConfigError, match="survival_fit"):
        create("estimator", "survival_fitt")
    with pytest.raises(ConfigError, match="link"):
        create("estimator", {"use": "survival_fit", "link": "cauchy"})


def test_gamma_distribution_matches_monte_carlo():
    rng = np.random.default_rng(0)
    s = math.sqrt(math.log1p(0.2 ** 2))
    g = 17.0 * np.exp(s * rng.standard_normal(400_000))
    dist = gamma_distribution(17.0, s)
    assert dist["cv"] == pytest.approx(0.2, rel=1e-9)
    assert dist["mean_J_m2"] == pytest.approx(g.mean(), rel=0.002)
    assert dist["sd_J_m2"] == pytest.approx(g.std(), rel=0.01)
    assert dist["quantiles_J_m2"]["q90"] == pytest.approx(np.quantile(g, 0.9), rel=0.003)


def test_result_json_has_no_nan_and_keys():
    b, a, _ = kat_case(53)
    d = detect(b, a, pair=PAIR, v_m_s=V).to_dict()
    text = json.dumps(d, allow_nan=False)
    for key in ("status", "estimator", "d_c_um", "d_c_interval_um", "gamma_J_m2", "gamma_interval_J_m2",
                "n_before", "n_after", "gamma_cv"):
        assert key in d
    assert "curve" not in text


def test_plot_dc_writes_png(tmp_path):
    b, a, _ = kat_case(54)
    r = detect(b, a, pair=PAIR, v_m_s=V)
    out = plot_dc(r, b, a, tmp_path / "dc.png")
    data = (tmp_path / "dc.png").read_bytes()
    assert out.endswith("dc.png") and data[:8] == b"\x89PNG\r\n\x1a\n"
    # a verdict plots too (no d_C marked)
    bb, aa, _ = kat_case(55, gamma=60.0)
    plot_dc(detect(bb, aa, pair=PAIR, v_m_s=V), make_data(bb, aa), None, tmp_path / "nt.png")
    assert (tmp_path / "nt.png").stat().st_size > 0


def test_detect_validates_inputs():
    b, a, _ = kat_case(56)
    with pytest.raises(ConfigError, match="confidence"):
        detect(b, a, pair=PAIR, v_m_s=V, confidence=1.5)
    with pytest.raises(InputError, match="v_m_s"):
        detect(b, a, pair=PAIR, v_m_s=-1.0)
    with pytest.raises(ConfigError, match="Available"):
        detect(b, a, pair=PAIR, v_m_s=V, estimator="nope")
    assert isinstance(make_data(b, a), DcData)


def test_profile_interval_open_side_instead_of_a_crash():
    """The cut at the bottom of the measured range (the batch's impact B): the lower side is open, no brentq crash."""
    from katimage.synth import load_scene
    from katimage.synth.kat import kat_tables

    spec = load_scene({
        "scene": {"type": "kat", "shape_px": [512, 512], "px_um": 1.05, "seed": 7, "fields": 1},
        "population": {"distribution": "lognormal", "median_um": 20.0, "gsd": 1.35, "min_um": 11.0, "coverage": 0.25},
        "particle": {"material": "316L"}, "substrate": {"material": "UPVC"}, "adhesion": {"gamma_J_m2": 8.0},
        "impact": [{"name": "A", "velocity_m_s": 1.4}, {"name": "B", "velocity_m_s": 2.2}]})
    t = kat_tables(spec, d_rel_sd=0.02)
    r = detect(t.before, t.after["B"], pair=spec.pair, v_m_s=2.2, estimator="survival_fit")
    assert r.ok and abs(r.d_c_um / t.populations.dc_um["B"] - 1) < 0.05
    lo, hi = r.d_c_interval_um
    assert lo is None and r.gamma_interval_J_m2[0] is None  # not bounded below by the data
    assert hi is not None and math.isfinite(hi) and hi > r.d_c_um
    assert r.diagnostics["interval_open"] and any("one-sided" in w for w in r.warnings)
    json.dumps(r.to_dict(), allow_nan=False)
