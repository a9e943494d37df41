"""``katimage dc`` on particle CSVs as ``katimage measure`` writes them."""

from __future__ import annotations

import json

import pytest

from _dc_scenes import GAMMA, kat_case
from katimage.cli.main import main
from katimage.table import Table

MATS = ["--particle", "316L", "--substrate", "UPVC"]


@pytest.fixture(scope="module")
def csvs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("dc")
    b, a, truth = kat_case(7)
    b.to_csv(tmp / "before.csv")
    a.to_csv(tmp / "after.csv")
    _, a2, _ = kat_case(8, velocities=(1.8,))
    a2.to_csv(tmp / "after2.csv")
    Table({"d_um": b["d_um"]}).to_csv(tmp / "bare_before.csv")
    Table({"d_um": a["d_um"]}).to_csv(tmp / "bare_after.csv")
    _, nt, _ = kat_case(9, gamma=60.0)
    nt.to_csv(tmp / "after_nt.csv")
    return tmp, truth


def run_json(capsys, argv):
    code = main(argv)
    out = capsys.readouterr().out
    assert code == 0, out
    return json.loads(out)


def test_dc_json_keys_and_value(csvs, capsys, tmp_path):
    tmp, truth = csvs
    png = tmp_path / "dc.png"
    d = run_json(capsys, ["dc", str(tmp / "before.csv"), str(tmp / "after.csv"), "--velocity", "1.4", *MATS,
                          "--json", "--plot", str(png)])
    for key in ("status", "estimator", "d_c_um", "d_c_interval_um", "gamma_J_m2", "gamma_interval_J_m2",
                "n_before", "n_after", "gamma_cv"):
        assert key in d
    assert d["status"] == "ok" and d["estimator"] == "survival_fit"
    assert abs(d["gamma_J_m2"] / GAMMA - 1) < 0.02
    lo, hi = d["gamma_interval_J_m2"]
    assert lo < d["gamma_J_m2"] < hi
    assert d["area_before_mm2"] > 0  # from the CSV's image-size columns
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_dc_estimator_and_params(csvs, capsys):
    tmp, _ = csvs
    d = run_json(capsys, ["dc", str(tmp / "before.csv"), str(tmp / "after.csv"), "--velocity", "1.4", *MATS,
                          "--estimator", "largest_attached", "--param", "k=3", "--param", "n_boot=20", "--json"])
    assert d["estimator"] == "largest_attached" and d["estimator_params"]["k"] == 3


def test_dc_several_impacts(csvs, capsys):
    tmp, _ = csvs
    d = run_json(capsys, ["dc", str(tmp / "before.csv"), str(tmp / "after.csv"), str(tmp / "after2.csv"),
                          "--velocity", "1.4", "1.8", *MATS, "--estimator", "removal_50", "--param", "n_boot=20", "--json"])
    g = [r["gamma_J_m2"] for r in d["impacts"]]
    assert len(g) == 2 and all(abs(x / GAMMA - 1) < 0.03 for x in g)
    assert d["impacts"][0]["d_c_um"] > d["impacts"][1]["d_c_um"]


def test_dc_verdict_is_null_not_nan(csvs, capsys):
    tmp, _ = csvs
    d = run_json(capsys, ["dc", str(tmp / "before.csv"), str(tmp / "after_nt.csv"), "--velocity", "1.4", *MATS, "--json"])
    assert d["status"] == "no_truncation"
    assert d["d_c_um"] is None and d["gamma_J_m2"] is None and d["d_c_interval_um"] is None


def test_dc_areas_needed_without_image_sizes(csvs, capsys):
    tmp, _ = csvs
    argv = ["dc", str(tmp / "bare_before.csv"), str(tmp / "bare_after.csv"), "--velocity", "1.4", *MATS, "--json"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--area-before-mm2" in err and err.count("\n") == 1
    d = run_json(capsys, [*argv, "--area-before-mm2", "36.3", "--area-after-mm2", "36.3"])
    assert d["status"] == "ok" and d["area_after_mm2"] == 36.3


def test_dc_text_output_and_errors(csvs, capsys):
    tmp, _ = csvs
    assert main(["dc", str(tmp / "before.csv"), str(tmp / "after.csv"), "--velocity", "1.4", *MATS]) == 0
    out = capsys.readouterr().out
    assert "Gamma =" in out and "d_C   =" in out
    assert main(["dc", str(tmp / "before.csv"), str(tmp / "after.csv"), "--velocity", "1.4", "2.0", *MATS]) == 2
    assert "--velocity" in capsys.readouterr().err
    assert main(["dc", str(tmp / "before.csv"), str(tmp / "after.csv"), "--velocity", "1.4", *MATS, "--estimator", "nope"]) == 2
    assert "unknown estimator" in capsys.readouterr().err


def test_dc_counts_images_without_particles_from_the_sidecar(csvs, capsys, tmp_path):
    """An after field where nothing is left has no particle row: only the images sidecar knows its area."""
    import numpy as np

    from katimage.cli.measure import write_images_sidecar
    from katimage.table import read_csv

    tmp, truth = csvs
    a = read_csv(tmp / "after.csv")
    keep = a["image"] != "field_09.tif"  # nothing left in the last field
    a.filter(keep).to_csv(tmp_path / "after.csv")
    argv = ["dc", str(tmp / "before.csv"), str(tmp_path / "after.csv"), "--velocity", "1.4", *MATS, "--json"]
    d = run_json(capsys, argv)  # no sidecar: the area is too small, and the result says so
    assert d["area_after_mm2"] == pytest.approx(0.9 * truth["area_after_mm2"], rel=1e-9)
    assert any(w.startswith("after: no after.images.csv") and "--area-after-mm2" in w for w in d["warnings"]), d["warnings"]
    rows = [(f"field_{f:02d}.tif", 2048, 2048, 0.93, int(np.sum(a["image"][keep] == f"field_{f:02d}.tif")),
             "ok" if f < 9 else "empty") for f in range(10)] + [("broken.tif", 0, 0, 0.0, 0, "failed")]
    write_images_sidecar(tmp_path / "after.csv", rows)
    assert (tmp_path / "after.images.csv").is_file()
    d = run_json(capsys, argv)
    assert d["area_after_mm2"] == pytest.approx(truth["area_after_mm2"], rel=1e-9)
    assert not any(w.startswith("after: no") for w in d["warnings"]), d["warnings"]
    assert any("failed" in w for w in d["warnings"])
