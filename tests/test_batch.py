"""The batch: `katimage FOLDER` end to end on synthetic KAT folders (katimage.synth)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from katimage.cli.main import main
from katimage.imageio import write_tiff

SCENE = """
[scene]
type = "kat"
shape_px = [512, 512]
px_um = 1.05
seed = {seed}
fields = {fields}
[population]
distribution = "lognormal"
median_um = 20.0
gsd = 1.35
min_um = 11.0
coverage = 0.25
[placement]
edge = "allow"
gap_um = 1.0
[[effects]]
use = "appearance"
background = 0.8
particle = 0.2
[[effects]]
use = "blur"
sigma_px = 1.0
[[effects]]
use = "read_noise"
sigma = 0.01
[[effects]]
use = "bit_depth"
bits = 8
[particle]
material = "316L"
[substrate]
material = "UPVC"
[adhesion]
gamma_J_m2 = 8.0
{impacts}
"""
ONE_IMPACT = '[[impact]]\nname = "A"\nvelocity_m_s = 1.4\n'
TWO_IMPACTS = ONE_IMPACT + '[[impact]]\nname = "B"\nvelocity_m_s = 2.2\n'


def _synth(tmp: Path, name: str, *, fields: int = 2, impacts: str = ONE_IMPACT, seed: int = 3) -> Path:
    from katimage.synth import synthesize

    scene = tmp / f"{name}.toml"
    scene.write_text(SCENE.format(seed=seed, fields=fields, impacts=impacts))
    synthesize(scene, tmp / name)
    return tmp / name


@pytest.fixture(scope="module")
def kat(tmp_path_factory) -> Path:
    return _synth(tmp_path_factory.mktemp("kat"), "exp")


@pytest.fixture(scope="module")
def first_run(kat):
    from katimage.batch.runner import run_batch

    return run_batch(kat, workers=1, progress=False)


def _strip_run(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "run"}


def test_synthetic_gamma_and_outputs(first_run, kat):
    truth = json.loads((kat / "truth.json").read_text())
    rep = first_run.report
    assert first_run.exit_code == 0 and rep["counts"]["failed"] == 0
    by_est = {r["estimator"]: r for r in rep["impacts"]}
    for est in ("survival_fit", "removal_50"):
        row = by_est[est]
        assert row["status"] == "ok"
        assert abs(row["gamma_J_m2"] / truth["gamma_J_m2"] - 1) < 0.02, row
        lo, hi = row["gamma_interval_J_m2"]
        assert lo <= row["gamma_J_m2"] <= hi
    assert rep["impacts"][0]["primary"] and rep["synthetic_truth"]["gamma_J_m2"] == truth["gamma_J_m2"]
    out = first_run.out_dir
    assert out == kat / "katimage-results"
    for name in ("report.json", "report.html", "particles.csv", "psd.csv", "config.toml"):
        assert (out / name).is_file(), name
    # report.json is strict JSON (no NaN) and holds every image with its status
    report = json.loads((out / "report.json").read_text(), parse_constant=lambda c: pytest.fail(f"{c} in JSON"))
    assert [im["path"] for im in report["images"]] == [
        "before/field_00.tif", "before/field_01.tif", "after/field_00.tif", "after/field_01.tif"]
    assert all(im["status"] == "ok" and im["error"] is None for im in report["images"])
    for key in ("katimage", "numpy", "scipy", "scikit-image"):
        assert report["provenance"]["versions"][key]
    # particles.csv: every particle with set, file and flags
    from katimage.table import read_csv

    parts = read_csv(out / "particles.csv", required=("set", "file", "image", "d_um", "edge", "resolved", "flag"))
    assert len(parts) == sum(im["n_particles"] for im in report["images"])
    assert set(parts["flag"]) <= {"accepted", "unresolved", "edge"} and set(parts["set"]) == {"before", "A"}
    # the effective config is a kat.toml the batch reads back
    from katimage.batch.experiment import load_experiment

    shutil.copy(out / "config.toml", kat / "effective.toml")
    again = load_experiment(kat, kat / "effective.toml")
    assert again.impacts[0].velocity_m_s == 1.4 and again.pipeline is not None


def test_rerun_is_a_noop(first_run, kat):
    from katimage.batch.runner import run_batch

    before = {p: p.read_bytes() for p in first_run.out_dir.glob("*.csv")}
    second = run_batch(kat, workers=1, progress=False)
    assert second.report["run"]["cache_hits"] == 4 and second.report["run"]["images_measured"] == 0
    assert _strip_run(second.report) == _strip_run(first_run.report)
    assert {p: p.read_bytes() for p in first_run.out_dir.glob("*.csv")} == before


def test_workers_1_and_2_identical(first_run, kat, tmp_path):
    from katimage.batch.runner import run_batch

    par = run_batch(kat, out=tmp_path / "w2", workers=2, progress=False)
    assert par.report["run"]["cache_hits"] == 0
    assert (tmp_path / "w2" / "particles.csv").read_bytes() == (first_run.out_dir / "particles.csv").read_bytes()
    assert (tmp_path / "w2" / "psd.csv").read_bytes() == (first_run.out_dir / "psd.csv").read_bytes()
    a, b = _strip_run(par.report), _strip_run(first_run.report)
    assert a["impacts"] == b["impacts"] and a["images"] == b["images"]


def _png_stats(path: Path) -> tuple[int, float]:
    from matplotlib.image import imread

    img = imread(path)
    return path.stat().st_size, float(np.var(img[..., :3]))


def test_figures_have_content(first_run):
    figs = first_run.report["figures"]
    assert len(figs["overlays"]) == 4
    paths = [first_run.out_dir / rel for key, rel in figs.items() if key != "overlays"]
    paths += [first_run.out_dir / rel for rel in figs["overlays"].values()]
    assert any("psd" in p.name for p in paths) and any("retention" in p.name for p in paths)
    for p in paths:
        size, var = _png_stats(p)
        assert size > 10_000 and var > 1e-3, (p, size, var)
    html = (first_run.out_dir / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(paths)
    assert "http://" not in html and "https://" not in html


def test_several_impacts_gamma_vs_velocity(tmp_path):
    from katimage.batch.runner import run_batch

    folder = _synth(tmp_path, "ab", fields=1, impacts=TWO_IMPACTS, seed=5)
    with open(folder / "kat.toml", "a") as fh:  # one estimator beside the primary: faster
        fh.write('\n[dc]\nestimator = "removal_50"\ncompare = ["largest_attached"]\n')
    res = run_batch(folder, workers=1, progress=False)
    primary = [r for r in res.report["impacts"] if r["primary"]]
    assert [r["name"] for r in primary] == ["A", "B"] and primary[1]["velocity_m_s"] == 2.2
    size, var = _png_stats(res.out_dir / res.report["figures"]["gamma_vs_velocity"])
    assert size > 10_000 and var > 1e-3


def _bad_folder(kat: Path, tmp: Path) -> Path:
    folder = tmp / "bad"
    shutil.copytree(kat / "before", folder / "before")
    shutil.copytree(kat / "after", folder / "after")
    text = (kat / "kat.toml").read_text().replace("[calibration]\npx_um = 1.05\n", "")
    (folder / "kat.toml").write_text(text + '\n[calibration.files]\n"before/rgb.png" = 1.05\n')
    b = folder / "before"
    (b / "corrupt.tif").write_bytes(b"II*\x00" + bytes(range(256)) * 4)
    (b / "empty.tif").write_bytes(b"")
    import cv2
    import tifffile

    grey = tifffile.imread(kat / "before" / "field_00.tif")
    cv2.imwrite(str(b / "rgb.png"), np.dstack([grey, grey, grey]))
    cv2.imwrite(str(b / "nocal.png"), grey)
    tifffile.imwrite(b / "stack.tif", np.stack([grey] * 3), imagej=True, metadata={"axes": "ZYX", "unit": "um"},
                     resolution=(1 / 1.05, 1 / 1.05))
    write_tiff(b / "blank.tif", np.full((256, 256), 200, np.uint8), 1.05)
    return folder


def test_bad_files_exit_1_and_reasons(kat, tmp_path, capsys):
    folder = _bad_folder(kat, tmp_path)
    code = main([str(folder), "--workers", "2", "--no-progress"])
    assert code == 1
    out = capsys.readouterr().out
    rep = json.loads((folder / "katimage-results" / "report.json").read_text())
    status = {im["path"]: im for im in rep["images"]}
    for name, words in (("corrupt.tif", "not a readable TIFF"), ("empty.tif", "empty"), ("nocal.png", "no pixel size"),
                        ("stack.tif", "z-stack")):
        im = status[f"before/{name}"]
        assert im["status"] == "failed" and words in im["error"], im
        assert f"FAILED before/{name}" in out
    assert status["before/rgb.png"]["status"] == "ok" and "RGB" in " ".join(status["before/rgb.png"]["warnings"])
    assert status["before/blank.tif"]["status"] == "empty" and status["before/blank.tif"]["error"] is None
    assert "no particles" in status["before/blank.tif"]["reason"]
    # every good file's results are present
    from katimage.table import read_csv

    parts = read_csv(folder / "katimage-results" / "particles.csv")
    assert {"before/field_00.tif", "before/field_01.tif", "before/rgb.png", "after/field_00.tif"} <= set(parts["file"])
    assert rep["counts"]["failed"] == 4 and rep["exit_code"] == 1
    assert rep["impacts"][0]["status"] == "ok"
    # the blank field counts as imaged area
    assert rep["counts"]["sets"]["before"]["frames"] == 4


def test_missing_config_prints_template(tmp_path, capsys):
    (tmp_path / "before").mkdir()
    write_tiff(tmp_path / "before" / "f.tif", np.zeros((8, 8), np.uint8), 1.0)
    assert main([str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "kat.toml" in err and "[particle]" in err and "[[impact]]" in err and "Traceback" not in err
    assert main(["run", "--template"]) == 0
    from katimage.tomlio import loads_toml

    assert "impact" in loads_toml(capsys.readouterr().out)


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda t: t.replace("[before]", "[before]\nfolder = 1"), ["'folder'", "images"]),
        (lambda t: t + "\n[dc]\nestimator = \"removal50\"\n", ["removal_50"]),
        (lambda t: t.replace("velocity_m_s = 1.4", "velocity_m_s = -1"), ["velocity_m_s", "> 0"]),
        (lambda t: t.replace('material = "UPVC"', 'material = "unobtainium"'), ["substrate", "unobtainium"]),
        (lambda t: t + "\n[pipeline]\n[[pipeline.stages]]\nuse = \"otsu\"\n", ["pipeline", "label"]),
        (lambda t: "surprise = 3\n" + t, ["surprise", "particle"]),
    ],
)
def test_config_errors_exit_2(kat, tmp_path, capsys, edit, words):
    cfg = tmp_path / "kat.toml"
    cfg.write_text(edit((kat / "kat.toml").read_text()))
    assert main([str(kat), "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and all(w in err for w in words), err
    assert not (tmp_path / "o" / "report.json").exists()


@pytest.mark.parametrize("sig, workers", [(signal.SIGTERM, "1"), (signal.SIGINT, "2")])
def test_interrupt_leaves_no_partial_output_and_resumes(kat, tmp_path, sig, workers):
    folder = tmp_path / "many"
    shutil.copytree(kat, folder, ignore=shutil.ignore_patterns("katimage-results", "effective.toml"))
    import tifffile

    for s in ("before", "after"):  # more (distinct) fields so the run is still busy when the signal arrives
        img = tifffile.imread(folder / s / "field_00.tif")
        for i in range(2, 6):
            write_tiff(folder / s / f"field_{i:02d}.tif", np.roll(img, 37 * i, axis=1), 1.05)
    out = folder / "katimage-results"
    cache = out / ".cache"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.Popen([sys.executable, "-m", "katimage.cli.main", str(folder), "--workers", workers],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            cwd=tmp_path)  # the installed package, not the source folder
    deadline = time.time() + 60
    while time.time() < deadline and not (cache.is_dir() and list(cache.glob("*.json"))):
        time.sleep(0.02)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode != 0, "the run finished before the signal; make it longer"
    assert b"Traceback" not in err
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".part")]
    assert not leftovers and not (out / "report.json").exists()
    done = len(list(cache.glob("*.json")))
    assert 1 <= done < 12
    from katimage.batch.runner import run_batch

    res = run_batch(folder, workers=1, progress=False)
    assert res.exit_code == 0 and res.report["run"]["cache_hits"] == done


def test_changing_the_estimator_reuses_the_cache(first_run, kat, tmp_path):
    from katimage.batch.runner import run_batch

    cfg = tmp_path / "kat.toml"
    cfg.write_text((kat / "kat.toml").read_text()
                   + '\n[dc]\nestimator = {use = "removal_50", n_boot = 50}\ncompare = ["survival_fit"]\nmatch = true\n')
    shutil.copytree(first_run.out_dir, tmp_path / "out")
    res = run_batch(kat, config=cfg, out=tmp_path / "out", workers=1, progress=False)
    assert res.report["run"]["cache_hits"] == 4 and res.report["run"]["images_measured"] == 0
    rows = res.report["impacts"]
    assert [r["estimator"] for r in rows] == ["removal_50", "survival_fit"]
    assert rows[0]["estimator_params"]["n_boot"] == 50 and rows[0]["diagnostics"]["matched"] is True
    truth = json.loads((kat / "truth.json").read_text())["gamma_J_m2"]
    assert all(abs(r["gamma_J_m2"] / truth - 1) < 0.02 for r in rows), rows
    # a changed pipeline re-measures everything
    cfg.write_text((kat / "kat.toml").read_text() + '\n[pipeline]\nfile = "pipe.toml"\n')
    (tmp_path / "pipe.toml").write_text('[[stages]]\nuse = "otsu"\n[[stages]]\nuse = "label"\n[[stages]]\nuse = "measure"\n')
    res = run_batch(kat, config=cfg, out=tmp_path / "out", workers=1, progress=False)
    assert res.report["run"]["images_measured"] == 4
    assert res.report["provenance"]["config"]["pipeline"]["stages"][0]["use"] == "otsu"


def test_experiment_options(tmp_path):
    from katimage.batch.experiment import load_experiment
    from katimage.errors import ConfigError

    for d in ("b", "a1", "a2"):
        (tmp_path / d).mkdir()
        write_tiff(tmp_path / d / "f.tif", np.zeros((8, 8), np.uint8), 1.0)
    (tmp_path / "b" / "notes.txt").write_text("not an image")
    base = """[particle]\nrho_kg_m3 = 2500.0\nE_Pa = 7e10\nnu = 0.2\n[substrate]\nmaterial = "borosilicate"\n
[calibration]\npx_um = 0.5\n[calibration.files]\n"b/f.tif" = 0.7\n[before]\nimages = "b"\n
[[impact]]\nname = "A"\ndrop_height_m = 0.1\nsigma_drop_height_m = 0.004\nimages = "a1"\n
[[impact]]\nname = "B"\nvelocity_m_s = 2.0\nimages = "a2"\nreference = "A"\n"""
    (tmp_path / "kat.toml").write_text(base)
    exp = load_experiment(tmp_path)
    a, b = exp.impacts
    assert a.velocity_m_s == pytest.approx((2 * 9.80665 * 0.1) ** 0.5) and a.sigma_velocity_m_s == pytest.approx(0.02 * a.velocity_m_s)
    assert b.reference == "A" and exp.before.ignored == ("notes.txt",)
    assert exp.px_um_for(tmp_path / "b" / "f.tif") == 0.7 and exp.px_um_for(tmp_path / "a1" / "f.tif") == 0.5
    assert exp.pair.particle.rho_kg_m3 == 2500.0
    for bad, words in (
        (base.replace('reference = "A"', 'reference = "C"'), "earlier impact"),
        (base.replace('images = "a2"', 'images = "nowhere"'), "does not exist"),
        (base.replace("velocity_m_s = 2.0", "velocity_m_s = 2.0\ndrop_height_m = 1.0"), "exactly one"),
        (base.replace('name = "B"', 'name = "A"'), "used twice"),
        (base.replace('"b/f.tif" = 0.7', '"b/g.tif" = 0.7'), "not a file"),
        (base + "\n[ricm]\nimages = \"b\"\nwavelength = 1\n", None),
    ):
        (tmp_path / "kat.toml").write_text(bad)
        if words is None:  # [ricm] keys are checked by the batch before measuring
            from katimage.batch.contacts import ricm_settings

            with pytest.raises(ConfigError, match="wavelength"):
                ricm_settings(load_experiment(tmp_path))
            continue
        with pytest.raises(ConfigError, match=words):
            load_experiment(tmp_path)


def test_overlay_downsamples_big_images(tmp_path):
    from matplotlib.image import imread

    from katimage.overlay import FLAG_COLOURS, flag_of, render_overlay

    yy, xx = np.mgrid[:2500, :1300]
    labels = np.zeros((2500, 1300), np.int32)
    image = np.full(labels.shape, 200.0)
    for k, (y, x) in enumerate([(400, 300), (1500, 900), (2450, 650)], start=1):
        disc = (yy - y) ** 2 + (xx - x) ** 2 < 120**2
        labels[disc], image[disc] = k, 30.0
    flags = flag_of(np.array([False, False, True]), np.array([True, False, True]))
    assert list(flags) == ["accepted", "unresolved", "edge"]
    render_overlay(tmp_path / "o.png", image, labels, np.array([1, 2, 3]), flags, title="big", max_px=1000)
    png = imread(tmp_path / "o.png")[..., :3]
    assert max(png.shape[:2]) <= 1100
    drawn = png[70:]  # below the title and the legend (0.6 in at 100 dpi)
    for colour in FLAG_COLOURS.values():  # every flag's contour is drawn
        assert np.sum(np.all(np.abs(drawn - np.array(colour)) < 0.02, axis=-1)) > 100


RICM_SCENE = """
[scene]
type = "ricm"
shape_px = [300, 300]
px_um = 0.1
seed = {seed}
[materials]
particle = "316L"
substrate = "UPVC"
[[contacts]]
y_um = {y}
x_um = 15.0
R_um = 25.0
gamma_J_m2 = 8.0
[[effects]]
use = "read_noise"
sigma = 0.01
"""


def test_ricm_contacts(kat, tmp_path, capsys):
    from katimage.synth import ricm as synth_ricm
    from katimage.tomlio import loads_toml

    folder = tmp_path / "rk"
    shutil.copytree(kat, folder, ignore=shutil.ignore_patterns("katimage-results", "effective.toml"))
    (folder / "ricm").mkdir()
    for i, y in enumerate((15.0, 14.0)):
        img, _ = synth_ricm.render(synth_ricm.load(loads_toml(RICM_SCENE.format(seed=i, y=y))))
        write_tiff(folder / "ricm" / f"c{i}.tif", img, 0.1)
    with open(folder / "kat.toml", "a") as fh:
        fh.write('\n[ricm]\nimages = "ricm"\npx_um = 0.1\ndiameter_um = 50.0\nsigma_diameter_um = 0.5\n')
    assert main([str(folder), "--workers", "1"]) == 0
    assert "RICM (Eq. 14): Gamma = " in capsys.readouterr().out
    rep = json.loads((folder / "katimage-results" / "report.json").read_text())
    r = rep["ricm"]
    assert r["status"] == "ok" and r["n"] == 2 and r["method"] == "jkr_fit"
    assert abs(r["gamma_mean_J_m2"] / 8.0 - 1) < 0.05
    lo, hi = r["gamma_interval_J_m2"]
    assert lo < r["gamma_mean_J_m2"] < hi
    assert [im["status"] for im in rep["images"] if im["set"] == "ricm"] == ["ok", "ok"]
    assert (folder / "katimage-results" / "contacts.csv").is_file()
    assert main([str(folder), "--workers", "1"]) == 0  # cached: same answer
    again = json.loads((folder / "katimage-results" / "report.json").read_text())
    assert again["ricm"] == r
