"""The demo's budget and combined Gamma in the report, and the DEM material card (issue 19)."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import pytest

from katimage.cli.main import main

DEMO = Path(__file__).resolve().parents[1] / "sample_images" / "kat"


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("demo") / "kat"
    shutil.copytree(DEMO, folder, ignore=shutil.ignore_patterns("katimage-results"))
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main([str(folder), "--no-progress", "--workers", "1"])
    assert code == 0, buf.getvalue()
    return folder, buf.getvalue()


def test_demo_report_has_budget_and_combined_gamma(demo_run):
    folder, out = demo_run
    assert "budget: u(Gamma) =" in out and "dominant term:" in out
    assert "combined Gamma (KAT, 1 impact(s))" in out
    rep = json.loads((folder / "katimage-results" / "report.json").read_text())
    row = next(r for r in rep["impacts"] if r["primary"])
    assert [e["input"] for e in row["budget"]][:4] == ["d_c_um", "px_scale", "sizing", "v_m_s"]
    px = next(e for e in row["budget"] if e["input"] == "px_scale")
    assert px["u"] == 0.007 and px["declared"]  # [calibration] u_px_rel of the demo's kat.toml
    lo, hi = row["gamma_interval_J_m2"]
    slo, shi = row["gamma_interval_stat_J_m2"]
    assert lo < slo and hi > shi
    assert row["uncertainty"]["monte_carlo"]["agrees"]
    comb = rep["consistency"]["combined"]
    assert comb["gamma_J_m2"] == pytest.approx(row["gamma_J_m2"]) and comb["status"] == "ok"
    assert rep["ricm"]["budget"] and rep["consistency"]["routes"]["status"] in ("ok", "warning")
    html = (folder / "katimage-results" / "report.html").read_text()
    assert "Uncertainty budget and consistency" in html and "Dominant term" in html
    assert "Combined Gamma of the impacts" in html and "RICM against KAT" in html
    assert (folder / "katimage-results" / rep["figures"]["gamma_routes"]).is_file()


def _pulloff_lammps_N(gamma_l, E_eff, R):
    """Minimum of LAMMPS' documented JKR force over the contact radius (numerically)."""
    from scipy.optimize import minimize_scalar

    from katimage.export import lammps_jkr_force_N

    a_scale = (gamma_l * R**2 / E_eff) ** (1 / 3)
    res = minimize_scalar(lambda a: float(lammps_jkr_force_N(a, gamma_l, E_eff, R)), bounds=(1e-3 * a_scale, 10 * a_scale),
                          method="bounded", options={"xatol": 1e-12 * a_scale})
    return -res.fun


def test_lammps_snippet_reproduces_katimage_pulloff(demo_run, capsys):
    from katimage.physics.jkr import force_unit_N, special_point

    folder, _ = demo_run
    assert main(["export", str(folder), "--format", "lammps"]) == 0
    text = capsys.readouterr().out
    gammas = [float(m.group(1)) for m in re.finditer(r"^pair_coeff \d \d jkr \S+ \$\{e_n\} \S+ (\S+)", text, re.M)]
    assert len(gammas) == 2 and gammas[0] == gammas[1]
    assert main(["export", str(folder), "--format", "json"]) == 0
    card = json.loads(capsys.readouterr().out)
    gamma = card["gamma"]["value_J_m2"]
    R = 0.5 * card["psd_um"]["before"]["x50_3"] * 1e-6  # a test pair: the median particle on the substrate
    f_katimage = -special_point("E").p * force_unit_N(gamma, R)  # JKR pull-off from katimage's normalised model
    f_lammps = _pulloff_lammps_N(gammas[0], card["E_eff_Pa"], R)
    assert f_lammps == pytest.approx(f_katimage, rel=1e-6)
    assert 3 * math.pi * gammas[0] * R == pytest.approx(f_katimage, rel=1e-6)  # LAMMPS' stated 3 pi gamma R
    assert "cohesionEnergyDensity" in text and "Do not put Gamma" in text
    for key in ("x10_3", "x50_3", "x90_3"):
        assert card["psd_um"]["before"][key] > 0
    assert card["gamma"]["spread_between_particles"][0]["cv"] > 0
    assert card["particle"]["u_E_Pa"] > 0


def test_export_errors(tmp_path, capsys):
    assert main(["export", str(tmp_path)]) == 2
    assert "no report.json" in capsys.readouterr().err
    (tmp_path / "report.json").write_text("{}")
    assert main(["export", str(tmp_path)]) == 2
    assert "not a katimage report" in capsys.readouterr().err


def test_u_px_rel_is_validated(tmp_path, capsys):
    folder = tmp_path / "kat"
    shutil.copytree(DEMO, folder, ignore=shutil.ignore_patterns("katimage-results", "ricm"))
    cfg = folder / "kat.toml"
    text = cfg.read_text().split("[ricm]")[0]
    cfg.write_text(re.sub(r"u_px_rel = [^\n]*", "u_px_rel = 0.7", text))
    assert main([str(folder), "--no-progress"]) == 2
    assert "u_px_rel = 0.7" in capsys.readouterr().err
