"""Uncertainty budget of Gamma (issue 19): inputs, sensitivities, Monte Carlo check, coverage."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from _budget_scenes import RANGES, SIGMA_V, U_PX, _dc_m, _K, _sizing_table, one_seed
from katimage.cli.main import main
from katimage.errors import ConfigError
from katimage.physics import ContactPair, material, material_from_table
from katimage.physics.uncertainty import (
    MC_TOLERANCE,
    budget_table,
    eq12_budget,
    eq14_budget,
    eq14_single_budget,
    format_budget,
    SIZING_ACCURACY,
    sizing_uncertainty_rel,
)

TABLE1_PAIRS = [("316L", "UPVC", 1.4, 46.0), ("borosilicate", "borosilicate", 1.8, 66.4),
                ("316L", "borosilicate", 2.21, 52.9), ("UPVC", "UPVC", 2.0, 60.0)]


def test_builtin_materials_carry_sourced_uncertainties():
    for name in ("316L", "borosilicate", "UPVC"):
        m = material(name)
        for key in ("rho_kg_m3", "E_Pa", "nu"):
            u = m.uncertainty(key)
            assert u is not None and 0 < u < 0.3 * getattr(m, key)
        assert "Table 1" in m.source and "datasheet" in m.source
        assert m.distribution == "rectangular"


def test_material_table_uncertainty_keys():
    m = material_from_table({"rho_kg_m3": 2000, "E_Pa": 1e9, "nu": 0.3, "u_E_rel": 0.1, "u_rho_kg_m3": 20})
    assert m.u_E_Pa == pytest.approx(1e8) and m.u_rho_kg_m3 == 20 and m.u_nu is None
    over = material_from_table({"material": "UPVC", "E_Pa": 3.3e9})
    assert over.u_E_Pa is None and over.u_nu == material("UPVC").u_nu  # the built-in u belonged to the built-in E
    with pytest.raises(ConfigError, match="both u_E_Pa and u_E_rel"):
        material_from_table({"material": "UPVC", "u_E_Pa": 1e8, "u_E_rel": 0.1})
    with pytest.raises(ConfigError, match="u_nu"):
        material_from_table({"material": "UPVC", "u_nu": -0.1})
    # round trip through to_dict (the effective config of a batch)
    again = material_from_table(material("316L").to_dict(uncertainty=True))
    assert again == material("316L")
    assert set(material("316L").to_dict()) == {"name", "rho_kg_m3", "E_Pa", "nu"}


def test_sizing_uncertainty_from_the_accuracy_table():
    # docs/accuracy_vs_time.md, default pipeline, realistic rows: 10 px/d bias 0.49 %, median error 1.12 %
    assert sizing_uncertainty_rel(10) == pytest.approx(math.hypot(*SIZING_ACCURACY[10.0]) / 100)
    # between the table's nodes: linear in log(px/d)
    lo, hi = math.hypot(*SIZING_ACCURACY[10.0]) / 100, math.hypot(*SIZING_ACCURACY[15.0]) / 100
    t = math.log(12 / 10) / math.log(15 / 10)
    assert sizing_uncertainty_rel(12) == pytest.approx(lo + t * (hi - lo))
    assert sizing_uncertainty_rel(5) > sizing_uncertainty_rel(10)
    assert sizing_uncertainty_rel(2) == sizing_uncertainty_rel(5)


def test_sensitivities_are_the_exponents_of_eq12():
    pair = ContactPair(material("316L"), material("UPVC"))
    b = eq12_budget(pair, d_c_um=46.0, u_d_c_um=0.5, v_m_s=1.4, u_v_m_s=0.02, u_px_rel=0.007, px_per_d=44, n_mc=0)
    rel = {e.input: e.sensitivity * e.value / b.gamma_J_m2 for e in b.entries}
    assert rel["d_c_um"] == pytest.approx(1.0, rel=1e-6)
    assert rel["v_m_s"] == pytest.approx(1.2, rel=1e-6)
    assert rel["particle.rho_kg_m3"] == pytest.approx(0.6, rel=1e-6)
    assert rel["px_scale"] == pytest.approx(1.0, rel=1e-6)
    # K ~ E*: sum of the E exponents is 2/5
    assert rel["particle.E_Pa"] + rel["substrate.E_Pa"] == pytest.approx(0.4, rel=1e-6)
    assert b.u_c_J_m2 == pytest.approx(math.sqrt(sum(e.contribution_J_m2 ** 2 for e in b.entries)))
    assert b.dominant == "Young's modulus of the substrate (UPVC film)"
    assert b.interval_J_m2[1] - b.gamma_J_m2 == pytest.approx(b.k * b.u_c_J_m2)


def test_eq14_sensitivities():
    pair = ContactPair(material("316L"), material("UPVC"))
    b = eq14_single_budget(pair, a0_um=3.5, u_a0_um=0.1, d_um=46, u_d_um=0.3, u_px_rel=0.01, n_mc=0)
    rel = {e.input: e.sensitivity * e.value / b.gamma_J_m2 for e in b.entries}
    assert rel["a0_um"] == pytest.approx(3.0, rel=1e-6)
    assert rel["d_um"] == pytest.approx(-2.0, rel=1e-6)
    assert rel["px_scale"] == pytest.approx(1.0, rel=1e-6)
    m = eq14_budget(pair, gamma_J_m2=18.0, u_stat_J_m2=1.0, a0_um=3.5, R_um=23, u_px_rel=0.01, n_mc=0)
    rel = {e.input: e.sensitivity * e.value / m.gamma_J_m2 for e in m.entries}
    assert rel["px_scale"] == pytest.approx(1.0, rel=1e-6)
    assert rel["particle.E_Pa"] + rel["substrate.E_Pa"] == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("particle,substrate,v,dc", TABLE1_PAIRS)
def test_monte_carlo_agrees_with_first_order(particle, substrate, v, dc):
    pair = ContactPair(material(particle), material(substrate))
    b = eq12_budget(pair, d_c_um=dc, u_d_c_um=0.01 * dc, v_m_s=v, u_v_m_s=0.03, u_px_rel=0.01, px_per_d=12,
                    n_mc=200_000, seed=1)
    assert abs(b.mc["rel_diff_u"]) <= MC_TOLERANCE and b.mc["agrees"]
    r = eq14_single_budget(pair, a0_um=3.0, u_a0_um=0.1, d_um=46.0, u_d_um=0.5, u_px_rel=0.01, n_mc=200_000, seed=2)
    assert abs(r.mc["rel_diff_u"]) <= MC_TOLERANCE


def test_undeclared_inputs_are_named():
    pair = ContactPair(material_from_table({"rho_kg_m3": 7980, "E_Pa": 2e11, "nu": 0.3}), material("UPVC"))
    b = eq12_budget(pair, d_c_um=46.0, u_d_c_um=0.5, v_m_s=1.4, n_mc=0)
    text = format_budget(b)
    assert "pixel size (calibration): no uncertainty declared" in text
    assert "u not declared" in text
    rows = budget_table(b)
    assert rows[-1]["input"] == "combined" and rows[-1]["u"] == pytest.approx(b.u_c_J_m2)


def test_coverage_eq12_level_before_and_after():
    """100 seeds at the level of Eq. 12's inputs: true materials uniform in their class ranges, pixel size off by
    a uniform error of u_px_rel = 0.7 %, the table's sizing bias at 12 px/d, velocity off by N(0, 0.02) and the
    d_C statistics N(0, 1 %): the expanded 90 % interval must cover the truth 85-95 % of the time."""
    from scipy.special import ndtri

    pair = ContactPair(material("316L"), material("UPVC"))
    gamma, v, px_um = 17.5, 1.4, 4.0
    z = float(ndtri(0.95))
    cover_stat = cover_full = 0
    for seed in range(100):
        rng = np.random.default_rng(seed)
        t = {role: [rng.uniform(*r) for r in RANGES[role]] for role in RANGES}
        K = _K(t["particle"][1], t["particle"][2], t["substrate"][1], t["substrate"][2])
        v_true = v + rng.normal(0, SIGMA_V)
        px_true = px_um * (1 + rng.uniform(-1, 1) * math.sqrt(3) * U_PX)
        d_true = _dc_m(gamma, v_true, K, t["particle"][0]) * 1e6
        bias, _ = _sizing_table(d_true / px_true)
        u_stat = 0.01 * d_true
        d_meas = d_true * (1 + bias) * px_um / px_true + rng.normal(0, u_stat)
        g = pair.gamma_from_dc(d_meas * 1e-6, v)
        cover_stat += g * (1 - z * u_stat / d_meas) <= gamma <= g * (1 + z * u_stat / d_meas)
        b = eq12_budget(pair, d_c_um=d_meas, u_d_c_um=u_stat, v_m_s=v, u_v_m_s=SIGMA_V, u_px_rel=U_PX,
                        px_per_d=d_meas / px_um, n_mc=0)
        cover_full += b.interval_J_m2[0] <= gamma <= b.interval_J_m2[1]
    print(f"coverage of the 90 % interval over 100 seeds: d_C statistics only {cover_stat} %, budget {cover_full} %")
    assert 85 <= cover_full <= 95, cover_full
    assert cover_stat < 60, cover_stat


def test_coverage_through_the_detector_few_seeds():
    """The detector's own d_C statistics (survival_fit) on drawn particles: the budget's interval is wider than the
    statistics-only one and covers the truth in most of 6 seeds, where the statistics alone do not."""
    res = [one_seed(seed, 4.0) for seed in range(6)]
    res = [r for r in res if r is not None and r.budget]
    assert len(res) >= 5
    full = sum(r.gamma_interval_J_m2[0] <= 17.5 <= r.gamma_interval_J_m2[1] for r in res)
    stat = sum(r.gamma_interval_stat_J_m2[0] <= 17.5 <= r.gamma_interval_stat_J_m2[1] for r in res)
    assert full >= len(res) - 2 and full > stat
    from katimage.dc.budget import budget_rows

    for r in res:
        assert {"input", "value", "u", "sensitivity", "contribution_J_m2"} <= set(r.budget[0])
        rows = budget_rows(r)
        assert rows[-1]["input"] == "combined" and len(rows) == len(r.budget) + 1
        assert r.uncertainty["dominant"].startswith("Young's modulus of the substrate (UPVC")


def test_dc_cli_budget_json(tmp_path, capsys):
    from _budget_scenes import draw_run
    from katimage.table import Table

    b, a, _ = draw_run(3, 4.0)
    for s, name in ((b, "before"), (a, "after")):
        Table({"d_um": s.d_um, "px_um": np.full(s.n, 4.0)}).to_csv(tmp_path / f"{name}.csv")
    argv = ["dc", str(tmp_path / "before.csv"), str(tmp_path / "after.csv"), "--velocity", "1.4", "--sigma-velocity",
            "0.02", "--particle", "316L", "--substrate", "UPVC", "--area-before-mm2", "10", "--area-after-mm2", "10",
            "--budget", "--u-px-rel", "0.007"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [e["input"] for e in out["budget"]][:4] == ["d_c_um", "px_scale", "sizing", "v_m_s"]
    for e in out["budget"]:
        assert {"input", "value", "u", "sensitivity", "contribution_J_m2"} <= set(e)
    lo, hi = out["gamma_interval_J_m2"]
    slo, shi = out["gamma_interval_stat_J_m2"]
    assert lo < slo < out["gamma_J_m2"] < shi < hi
    assert out["uncertainty"]["px_per_d"] == pytest.approx(out["d_c_um"] / 4.0, rel=0.01)
    px_row = next(e for e in out["budget"] if e["input"] == "sizing")
    assert px_row["u"] == pytest.approx(sizing_uncertainty_rel(out["d_c_um"] / 4.0), rel=0.05)
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "uncertainty budget of Gamma (Eq. 12" in text and "dominant term: Young's modulus of the substrate" in text


def test_gamma_cli_budget_json(capsys):
    argv = ["gamma", "--velocity", "1.4", "--dc-um", "46", "--sigma-dc-um", "0.4", "--sigma-velocity", "0.02",
            "--a0-um", "3.5", "--diameter-um", "46", "--sigma-a0-um", "0.1", "--particle", "316L", "--substrate", "UPVC",
            "--budget", "--u-px-rel", "0.007", "--px-um", "1.05", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["budget"]) == 9 and len(out["budget_a0"]) == 7
    assert out["gamma_interval_J_m2"][0] < out["gamma_interval_stat_J_m2"][0]
    assert out["gamma_a0_interval_J_m2"][1] > out["gamma_a0_interval_stat_J_m2"][1]
    with pytest.raises(SystemExit) as exc:
        main(["gamma", "--velocity", "1.4", "--dc-um", "46", "--particle", "316L", "--substrate", "UPVC",
              "--budget", "--u-px-rel", "2"])
    assert exc.value.code == 2 and "--u-px-rel" in capsys.readouterr().err


def test_dc_cli_combines_budgeted_impacts(tmp_path, capsys):
    from _budget_scenes import draw_run
    from katimage.table import Table

    tm = {"particle": [7950.0, 2.02e11, 0.29], "substrate": [1400.0, 3.4e9, 0.36]}  # one pair's true materials
    b, a1, _ = draw_run(3, 4.0, true_materials=tm, px_true_um=4.02)
    _, a2, _ = draw_run(4, 4.0, v_m_s=2.2, gamma=1.2 * 17.5, true_materials=tm, px_true_um=4.02)  # 20 % higher
    for s, name in ((b, "b"), (a1, "a1"), (a2, "a2")):
        Table({"d_um": s.d_um, "px_um": np.full(s.n, 4.0)}).to_csv(tmp_path / f"{name}.csv")
    argv = ["dc", *(str(tmp_path / f"{n}.csv") for n in ("b", "a1", "a2")), "--velocity", "1.4", "2.2",
            "--sigma-velocity", "0.02", "--particle", "316L", "--substrate", "UPVC", "--area-before-mm2", "10",
            "--area-after-mm2", "10", "--budget", "--u-px-rel", "0.007", "--mc-draws", "1000", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["impacts"]) == 2 and out["combined"]["n"] == 2
    assert out["combined"]["status"] == "warning"
    assert out["combined"]["findings"][0]["code"] == "gamma_inconsistent"
