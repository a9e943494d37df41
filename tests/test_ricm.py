"""RICM: optics, rendering truth, edge methods, verdicts, Gamma by Eq. 14, CLI."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from _ricm_checks import assert_dark_zone_radius

from katimage.physics import ContactPair, material
from katimage.registry import available, create
from katimage.ricm.measure import measure_contact, measure_contacts, summarize, window_radius_um
from katimage.ricm.optics import Optics, first_ring_radius_um, fringe_basis, gap_um, reflectance
from katimage.synth.ricm import RicmScene, render

STEEL = Optics(n_sphere="316L", n_substrate=1.54)


def scene(px, a0, R, *, optics=Optics(), effects=(), L=None, off=(0.013, -0.021), seed=1, **kw):
    L = L or 2 * window_radius_um(R, 5.0) + 2
    n = int(round(L / px))
    c = dict(y_um=n * px / 2 + off[0], x_um=n * px / 2 + off[1], R_um=R, a0_um=a0, **kw)
    return RicmScene(shape_px=(n, n), px_um=px, seed=seed, optics=optics, contacts=[c], effects=list(effects))


def fit_one(sc, method="jkr_fit", **mkw):
    img, truth = render(sc)
    res, _, _ = measure_contact(img, (truth["y_px"][0], truth["x_px"][0]), sc.px_um, R_um=truth["R_um"][0],
                                optics=sc.optics, method=create("edge_method", {"use": method, **mkw}), a0_max_um=6.5)
    return res, truth


NOISE = [{"use": "shot_noise", "photons": 2000.0}, {"use": "bit_depth", "bits": 12}]


# ------------------------------------------------------------------ optics
def test_gap_neck_and_far_field():
    a0, R = 3.0, 25.0
    eps = 1e-4 * a0
    h_near = gap_um(a0 + eps, a0, R)
    assert h_near == pytest.approx(4 * a0**2 / (3 * math.pi * R) * math.sqrt(2 * eps / a0), rel=1e-3)
    r = 60.0
    assert gap_um(r, a0, R) == pytest.approx(r**2 / (2 * R) - a0**2 / (3 * R), rel=1e-3)
    assert gap_um(2.0, a0, R) == 0.0
    assert gap_um(5.0, a0, R, "rigid") == pytest.approx(0.5)
    assert gap_um(5.0, a0, R, "hertz") < gap_um(5.0, a0, R, "jkr")


def test_reflectance_phases_and_aperture():
    glass = Optics()
    assert reflectance(0.0, glass) < 0.1 * reflectance(glass.wavelength_um / (4 * glass.n_medium), glass)
    assert math.degrees(np.angle(np.conj(STEEL.r01) * STEEL.r12)) % 360 == pytest.approx(200, abs=8)
    # two-beam is the weak-reflection limit of Airy
    h = np.linspace(0, 1.5, 200)
    assert np.max(np.abs(reflectance(h, glass, "airy") - reflectance(h, glass, "two_beam"))) < 0.01
    # aperture: period stretch 1/(1 - sin^2(alpha/2)) = +7 % for INA 0.5 in air
    assert 1 / (1 - glass.sin2_half_alpha) == pytest.approx(1.072, abs=0.002)
    # the harmonic basis represents the aperture-averaged Airy reflectance
    B = fringe_basis(h, STEEL, 3)
    y = reflectance(h, STEEL, "airy")
    c, *_ = np.linalg.lstsq(B, y, rcond=None)
    assert np.max(np.abs(B @ c - y)) < 5e-3 * np.ptp(y)  # 4th harmonic ~ (r01 r12)^4


def test_first_ring_radius():
    assert first_ring_radius_um(23.0, Optics()) == pytest.approx(2.506, abs=1e-3)


# ------------------------------------------------------------------ rendering truth (issue 3)
@pytest.mark.parametrize("a0", [2.0, 4.5])
def test_rendered_dark_zone_has_stated_a0(a0):
    sc = scene(0.1, a0, 25.0)
    img, truth = render(sc)
    assert_dark_zone_radius(img, truth["y_px"][0], truth["x_px"][0], 0.1, a0)
    assert truth["a0_um"][0] == a0


def test_same_seed_same_image_and_toml_roundtrip():
    sc = scene(0.5, 3.0, 20.0, effects=NOISE)
    a, _ = render(sc)
    b, _ = render(RicmScene.from_dict(sc.to_dict()))
    assert a.dtype == np.uint16 and np.array_equal(a, b)


# ------------------------------------------------------------------ accuracy
@pytest.mark.parametrize("a0,R", [(2.0, 15.0), (4.0, 25.0), (5.5, 35.0)])
def test_jkr_fit_dielectric_fine_pixels(a0, R):
    res, _ = fit_one(scene(0.1, a0, R, effects=[{"use": "blur", "sigma_px": 2.0}, *NOISE]), psf_sigma_um=0.2)
    assert res.status == "ok"
    assert abs(res.a0_um / a0 - 1) < 0.01
    assert res.a0_err_um > 0


def test_jkr_fit_paper_pixels_and_first_ring_bias():
    a0, R = 3.5, 23.0
    sc = scene(0.93, a0, R, effects=NOISE)
    res, _ = fit_one(sc, psf_sigma_um=0.0)
    assert res.status == "ok" and abs(res.a0_um / a0 - 1) < 0.05
    fr, _ = fit_one(sc, "first_ring")
    assert fr.status.startswith("flagged: a0/r1")  # only the model fit counts below 2 r1


def test_jkr_fit_steel():
    a0 = 3.5
    res, _ = fit_one(scene(0.1, a0, 23.0, optics=STEEL, effects=NOISE), psf_sigma_um=0.0)
    assert res.status == "ok" and abs(res.a0_um / a0 - 1) < 0.03


# ------------------------------------------------------------------ verdicts, never a silent wrong number
def test_small_contact_not_resolvable():
    res, _ = fit_one(scene(0.1, 0.8, 25.0, effects=NOISE), psf_sigma_um=0.0)  # a0/r1 = 0.32
    assert res.status.startswith("not resolvable") and res.a0_um == 0.0


def test_low_contrast_gives_verdict_or_flag():
    eff = [{"use": "read_noise", "sigma": 2.0}]
    res, _ = fit_one(scene(0.2, 3.0, 25.0, effects=eff), psf_sigma_um=0.0)
    assert res.status != "ok"
    assert math.isfinite(res.a0_um)


def test_defocus_is_flagged():
    # the PSF is estimated (not given): a blur of 0.8 um comes out as a wide PSF, flagged
    res, _ = fit_one(scene(0.1, 3.0, 25.0, effects=[{"use": "blur", "sigma_px": 8.0}, *NOISE]))
    assert res.status != "ok" and "wide PSF" in res.status
    assert res.extras["psf_sigma_um"] > 0.55


def test_saturation_and_border():
    pair = ContactPair(material("borosilicate"), material("borosilicate"))
    sc = RicmScene(shape_px=(200, 420), px_um=0.2, seed=2, contacts=[
        dict(y_um=20.0, x_um=20.0, R_um=20.0, a0_um=3.0), dict(y_um=20.0, x_um=83.0, R_um=20.0, a0_um=3.0)],
        effects=[{"use": "shot_noise", "photons": 2000.0}, {"use": "bit_depth", "bits": 8, "full_scale": 0.6}])
    img, truth = render(sc)
    t = measure_contacts(img, 0.2, R_um=20.0, pair=pair, centres_px=list(zip(truth["y_px"], truth["x_px"])),
                         method={"use": "jkr_fit", "psf_sigma_um": 0.0})
    st = list(t["status"])
    assert all(s != "ok" for s in st)
    assert any("border" in s for s in st) and any("saturat" in s for s in st)
    assert np.all(np.isfinite(t["a0_um"])) and np.all(np.isfinite(t["gamma_J_m2"]))


# ------------------------------------------------------------------ measure_contacts, Gamma, CLI
def test_measure_contacts_gamma_eq14():
    pair = ContactPair(material("316L"), material("UPVC"))
    sc = RicmScene(shape_px=(300, 560), px_um=0.1, seed=4, optics=STEEL, particle="316L", substrate="UPVC",
                   contacts=[dict(y_um=15.0, x_um=14.0, R_um=23.0, gamma_J_m2=18.0),
                             dict(y_um=15.5, x_um=41.0, R_um=23.0, gamma_J_m2=25.0)], effects=NOISE)
    img, truth = render(sc)
    t = measure_contacts(img, 0.1, R_um=23.0, pair=pair, optics=STEEL, a0_max_um=5.0,
                         method={"use": "jkr_fit", "psf_sigma_um": 0.0})
    assert len(t) == 2 and list(t["status"]) == ["ok", "ok"]
    order = np.argsort(t["x_um"])
    g, ge = t["gamma_J_m2"][order], t["gamma_err_J_m2"][order]
    assert np.all(np.abs(g - truth["gamma_J_m2"]) <= 3 * ge + 1e-12)
    assert np.allclose(t["y_um"][order], truth["y_um"], atol=0.05)
    s = summarize(t)
    assert s["n"] == 2 and s["ci_low"] < s["mean"] < s["ci_high"]
    assert s["status"] == "ok" and s["n_flagged"] == 0 and s["findings"] == []


def test_plugins_registered_and_roundtrip():
    assert {"first_ring", "threshold_area", "jkr_fit"} <= set(available("edge_method"))
    m = create("edge_method", {"use": "jkr_fit", "psf_sigma_um": 0.2})
    assert create("edge_method", m.to_dict()) == m


def test_cli_contact(tmp_path):
    from katimage.cli.main import main
    from katimage.imageio import write_tiff
    from katimage.table import read_csv

    sc = scene(0.2, 3.0, 25.0, effects=NOISE)
    img, _ = render(sc)
    write_tiff(tmp_path / "c.tif", img, 0.2)
    out = tmp_path / "c.csv"
    rc = main(["contact", str(tmp_path / "c.tif"), "--diameter-um", "50", "--particle", "borosilicate",
               "--substrate", "borosilicate", "--csv", str(out), "--a0-max-um", "5", "--psf-sigma-um", "0"])
    assert rc == 0
    t = read_csv(out, required=("image", "y_um", "x_um", "a0_um", "a0_err_um", "R_um", "gamma_J_m2",
                                "gamma_err_J_m2", "method", "status", "wavelength_um", "ina"))
    ok = t.filter(t["status"] == "ok")
    assert len(ok) == 1 and abs(ok["a0_um"][0] / 3.0 - 1) < 0.01
    assert main(["contact", str(tmp_path / "c.tif"), "--csv", str(out)]) == 2  # no R: one-line error


@pytest.mark.parametrize("optics", [Optics(), Optics(n_sphere="316L")], ids=["glass", "316L"])
def test_given_psf_helps_at_one_micron_per_pixel(optics):
    # PSF sigma ~ half a pixel wipes out the outer fringes and the higher harmonics; their
    # free coefficients must stay physical (prior |A_m| <= 2 c0 ...) or a wrong fringe fits
    # as well as the true one (before the prior: 'ambiguous fringe order' or a wrong a0)
    sc = dataclasses.replace(scene(1.0, 3.5, 23.0, optics=optics, effects=NOISE), psf_sigma_um=0.5)
    res, _ = fit_one(sc, psf_sigma_um=0.5)
    assert res.resolved, res.status
    assert abs(res.a0_um / 3.5 - 1) < 0.04
    assert res.extras["fringe_snr"] < 100


def test_sector_spread_enters_the_a0_error_only_when_significant():
    from katimage.plugins.ricm_methods import err_sector_excess

    # F(7, inf) at 5 %: chi2_0.95(7) / 7 = 14.067 / 7 = 2.010
    assert err_sector_excess(1.40, 1.0, 8) == 0.0  # ratio 1.96: the same noise, the covariance stands
    assert err_sector_excess(1.43, 1.0, 8) == 1.43  # ratio 2.04: an anisotropic contact
    assert err_sector_excess(0.5, 0.0, 8) == 0.5  # no covariance: the spread is all there is
    assert err_sector_excess(2.0, 1.0, 2) == 2.0  # too few sectors for a test
