"""Synthetic KAT experiments, the `katimage synth` CLI and TIFF calibration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from katimage.cli.main import main
from katimage.synth import kat_populations, load_scene, simulate_kat_experiment
from katimage.tomlio import dumps_toml, load_toml, loads_toml


def kat_doc(**over):
    doc = {
        "scene": {"type": "kat", "shape_px": [256, 256], "px_um": 1.05, "seed": 11, "fields": 2},
        "population": {"distribution": "lognormal", "median_um": 20.0, "gsd": 1.5, "min_um": 4.0, "count": 40},
        "placement": {"gap_um": 1.0},
        "particle": {"material": "316L"},
        "substrate": {"material": "UPVC"},
        "adhesion": {"gamma_J_m2": 10.0},
        "impact": [{"name": "A", "velocity_m_s": 1.4}],
    }
    doc.update(over)
    return doc


def test_zero_scatter_stay_fraction_is_eq12_criterion_exactly():
    spec = load_scene(kat_doc(impact=[{"name": "A", "velocity_m_s": 1.4}, {"name": "B", "velocity_m_s": 2.9}]))
    pops = kat_populations(spec, n_particles=5000)
    for name in ("A", "B"):
        dc = pops.dc_um[name]
        assert np.array_equal(pops.stays(name), pops.d_um < dc)
        assert pops.stays(name).mean() == np.mean(pops.d_um < dc)
    assert pops.dc_um["B"] < pops.dc_um["A"]
    assert np.all(pops.fate["B"][~pops.stays("A")] == "gone")


def test_true_dc_is_eq12_critical_diameter():
    spec = load_scene(kat_doc(impact=[{"name": "A", "drop_height_m": 0.1}]))
    pops = kat_populations(spec)
    v = np.sqrt(2 * 9.80665 * 0.1)
    pair = spec.pair
    assert pops.v_m_s["A"] == pytest.approx(v, rel=1e-12)
    assert pops.dc_um["A"] * 1e-6 == pytest.approx(pair.dc_from_gamma(10.0, v), rel=1e-12)
    assert pair.gamma_from_dc(pops.dc_um["A"] * 1e-6, v) == pytest.approx(10.0, rel=1e-12)


def test_gamma_scatter_is_lognormal_with_stated_mean_and_cv():
    spec = load_scene(kat_doc(adhesion={"gamma_J_m2": 10.0, "gamma_cv": 0.3}))
    pops = kat_populations(spec, n_particles=40000)
    g = pops.gamma_J_m2
    assert g.mean() == pytest.approx(10.0, rel=0.01)
    assert g.std() / g.mean() == pytest.approx(0.3, rel=0.03)
    dc_i = np.asarray(spec.pair.dc_from_gamma(g, 1.4)) * 1e6
    assert np.array_equal(pops.stays("A"), pops.d_um < dc_i)


def test_table_level_path_is_fast_and_seeded():
    spec = load_scene(kat_doc())
    a = kat_populations(spec, seed=5, n_particles=1000)
    b = kat_populations(spec, seed=5, n_particles=1000)
    c = kat_populations(spec, seed=6, n_particles=1000)
    assert np.array_equal(a.d_um, b.d_um) and not np.array_equal(a.d_um, c.d_um)
    assert len(a.d_um) == 1000


def test_images_show_exactly_the_staying_particles():
    spec = load_scene(kat_doc())  # no effects: images are coverage maps
    exp = simulate_kat_experiment(spec)
    pops = kat_populations(spec)
    assert np.array_equal(exp.populations.fate["A"], pops.fate["A"])
    t = exp.truth
    area = np.pi / 4 * (t["d_um"] / 1.05) ** 2
    for f in range(2):
        here = t["field"] == f
        assert exp.before[f].sum() == pytest.approx(area[here].sum(), rel=1e-9)
        assert exp.after["A"][f].sum() == pytest.approx(area[here & t["stays_A"]].sum(), rel=1e-9)
        # same geometry: a staying particle is at the same place in both images
        for y, x in zip(t["y_um"][here & t["stays_A"]], t["x_um"][here & t["stays_A"]]):
            i, j = int(y / 1.05), int(x / 1.05)
            assert exp.before[f][i, j] == exp.after["A"][f][i, j] == 1.0
        for y, x in zip(t["y_um"][here & ~t["stays_A"]], t["x_um"][here & ~t["stays_A"]]):
            assert exp.after["A"][f][int(y / 1.05), int(x / 1.05)] == 0.0


def test_nuisances_dust_stuck_and_moved():
    spec = load_scene(kat_doc(nuisance={"dust_per_field": 3, "dust_min_um": 2.0, "dust_max_um": 4.0,
                                        "stuck_fraction": 0.3, "moved_fraction": 0.3},
                              population={"distribution": "uniform", "min_um": 5.0, "max_um": 40.0, "count": 60}))
    exp = simulate_kat_experiment(spec)
    fate = exp.populations.fate["A"]
    assert {"stays", "stuck", "moved", "detached"} <= set(fate)
    t, dust = exp.truth, exp.dust
    assert len(dust) == 6 and np.all((dust["d_um"] >= 2) & (dust["d_um"] <= 4))
    area = np.pi / 4 * (t["d_um"] / 1.05) ** 2
    shown = np.isin(fate, ("stays", "stuck", "moved"))
    for f in range(2):
        want = area[(t["field"] == f) & shown].sum() + np.sum(np.pi / 4 * (dust["d_um"][dust["field"] == f] / 1.05) ** 2)
        assert exp.after["A"][f].sum() == pytest.approx(want, rel=2e-3)
    mv = fate == "moved"
    assert np.all(np.hypot(t["y_um_A"][mv] - t["y_um"][mv], t["x_um_A"][mv] - t["x_um"][mv]) > 0)
    assert np.all(t["d_um"][fate == "stuck"] >= exp.populations.dc_um["A"])


def test_kat_scene_round_trip():
    spec = load_scene(kat_doc(effects=[{"use": "appearance"}, {"use": "bit_depth"}],
                              nuisance={"dust_per_field": 2}))
    back = load_scene(loads_toml(dumps_toml(spec.to_dict())))
    assert back == spec


def test_cli_writes_calibrated_experiment(tmp_path):
    import tifffile

    from katimage.imageio import read_micrographs

    scene = tmp_path / "scene.toml"
    doc = kat_doc(effects=[{"use": "appearance"}, {"use": "blur"}, {"use": "shot_noise"}, {"use": "bit_depth"}],
                  impact=[{"name": "A", "velocity_m_s": 1.4}, {"name": "B", "velocity_m_s": 2.9}])
    scene.write_text(dumps_toml(doc))
    out = tmp_path / "out"
    assert main(["synth", str(scene), str(out)]) == 0
    kat = load_toml(out / "kat.toml")
    assert kat == {"particle": {"material": "316L"}, "substrate": {"material": "UPVC"},
                   "calibration": {"px_um": 1.05}, "before": {"images": "before"},
                   "impact": [{"name": "A", "velocity_m_s": 1.4, "images": "after_A"},
                              {"name": "B", "velocity_m_s": 2.9, "images": "after_B"}]}
    assert "[[impact]]" in (out / "kat.toml").read_text()
    truth = json.loads((out / "truth.json").read_text())
    spec = load_scene(doc)
    assert truth["impacts"][0]["d_c_um"] == pytest.approx(spec.pair.dc_from_gamma(10.0, 1.4) * 1e6, rel=1e-12)
    assert truth["gamma_J_m2"] == 10.0 and len(truth["particles"]) == 80
    for folder in ("before", "after_A", "after_B"):
        for f in range(2):
            path = out / folder / f"field_{f:02d}.tif"
            with tifffile.TiffFile(path) as tf:
                page = tf.pages[0]
                num, den = page.tags["XResolution"].value
                assert den / num == pytest.approx(1.05, abs=1e-9)
                assert tf.imagej_metadata["unit"] == "um"
                assert page.dtype == np.uint8
            assert read_micrographs(path)[0].px_um == pytest.approx(1.05, abs=1e-9)
    # same seed -> byte-identical files; refusing to overwrite silently
    first = (out / "after_B" / "field_01.tif").read_bytes()
    assert main(["synth", str(scene), str(out)]) == 2
    assert main(["synth", str(scene), str(out), "--overwrite"]) == 0
    assert (out / "after_B" / "field_01.tif").read_bytes() == first


def test_cli_unknown_scene_type_is_one_line_error(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('[scene]\ntype = "movie"\n')
    assert main(["synth", str(scene), str(tmp_path / "o")]) == 2
    assert "type = 'movie'" in capsys.readouterr().err
