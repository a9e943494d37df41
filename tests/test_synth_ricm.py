"""``katimage synth`` for RICM scenes: written files, calibration, truth, reproducibility, the demo."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _ricm_checks import assert_dark_zone_radius

from katimage.cli.main import main
from katimage.errors import ConfigError
from katimage.imageio import read_micrographs
from katimage.physics import ContactPair, material
from katimage.ricm.optics import first_ring_radius_um
from katimage.synth import load_scene, synthesize
from katimage.synth.ricm import render
from katimage.table import read_csv
from katimage.tomlio import dumps_toml, load_toml, loads_toml

PAIR = ContactPair(material("316L"), material("UPVC"))
DEMO = Path(__file__).resolve().parents[1] / "sample_images" / "kat"


def ricm_doc(effects=None, seed=3):
    """Two 316L spheres (R = 12 um) on UPVC at 0.1 um/px: one given by Gamma, one by a0."""
    return {
        "scene": {"type": "ricm", "shape_px": [230, 480], "px_um": 0.1, "seed": seed},
        "optics": {"n_substrate": 1.54, "n_sphere": "316L"},
        "materials": {"particle": "316L", "substrate": "UPVC"},
        "contacts": [{"y_um": 11.52, "x_um": 11.47, "R_um": 12.0, "gamma_J_m2": 17.2},
                     {"y_um": 11.46, "x_um": 36.03, "R_um": 12.0, "a0_um": 3.0}],
        "effects": [{"use": "blur", "sigma_px": 2.0}, {"use": "shot_noise", "photons": 2000.0},
                    {"use": "bit_depth", "bits": 12}] if effects is None else effects,
    }


def test_cli_round_trip_calibration_truth_and_contact_measurement(tmp_path):
    import tifffile

    from katimage.ricm.measure import measure_contacts

    doc = ricm_doc()
    (tmp_path / "scene.toml").write_text(dumps_toml(doc))
    out = tmp_path / "out"
    assert main(["synth", str(tmp_path / "scene.toml"), str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["contacts.tif", "diameters.csv", "truth.json"]
    with tifffile.TiffFile(out / "contacts.tif") as tf:
        num, den = tf.pages[0].tags["XResolution"].value
        assert den / num == pytest.approx(0.1, abs=1e-9) and tf.imagej_metadata["unit"] == "um"
    mg = read_micrographs(out / "contacts.tif")[0]
    scene = load_scene(doc)
    image, _ = render(scene)
    assert mg.px_um == pytest.approx(0.1, abs=1e-9) and mg.data.dtype == np.uint16 and np.array_equal(mg.data, image)

    truth = json.loads((out / "truth.json").read_text())
    assert truth["type"] == "ricm" and truth["image"] == "contacts.tif" and truth["px_um"] == 0.1
    assert truth["optics"]["n_substrate"] == 1.54 and truth["optics"]["n_sphere"] == "2.7+3.7j"
    assert truth["materials"]["K_Pa"] == pytest.approx(PAIR.K_Pa, rel=1e-12)
    c0, c1 = truth["contacts"]
    assert c0["a0_um"] == pytest.approx(PAIR.a0_from_gamma(17.2, 12e-6) * 1e6, rel=1e-12)
    assert (c0["gamma_J_m2"], c0["gamma_source"]) == (17.2, "given")
    assert c1["a0_um"] == 3.0 and c1["gamma_source"] == "eq14"
    assert c1["gamma_J_m2"] == pytest.approx(PAIR.gamma_from_a0(3e-6, 12e-6), rel=1e-12)
    assert c0["r1_um"] == pytest.approx(first_ring_radius_um(12.0, scene.optics), rel=1e-12)
    assert c0["d_um"] == 24.0 and c0["y_px"] == pytest.approx(11.52 / 0.1 - 0.5)
    assert load_scene(truth["scene"]) == scene
    diam = read_csv(out / "diameters.csv")
    assert list(diam["d_um"]) == [24.0, 24.0] and list(diam["x_um"]) == [11.47, 36.03]

    # the written image through `katimage contact`: a0 and Gamma of both contacts (issue 6 acceptance)
    csv = tmp_path / "contacts.csv"
    assert main(["contact", str(out / "contacts.tif"), "--diameter-um", "24", "--particle", "316L", "--substrate",
                 "UPVC", "--n-sphere", "316L", "--n-substrate", "1.54", "--psf-sigma-um", "0.2",
                 "--csv", str(csv)]) == 0
    got = read_csv(csv)
    assert len(got) == 2 and set(got["status"]) == {"ok"}
    for c in (c0, c1):
        k = int(np.argmin(np.hypot(got["y_um"] - c["y_um"], got["x_um"] - c["x_um"])))
        assert got["a0_um"][k] == pytest.approx(c["a0_um"], rel=0.03)
        assert abs(got["gamma_J_m2"][k] - c["gamma_J_m2"]) <= 3 * got["gamma_err_J_m2"][k]
    # diameters.csv is a focus table: it pairs each contact with its sphere by position
    t = measure_contacts(mg.data, mg.px_um, focus=diam, pair=PAIR, optics=scene.optics,
                         method={"use": "jkr_fit", "psf_sigma_um": 0.2})
    assert list(t["R_um"]) == [12.0, 12.0] and set(t["status"]) == {"ok"}


def test_same_seed_byte_identical_files_other_seed_other_image(tmp_path):
    doc = ricm_doc()
    a, b, c = (synthesize(doc, tmp_path / n, seed=s) for n, s in (("a", None), ("b", None), ("c", 4)))
    assert [p.name for p in a] == ["contacts.tif", "diameters.csv", "truth.json"]
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()
    assert a[0].read_bytes() != c[0].read_bytes()


def test_noise_free_written_image_has_the_stated_a0(tmp_path):
    doc = ricm_doc(effects=[])
    doc["contacts"] = [{"y_um": 11.52, "x_um": 11.47, "R_um": 12.0, "a0_um": 3.3}]
    doc["scene"]["shape_px"] = [230, 230]
    synthesize(doc, tmp_path)
    mg = read_micrographs(tmp_path / "contacts.tif")[0]
    c = json.loads((tmp_path / "truth.json").read_text())["contacts"][0]
    assert mg.data.dtype == np.float32
    assert_dark_zone_radius(mg.data.astype(np.float64), c["y_px"], c["x_px"], mg.px_um, c["a0_um"])


def test_kat_scene_passes_its_ricm_table_to_kat_toml():
    from katimage.synth.kat import kat_toml_text

    doc = load_toml(DEMO / "scene.toml")
    spec = load_scene(doc)
    kat = loads_toml(kat_toml_text(spec))
    assert kat["ricm"] == doc["ricm"] and kat["impact"][0]["images"] == "after"
    assert load_scene(spec.to_dict()) == spec
    with pytest.raises(ConfigError, match="images"):
        load_scene({**doc, "ricm": {"diameter_um": 40.0}})


def test_demo_ricm_images_are_what_their_scene_renders(tmp_path):
    folder = DEMO / "ricm"
    files = synthesize(folder / "scene.toml", tmp_path)
    for f in files:
        assert f.read_bytes() == (folder / f.name).read_bytes(), f.name
    kat = load_toml(DEMO / "kat.toml")
    assert kat["ricm"]["images"] == "ricm"
    truth = json.loads((folder / "truth.json").read_text())
    assert {c["R_um"] for c in truth["contacts"]} == {kat["ricm"]["diameter_um"] / 2}


def test_optical_psf_is_applied_before_the_pixels_and_checked():
    # [render] psf_sigma_um blurs the intensity, then the pixels integrate it: the same as an
    # independent route (10x finer render, pixel-image Gaussian, 10x10 binning)
    base = {"scene": {"shape_px": [40, 40], "px_um": 1.0, "seed": 1},
            "contacts": [{"y_um": 20.37, "x_um": 19.79, "R_um": 23.0, "a0_um": 3.0}]}
    img = render(load_scene({**base, "scene": {**base["scene"], "type": "ricm"}, "render": {"psf_sigma_um": 0.5}})).image
    fine = load_scene({**base, "scene": {"type": "ricm", "shape_px": [400, 400], "px_um": 0.1, "seed": 1},
                       "effects": [{"use": "blur", "sigma_px": 5.0}]})
    ref = render(fine).image.reshape(40, 10, 40, 10).mean(axis=(1, 3))
    assert np.abs(img - ref).max() < 1e-3 * np.ptp(ref)
    with pytest.raises(ConfigError, match="psf_sigma_um"):
        load_scene({**base, "scene": {**base["scene"], "type": "ricm"}, "render": {"psf_sigma_um": -1.0}})
