"""Issue 17: the inputs and faults that broke a promise of the README, one test each.

Promise: exit code 0/1/2 as documented, a one-line error that names the file or
parameter, the value and the fix, no traceback, nothing lost or stale.
Scenes are drawn here with numpy (discs on a background), sharing nothing with katimage.synth.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import tifffile

from katimage.cli.main import main

MATS = ["--particle", "316L", "--substrate", "UPVC"]


# --- helpers -------------------------------------------------------------------------------------

def discs(shape=(160, 160), n=8, d_px=18.0, seed=0, bg=40, fg=200) -> np.ndarray:
    """uint8 field of ``n`` bright discs of diameter ``d_px`` at random, non-overlapping places."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, bg, dtype=np.float64)
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    centres: list[tuple[float, float]] = []
    r = d_px / 2
    for _ in range(2000):
        if len(centres) == n:
            break
        c = rng.uniform(r + 2, shape[0] - r - 2), rng.uniform(r + 2, shape[1] - r - 2)
        if all(math.hypot(c[0] - a, c[1] - b) > 2 * r + 3 for a, b in centres):
            centres.append(c)
    for cy, cx in centres:
        img[np.hypot(yy - cy, xx - cx) <= r] = fg
    img += rng.normal(0, 3, shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def run_cli(capsys, argv):
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


def assert_one_line_error(rc, err, *words, code=2):
    assert rc == code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err, err
    for w in words:
        assert w.lower() in lines[0].lower(), (w, lines[0])


KAT_TOML = """
[particle]
material = "316L"
[substrate]
material = "UPVC"
[calibration]
px_um = {px_um}
[before]
images = "before"
[[impact]]
name = "A"
velocity_m_s = {velocity}
images = "after"
{extra}
"""


def experiment(tmp_path: Path, *, px_um="1.0", velocity="1.4", extra="", n_images=2) -> Path:
    folder = tmp_path / "exp"
    for set_name, seed0 in (("before", 0), ("after", 100)):
        (folder / set_name).mkdir(parents=True, exist_ok=True)
        for i in range(n_images):
            tifffile.imwrite(folder / set_name / f"f{i}.tif", discs(seed=seed0 + i))
    (folder / "kat.toml").write_text(KAT_TOML.format(px_um=px_um, velocity=velocity, extra=extra), encoding="utf-8")
    return folder


@pytest.fixture()
def field_tif(tmp_path):
    path = tmp_path / "field.tif"
    tifffile.imwrite(path, discs())
    return path


# --- item 1: out-of-range numbers -----------------------------------------------------------------

@pytest.mark.parametrize("value", ["1e300", "1e150", "1e-300", "1e-12", "2e4"])
def test_measure_px_um_outside_the_physical_range(capsys, field_tif, tmp_path, value):
    rc, out, err = run_cli(capsys, ["measure", field_tif, "--px-um", value, "--csv", tmp_path / "o.csv"])
    assert_one_line_error(rc, err, "--px-um", "physical range", "um/px")
    assert not (tmp_path / "o.csv").exists()


def test_measure_px_um_at_the_ends_of_the_range_gives_finite_json(capsys, field_tif, tmp_path):
    for value in ("1e-5", "1e4"):
        rc, out, err = run_cli(capsys, ["measure", field_tif, "--px-um", value, "--csv", tmp_path / "o.csv", "--json"])
        assert rc == 0, err
        data = json.loads(out)  # strict JSON: no NaN/inf
        assert data["n_images"] == 1


@pytest.mark.parametrize("source", ["OME", "ImageJ"])
def test_file_calibration_outside_the_range(capsys, tmp_path, source):
    path = tmp_path / "cal.ome.tif"
    if source == "OME":
        tifffile.imwrite(path, discs(), ome=True, metadata={"PhysicalSizeX": 1e300, "PhysicalSizeXUnit": "µm",
                                                            "PhysicalSizeY": 1e300, "PhysicalSizeYUnit": "µm"})
    else:  # 1e-7 px per um: 1e7 um/px
        tifffile.imwrite(path, discs(), imagej=True, resolution=(1e-7, 1e-7), metadata={"unit": "um"})
    rc, out, err = run_cli(capsys, ["measure", path, "--csv", tmp_path / "o.csv"])
    assert rc == 1  # a bad file among the inputs: reported, exit 1
    assert "Traceback" not in err
    line = [ln for ln in err.splitlines() if "cal.ome.tif" in ln]
    assert len(line) == 1 and source in line[0] and "physical range" in line[0] and "--px-um" in line[0], err


def test_kat_toml_px_um_outside_the_range(capsys, tmp_path):
    folder = experiment(tmp_path, px_um="1e300")
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert_one_line_error(rc, err, "[calibration] px_um", "1e+300", "physical range")
    assert not (folder / "katimage-results" / "report.json").exists()


@pytest.mark.parametrize("argv, words", [
    (["--diameter-um", "1e300", "--px-um", "0.1"], ["--diameter-um", "physical range"]),
    (["--diameter-um", "46", "--px-um", "1e300"], ["--px-um", "physical range"]),
    (["--diameter-um", "46", "--px-um", "0.1", "--sigma-diameter-um", "-1"], ["--sigma-diameter-um", ">= 0"]),
])
def test_contact_numbers_outside_the_range(capsys, field_tif, tmp_path, argv, words):
    rc, out, err = run_cli(capsys, ["contact", field_tif, *argv, *MATS, "--csv", tmp_path / "c.csv"])
    assert_one_line_error(rc, err, *words)


@pytest.mark.parametrize("flag, value", [("--seed", "-1"), ("--min-above", "-1"), ("--min-above", "0"),
                                         ("--velocity", "1e300"), ("--seed", "1.5")])
def test_dc_whole_numbers_and_velocity(capsys, tmp_path, flag, value):
    argv = ["dc", tmp_path / "b.csv", tmp_path / "a.csv", *MATS]
    argv += [flag, value] + ([] if flag == "--velocity" else ["--velocity", "1.4"])
    rc, out, err = run_cli(capsys, argv)
    assert_one_line_error(rc, err, flag)


def test_measure_bootstrap_negative(capsys, field_tif, tmp_path):
    rc, out, err = run_cli(capsys, ["measure", field_tif, "--px-um", "1", "--bootstrap", "-1", "--csv", tmp_path / "o.csv"])
    assert_one_line_error(rc, err, "--bootstrap", "whole number")


# --- item 6: configuration errors exit 2 ---------------------------------------------------------

@pytest.mark.parametrize("extra, words", [
    ("[dc]\nconfidence = 1.5", ["confidence", "1.5", "(0, 1)"]),
    ("[dc]\nconfidence = 0", ["confidence", "(0, 1)"]),
    ("[dc]\nmin_above = -1", ["min_above", ">= 1"]),
    ("[dc]\nmin_above = 2.5", ["min_above", "whole number"]),
    ("[dc]\nalpha = 2", ["alpha", "(0, 1)"]),
    ("[dc]\nmatch_tol_um = 1e300", ["match_tol_um", "physical range"]),
])
def test_kat_toml_dc_values_exit_2(capsys, tmp_path, extra, words):
    folder = experiment(tmp_path, extra=extra)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert_one_line_error(rc, err, "[dc]", *words)


@pytest.mark.parametrize("velocity", ["1e300", "1e-9", "-1"])
def test_kat_toml_velocity_exit_2(capsys, tmp_path, velocity):
    folder = experiment(tmp_path, velocity=velocity)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert_one_line_error(rc, err, "velocity_m_s")


def _particle_csv(path: Path, d_cells, w_cells=None) -> Path:
    lines = ["image,d_um,ml_weight,px_um,image_h_px,image_w_px"]
    for i, d in enumerate(d_cells):
        w = "1.0" if w_cells is None else w_cells[i]
        lines.append(f"f.tif,{d},{w},1.0,1000,1000")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("cell", ["abc", "", "nan", "-3", "0"])
def test_dc_bad_d_um_cell(capsys, tmp_path, cell):
    good = [f"{30 + i * 0.5}" for i in range(40)]
    b = _particle_csv(tmp_path / "b.csv", good[:10] + [cell] + good[10:])
    a = _particle_csv(tmp_path / "a.csv", good)
    rc, out, err = run_cli(capsys, ["dc", b, a, "--velocity", "1.4", *MATS])
    assert_one_line_error(rc, err, "b.csv", "row 12", "d_um")


def test_dc_negative_ml_weight(capsys, tmp_path):
    good = [f"{30 + i * 0.5}" for i in range(40)]
    b = _particle_csv(tmp_path / "b.csv", good)
    a = _particle_csv(tmp_path / "a.csv", good, ["1.0"] * 5 + ["-0.5"] + ["1.0"] * 34)
    rc, out, err = run_cli(capsys, ["dc", b, a, "--velocity", "1.4", *MATS])
    assert_one_line_error(rc, err, "a.csv", "row 7", "ml_weight", "-0.5")


# --- item 9: removal_50 says when its plateau iteration does not converge -------------------------

def test_removal_50_reports_a_plateau_iteration_that_does_not_converge(monkeypatch):
    from _dc_scenes import V, kat_case
    from katimage.dc import detect
    from katimage.physics import ContactPair, material

    pair = ContactPair(material("316L"), material("UPVC"))
    b, a, _ = kat_case(24)
    ok = detect(b, a, pair=pair, v_m_s=V, estimator="removal_50")
    assert ok.status == "ok" and ok.diagnostics["plateau_converged"] is True
    assert not any("plateau iteration" in w for w in ok.warnings)

    import katimage.plugins.estimators as mod
    from katimage.dc import make_data

    # this case needs 2 steps to its fixed point: allowed only 1, the iteration stops unconverged
    assert ok.diagnostics["plateau_iterations"] == 2
    monkeypatch.setattr(mod.Removal50, "MAX_PLATEAU_ITER", 1)
    bad = mod.Removal50(n_boot=0).estimate(make_data(b, a), confidence=0.9)
    assert bad.diagnostics["plateau_converged"] is False
    assert bad.diagnostics["plateau_iterations"] == mod.Removal50.MAX_PLATEAU_ITER
    assert any("did not reach a fixed point" in w for w in bad.warnings), bad.warnings


def test_vestigial_code_is_gone():
    from katimage.batch.experiment import Experiment
    from katimage.dc.model import RetentionModel

    assert not hasattr(Experiment, "set_named")
    import inspect

    assert "for x0 in starts" not in inspect.getsource(RetentionModel.fit)
    pyproject = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text(encoding="utf-8")
    assert "data/*.toml" not in pyproject


# --- item 10: katimage bench writes where --out says ---------------------------------------------

@pytest.mark.parametrize("argv, expect", [([], "cwd"), (["--out", "res"], "res"), (["--update-docs"], "docs")])
def test_bench_output_folder(monkeypatch, tmp_path, argv, expect):
    import runpy

    from katimage.cli import bench

    seen = {}

    def fake_run_path(path):
        return {"main": lambda a: seen.setdefault("argv", a) and 0}

    # a source checkout's layout (an installed package has no benchmarks/ beside it)
    script = tmp_path / "checkout" / "benchmarks" / "accuracy_vs_time.py"
    script.parent.mkdir(parents=True)
    script.write_text("", encoding="utf-8")
    monkeypatch.setattr(bench, "_script", lambda: script)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(runpy, "run_path", fake_run_path)
    assert main(["bench", "--quick", *argv]) == 0
    out = Path(seen["argv"][seen["argv"].index("--out") + 1])
    want = {"cwd": Path("."), "res": Path("res"), "docs": bench._script().parents[1] / "docs"}[expect]
    assert out == want
