"""RICM accuracy on contacts drawn by the independent renderer (tests/_ricm_truth.py).

The renderer shares nothing with katimage.ricm or katimage.synth (2-D supersampled field,
s/p Fresnel over the illumination cone, 2-D PSF convolution before the pixels, Poisson and
read noise, 12 bit, a 316L index other than katimage's). The fit is told what a user knows
(pixel size, wavelength, the materials, R) and never the PSF, the centre or a0: the centre
comes from the detector. Figures over many contacts: ``benchmarks/bench_ricm.py``.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from _ricm_truth import random_contact, reflectance_table, render_contact

from katimage.physics import ContactPair, material
from katimage.registry import create
from katimage.ricm.measure import measure_contact, measure_contacts, summarize
from katimage.ricm.optics import FRESNEL, Optics, fringe_basis, reflectance

GLASS = Optics()
STEEL = Optics(n_sphere="316L", n_substrate=1.54)
DATA = next((p / "shared" / "data" for p in Path(__file__).resolve().parents[2:4] if (p / "shared" / "data").is_dir()),
            Path(__file__).resolve().parents[2] / "shared" / "data")


def _measure(img, truth, optics, *, start=None, **kw):
    """Detected centre (never the truth), PSF estimated, R and materials given."""
    t = measure_contacts(img, truth["px_um"], R_um=truth["R_um"], optics=optics, max_contacts=1, **kw)
    assert len(t) == 1
    return t


def test_truth_renderer_is_physical():
    # normal incidence, no aperture: the Airy stack of glass on glass in air is dark at contact
    h = np.linspace(0, 0.6, 7)
    I = reflectance_table(h, n0=1.52, n1=1.0, n2=1.51 + 0j, wavelength_um=0.546, ina=1e-9)
    assert I[0] < 1e-4 and I.max() > 0.1
    # with the aperture it differs from katimage's normal-incidence-Fresnel model by about 1 %,
    # but not more (same physics, other approximations)
    I5 = reflectance_table(h, n0=1.52, n1=1.0, n2=1.51 + 0j, wavelength_um=0.546, ina=0.5)
    assert np.max(np.abs(I5 - reflectance(h, GLASS))) < 0.03 * I5.max()
    img, truth = render_contact(0.1, 3.0, 23.0, 0.3, seed=1)
    assert img.dtype == np.uint16 and img.max() < 4095
    c = np.array(img.shape) // 2
    assert img[c[0], c[1]] < 0.2 * img.max()  # dark contact


def test_oblique_fresnel_basis_matches_the_independent_cone_average():
    # katimage's fringe basis with the s/p coefficients of each angle against the truth
    # renderer's own quadrature (written separately): the normal-incidence basis leaves a
    # residual the oblique one removes (glass 8e-4 -> 1.4e-5 of the peak; 316L 3.8e-4 -> 2.3e-4)
    h = np.linspace(0, 1.5, 1501)
    for optics, n2, gain in ((GLASS, 1.51 + 0j, 10.0), (Optics(n_sphere=2.55 + 3.45j, n_substrate=1.54), 2.55 + 3.45j, 1.3)):
        truth = reflectance_table(h, n0=optics.n_substrate, n1=1.0, n2=n2, wavelength_um=0.546, ina=0.5)
        rms = {}
        for fresnel in FRESNEL:
            B = fringe_basis(h, optics, 3, fresnel)
            c, *_ = np.linalg.lstsq(B, truth, rcond=None)
            rms[fresnel] = float(np.sqrt(np.mean((B @ c - truth) ** 2)) / truth.max())
        assert rms["oblique"] * gain < rms["normal"], rms
    # no aperture: both bases are the same (the envelope is 1)
    flat = Optics(ina=0.0)
    assert np.allclose(fringe_basis(h, flat, 3, "oblique"), fringe_basis(h, flat, 3, "normal"), atol=1e-9)


@pytest.mark.parametrize("a0,R,psf,off", [(2.0, 20.0, 0.2, (0.31, -0.12)), (3.6, 25.0, 0.35, (-0.2, 0.4)),
                                          (5.5, 32.0, 0.45, (0.05, 0.27))])
def test_glass_fine_pixels_psf_estimated(a0, R, psf, off):
    img, truth = render_contact(0.1, a0, R, psf, centre_frac=off, seed=int(10 * a0))
    t = _measure(img, truth, GLASS)
    assert t["status"][0] == "ok", t["status"][0]
    assert abs(t["a0_um"][0] / a0 - 1) < 0.01
    assert abs(t["psf_sigma_um"][0] / psf - 1) < 0.2
    assert abs(t["y_um"][0] - (truth["y_px"] + 0.5) * 0.1) < 0.02  # detector + refinement: 0.2 px
    # the estimates agree with the truth within their own uncertainties (the PSF's minimum
    # is found off the nodes; before, it sat up to 5 standard errors away)
    assert abs(t["psf_sigma_um"][0] - psf) < 3 * t["psf_err_um"][0] + 1e-3
    assert abs(t["a0_um"][0] - a0) < 3 * t["a0_err_um"][0]


def test_steel_fine_pixels_psf_estimated():
    img, truth = render_contact(0.1, 3.2, 23.0, 0.3, sphere="316L", n_substrate=1.54, centre_frac=(0.2, 0.1), seed=5)
    t = _measure(img, truth, STEEL)
    assert t["status"][0] == "ok", t["status"][0]
    assert abs(t["a0_um"][0] / 3.2 - 1) < 0.03
    assert abs(t["psf_sigma_um"][0] / 0.3 - 1) < 0.2


def test_centre_found_from_a_detection_several_pixels_off():
    # large 316L contact at 0.1 um/px: the detector can be 4 px off (measured); the
    # refinement reaches 0.4 r1 and brings it back, and a0 follows
    img, truth = render_contact(0.1, 5.5, 15.5, 0.3, sphere="316L", n_substrate=1.54, centre_frac=(0.2, -0.3), seed=31)
    c = (truth["y_px"] + 1.6, truth["x_px"] + 4.0)
    m = create("edge_method", {"use": "jkr_fit", "psf_sigma_um": 0.3, "n_sectors": 1})
    res, _, _ = measure_contact(img, c, 0.1, R_um=15.5, optics=STEEL, method=m)
    assert res.extras["centre_shift_px"] == pytest.approx(math.hypot(1.6, 4.0), abs=0.2)
    assert abs(res.a0_um / 5.5 - 1) < 0.005


def test_paper_optics_psf_estimated():
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(2):
        img, truth = random_contact(rng, px_um=0.93, a0_um=(3.0, 4.0), R_um=(20.0, 26.0), psf_um=(0.15, 0.5))
        t = _measure(img, truth, GLASS)
        assert not t["status"][0].startswith("not resolvable"), t["status"][0]
        errs.append(abs(t["a0_um"][0] / truth["a0_um"] - 1))
        # the interval is honest: the truth within 3 standard uncertainties
        assert abs(t["a0_um"][0] - truth["a0_um"]) < 3 * t["a0_err_um"][0] + 1e-9
    assert max(errs) < 0.05


def test_psf_uncertainty_enters_a0_uncertainty():
    img, truth = render_contact(0.93, 3.5, 23.0, 0.3, centre_frac=(0.1, -0.2), seed=9)
    est = _measure(img, truth, GLASS)
    assert est["psf_err_um"][0] > 0 and est["a0_err_psf_um"][0] > 0
    assert est["a0_err_um"][0] >= est["a0_err_psf_um"][0]
    given = _measure(img, truth, GLASS, method={"use": "jkr_fit", "psf_sigma_um": 0.3})
    assert given["psf_err_um"][0] == 0 and given["a0_err_psf_um"][0] == 0
    # a given PSF with an uncertainty is propagated too
    unc = _measure(img, truth, GLASS, method={"use": "jkr_fit", "psf_sigma_um": 0.3, "psf_err_um": 0.1})
    assert unc["a0_err_psf_um"][0] > 0 and unc["a0_err_um"][0] > given["a0_err_um"][0]


def test_centre_refinement_from_a_start_one_pixel_off():
    img, truth = render_contact(0.93, 3.5, 23.0, 0.3, centre_frac=(0.3, -0.25), seed=11)
    c = (truth["y_px"] + 1.0, truth["x_px"] - 0.7)
    m = create("edge_method", {"use": "jkr_fit", "psf_sigma_um": 0.3})
    res, _, _ = measure_contact(img, c, 0.93, R_um=23.0, optics=GLASS, method=m)
    assert res.extras["centre_shift_px"] == pytest.approx(math.hypot(1.0, 0.7), abs=0.25)
    assert abs(res.a0_um / 3.5 - 1) < 0.03
    off = create("edge_method", {"use": "jkr_fit", "psf_sigma_um": 0.3, "refine_centre": False})
    bad, _, _ = measure_contact(img, c, 0.93, R_um=23.0, optics=GLASS, method=off)
    assert bad.status != "ok" or abs(bad.a0_um / 3.5 - 1) > abs(res.a0_um / 3.5 - 1)


def test_R_sensitivity_propagated_and_wrong_R_flagged():
    img, truth = render_contact(0.1, 3.0, 23.0, 0.25, centre_frac=(0.1, 0.2), seed=13)
    pair = ContactPair(material("borosilicate"), material("borosilicate"))
    m = {"use": "jkr_fit", "psf_sigma_um": 0.25}
    t0 = measure_contacts(img, 0.1, R_um=23.0, pair=pair, method=m, max_contacts=1)
    t1 = measure_contacts(img, 0.1, R_um=23.0, R_err_um=1.0, pair=pair, method=m, max_contacts=1)
    da0_dR = t1["da0_dR"][0]
    assert da0_dR > 0  # a larger R needs a larger a0 to put the rings where they are
    rel = math.hypot(3 * t1["a0_err_um"][0] / t1["a0_um"][0], (3 * 23.0 / t1["a0_um"][0] * da0_dR - 2) / 23.0)
    assert t1["gamma_err_J_m2"][0] == pytest.approx(rel * t1["gamma_J_m2"][0], rel=1e-6)
    assert t1["gamma_err_J_m2"][0] > t0["gamma_err_J_m2"][0]
    # R fitted from the ring spacing around a given R that is 25 % too large: flagged
    fit = {"use": "jkr_fit", "psf_sigma_um": 0.25, "fit_R": True}
    good = measure_contacts(img, 0.1, R_um=23.0, R_err_um=0.5, method=fit, max_contacts=1)
    wrong = measure_contacts(img, 0.1, R_um=28.75, R_err_um=0.5, method=fit, max_contacts=1)
    assert "disagrees" not in good["status"][0] and abs(good["R_um"][0] / 23.0 - 1) < 0.05
    assert "disagrees with the given" in wrong["status"][0]


def test_summary_counts_flags_and_refuses_without_accepted_contacts():
    from katimage.table import Table

    def table(statuses):
        n = len(statuses)
        return Table({"status": np.array(statuses, dtype=str), "gamma_J_m2": np.arange(1.0, n + 1)})

    s = summarize(table(["ok", "flagged: poor fit (reduced chi2 = 9.1: ...)", "ok",
                         "flagged: poor fit (reduced chi2 = 5.0: ...); uncertain a0 (7%)",
                         "not resolvable: a0/r1 = 0.31 < 0.5: contact smaller than the first Newton ring"]))
    assert s["n"] == 2 and s["mean"] == 2.0  # ok contacts only (rows 1 and 3)
    assert (s["n_total"], s["n_flagged"], s["n_not_resolvable"]) == (5, 2, 1)
    assert s["flag_reasons"] == {"poor_fit": 2, "uncertain_a0": 1}
    assert s["not_resolvable_reasons"] == {"smaller_than_ring": 1}
    assert s["status"] == "warning" and "2 of 5 contacts flagged" in s["verdict"]
    none = summarize(table(["flagged: poor fit (reduced chi2 = 40: ...)"] * 3))
    assert none["n"] == 0 and none["status"] == "refused"
    assert [f["code"] for f in none["findings"]][0] == "no_accepted_contacts"
    # most candidates without fringes: not an RICM image, even if one fit looks ok
    blobs = summarize(table(["ok"] + ["flagged: no fringes beyond the first ring (delta chi2 = 0.3): ..."] * 2
                            + ["not resolvable: fringe contrast too low (amplitude/noise = 0.2)"]))
    assert blobs["n"] == 0 and blobs["status"] == "refused" and blobs["findings"][0]["code"] == "not_ricm"
    assert summarize(table([]))["status"] == "refused"
    # one accepted contact: no spread, no interval of the mean; its own uncertainty instead (never "+- 0")
    from katimage.ricm.measure import summary_line

    one = table(["ok", "flagged: poor fit (reduced chi2 = 9.1: ...)"])
    one = Table({**{c: one[c] for c in one.columns}, "gamma_err_J_m2": np.array([0.25, 0.5])})
    s1 = summarize(one)
    assert s1["n"] == 1 and s1["sd"] is None and s1["ci_low"] is None and s1["u_one"] == 0.25
    line = summary_line(s1)
    assert "Gamma = 1 +- 0.25 J/m2" in line and "one contact" in line and "+- 0 " not in line, line
    assert "no interval" in summary_line(summarize(table(["ok"])))  # no _err_ column: no uncertainty claimed
    assert "sd between contacts" in summary_line(s) and "n = 2" in summary_line(s)


def test_not_an_ricm_image_gives_no_gamma():
    path = DATA / "blobs" / "blobs.tif"
    if not path.exists():
        pytest.skip(f"shared data not found at {path}")
    from katimage.imageio import read_micrographs

    mg = read_micrographs(path, 0.2)[0]
    pair = ContactPair(material("borosilicate"), material("borosilicate"))
    t = measure_contacts(mg.data, 0.2, R_um=23.0, pair=pair, max_contacts=6,
                         method={"use": "jkr_fit", "psf_sigma_um": 0.2})
    s = summarize(t)
    assert s["n"] == 0 and s["status"] == "refused", list(t["status"])
    assert s["findings"][0]["code"] in ("not_ricm", "no_contacts")


def test_cli_psf_from_reference_image_and_honest_summary(tmp_path, capsys):
    from katimage.cli.main import main
    from katimage.imageio import write_tiff
    from katimage.table import read_csv

    ref, _ = render_contact(0.2, 3.5, 23.0, 0.3, centre_frac=(0.2, -0.1), seed=21)
    img, truth = render_contact(0.2, 2.8, 23.0, 0.3, centre_frac=(-0.3, 0.2), seed=22)
    write_tiff(tmp_path / "ref.tif", ref, 0.2)
    write_tiff(tmp_path / "c.tif", img, 0.2)
    out = tmp_path / "c.csv"
    args = ["contact", str(tmp_path / "c.tif"), "--diameter-um", "46", "--particle", "borosilicate",
            "--substrate", "borosilicate", "--csv", str(out), "--a0-max-um", "5"]
    assert main(args + ["--psf-from", str(tmp_path / "ref.tif")]) == 0
    text = capsys.readouterr().out
    sigma = float(text.split("sigma = ")[1].split()[0])
    assert abs(sigma / 0.3 - 1) < 0.2, text
    t = read_csv(out)
    assert t["status"][0] == "ok" and abs(t["a0_um"][0] / 2.8 - 1) < 0.02
    assert t["psf_sigma_um"][0] == pytest.approx(sigma, abs=5e-4) and t["psf_err_um"][0] > 0
    assert "1 contacts: 1 ok, 0 flagged, 0 not resolvable" in text and "Eq. 14 over 1 ok contact: Gamma = " in text
    assert "from one contact, n = 1: no spread" in text and "+/- 0 " not in text
    # an image without fringes: a verdict, never a Gamma
    flat = np.random.default_rng(0).poisson(2000, (150, 150)).astype(np.uint16)
    write_tiff(tmp_path / "flat.tif", flat, 0.2)
    assert main(["contact", str(tmp_path / "flat.tif"), "--diameter-um", "46", "--particle", "borosilicate",
                 "--substrate", "borosilicate", "--csv", str(tmp_path / "f.csv"), "--psf-sigma-um", "0.3"]) == 0
    text = capsys.readouterr().out
    assert "Gamma (Eq. 14" not in text and "refused" in text


@pytest.mark.slow
def test_table_interval_covers_unseen_contacts_at_its_level():
    """The contact table's 90 % interval (a0_p05_um .. a0_p95_um) on 16 independent contacts.

    bench_ricm.py measures the coverage on 100 contacts (README); here it must not fall far
    below its level: with a true coverage of 0.9, 12 or more of 16 happen in 98 % of runs.
    """
    from katimage.ricm.measure import A0_INTERVAL_LEVEL

    rng = np.random.default_rng(404)
    cases = [(0.1, (1.5, 6.0), (15.0, 35.0), "glass"), (0.1, (1.5, 6.0), (15.0, 35.0), "316L"),
             (0.6, (1.5, 6.0), (15.0, 35.0), "glass"), (0.93, (3.0, 4.0), (20.0, 26.0), "glass")]
    inside = []
    for px, a0, R, sphere in cases:
        for _ in range(4):
            img, truth = random_contact(rng, px_um=px, a0_um=a0, R_um=R, psf_um=(0.15, 0.5), sphere=sphere)
            t = _measure(img, truth, STEEL if sphere == "316L" else GLASS)
            if t["status"][0].startswith("not resolvable"):
                continue
            lo, hi, a, s = (float(t[k][0]) for k in ("a0_p05_um", "a0_p95_um", "a0_um", "a0_err_um"))
            k = hi - a
            assert lo <= a <= hi and k == pytest.approx(a - lo, rel=1e-9) and k == pytest.approx(1.645 * s, rel=1e-3)
            inside.append(lo <= truth["a0_um"] <= hi)
    assert A0_INTERVAL_LEVEL == 0.90
    assert len(inside) >= 15, f"only {len(inside)} of 16 contacts resolved"
    assert sum(inside) >= 12, f"the 90 % interval covered {sum(inside)} of {len(inside)} unseen contacts"
