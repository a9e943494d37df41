"""Trust (issue 14): image verdicts, data bars and roi, microscope calibration, d_C sanity.

Scenes here are drawn with numpy/scipy only (nothing from katimage.synth): discs with a
blur, a highlight, a gradient and noise, placed at random. Real images come from
``../shared/data`` (tests skip with the reason when the folder is absent).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage as ndi

from katimage.errors import CalibrationError, ConfigError
from katimage.segment import Pipeline, default_pipeline
from katimage.segment.checks import image_findings
from katimage.segment.roi import find_data_bar, resolve_roi, run_pipeline

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("KATIMAGE_SHARED_DATA", ROOT.parent / "shared" / "data"))
SEM = DATA / "sem_sio2"
SEM_10K = SEM / "R5 K3Me3 SiO2_2-3_10000.TIF"
DEMO = ROOT / "sample_images" / "kat"
need_sem = pytest.mark.skipif(not SEM.is_dir(), reason=f"reference images not found at {SEM}")


# ---------------------------------------------------------------------------- scenes

def scene(rng, *, shape=(512, 512), n=60, d_px=(18.0, 30.0), blur_px=1.0, noise=4.0, bg=60.0, fg=170.0,
          highlight=True, gradient=8.0):
    """Bright discs at random non-overlapping places, blurred, with a highlight, a gradient and noise."""
    h, w = shape
    img = np.full(shape, bg, float)
    yy, xx = np.mgrid[:h, :w]
    placed = []
    for _ in range(n * 20):
        if len(placed) >= n:
            break
        d = rng.uniform(*d_px)
        y, x = rng.uniform(0, h), rng.uniform(0, w)
        if any(np.hypot(y - py, x - px) < (d + pd) / 2 + 2 for py, px, pd in placed):
            continue
        placed.append((y, x, d))
        r2 = (yy - y) ** 2 + (xx - x) ** 2
        img[r2 <= (d / 2) ** 2] = fg
        if highlight:
            hl = (yy - y + d / 6) ** 2 + (xx - x + d / 6) ** 2 <= (d / 8) ** 2
            img[hl] = fg + 50
    img = ndi.gaussian_filter(img, blur_px) + gradient * (xx / w) + rng.normal(0, noise, shape)
    return np.clip(img, 0, 255).astype(np.uint8), placed


def codes(res):
    return [f.code for f in res.findings]


# ---------------------------------------------------------------------------- false alarms

def test_no_verdict_on_the_demo_fields():
    pipe = default_pipeline()
    from katimage.imageio import read_micrographs

    files = sorted(DEMO.glob("before/*.tif")) + sorted(DEMO.glob("after/*.tif"))
    assert len(files) == 8
    for f in files:
        (mg,) = read_micrographs(f)
        res = run_pipeline(pipe, mg.data, mg.px_um, name=mg.name)
        assert res.findings == [], (f.name, [x.line() for x in res.findings])
        assert res.status == "ok"


def test_no_verdict_on_accurate_random_scenes():
    """40 scenes at 12-60 px per diameter, noise, a PSF up to 0.1 d, highlight and gradient: no finding fires."""
    pipe = default_pipeline()
    fired = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        lo = rng.uniform(12, 30)
        img, _ = scene(rng, n=int(rng.integers(5, 60)), d_px=(lo, 2 * lo), noise=rng.uniform(2, 8),
                       blur_px=rng.uniform(0.7, max(0.8, 0.1 * lo)))
        res = pipe.run(img, 1.0, keep_intermediates=False)
        if res.findings:
            fired.append((seed, codes(res)))
    assert not fired


# ---------------------------------------------------------------------------- each case fires

def test_noise_only_field_is_flagged():
    """A near-empty field: global Otsu splits the noise (the issue-13 case) -> specks and threshold in the noise."""
    rng = np.random.default_rng(3)
    img = np.clip(100 + rng.normal(0, 5, (512, 512)), 0, 255).astype(np.uint8)
    res = default_pipeline().run(img, 1.0)
    # the default threshold keeps out of the noise floor, so only a few specks remain; none is a
    # resolved particle, and the image says so instead of reporting a PSD
    assert res.status != "ok"
    assert not np.any(np.asarray(res.table["resolved"], bool))
    assert {"all_unresolved", "specks", "threshold_in_noise"} & set(codes(res))


def test_particles_below_the_limit_are_refused_with_a_fix():
    rng = np.random.default_rng(4)
    img, _ = scene(rng, n=80, d_px=(5.0, 7.0), blur_px=0.7, noise=3.0, highlight=False)
    res = default_pipeline().run(img, 0.5)
    f = {x.code: x for x in res.findings}
    assert "all_unresolved" in f and res.status == "refused"
    assert "below the resolution limit of 10 px" in f["all_unresolved"].message
    assert "magnification" in f["all_unresolved"].fix


def test_swapped_polarity_is_suspected():
    """Dense bright discs measured as dark particles: the background is cut into cells."""
    rng = np.random.default_rng(5)
    img, _ = scene(rng, n=400, d_px=(24.0, 34.0), noise=3.0)
    pipe = Pipeline.from_dict({"stages": [{"use": "gaussian", "sigma_px": 1.0}, {"use": "otsu", "polarity": "dark"},
                                          {"use": "watershed"}, {"use": "label"}, {"use": "measure"}]})
    res = pipe.run(img, 1.0)
    assert "polarity_suspect" in codes(res), res.info["checks"]
    assert "polarity_suspect" not in codes(default_pipeline().run(img, 1.0))


def test_fragments_inside_a_hull_are_flagged():
    """C-shaped particles with a separate dot in their opening: the dot lies inside the C's hull."""
    rng = np.random.default_rng(6)
    h = w = 512
    img = np.full((h, w), 50.0)
    yy, xx = np.mgrid[:h, :w]
    for cy in range(40, h - 40, 80):
        for cx in range(40, w - 40, 80):
            r = np.hypot(yy - cy, xx - cx)
            ang = np.arctan2(yy - cy, xx - cx)
            img[(r > 18) & (r < 28) & (np.abs(ang) > 0.6)] = 180
            img[r < 7] = 180
    img = np.clip(ndi.gaussian_filter(img, 1.0) + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    res = default_pipeline().run(img, 1.0)
    assert "fragmented" in codes(res), res.info["checks"]
    assert res.info["checks"]["n_fragments"] >= 30


def test_wide_psf_is_flagged():
    rng = np.random.default_rng(14)
    img, _ = scene(rng, n=60, d_px=(16.0, 20.0), blur_px=5.4, noise=2.0)  # PSF sd 0.3 d
    res = default_pipeline().run(img, 1.0)
    assert "blurred" in codes(res), res.info["checks"]
    sharp, _ = scene(np.random.default_rng(14), n=60, d_px=(16.0, 20.0), blur_px=1.0, noise=2.0)
    assert "blurred" not in codes(default_pipeline().run(sharp, 1.0))


def test_low_contrast_is_flagged():
    rng = np.random.default_rng(7)
    img, _ = scene(rng, n=40, d_px=(24.0, 34.0), bg=100, fg=108, noise=4.0, highlight=False, gradient=0)
    res = default_pipeline().run(img, 1.0)
    assert "low_contrast" in codes(res), res.info["checks"]


def test_nearly_full_frame_is_flagged():
    rng = np.random.default_rng(8)
    img = np.full((256, 256), 180.0)
    img[100:110, 100:110] = 40  # a few dark gaps: bright "particles" fill the frame
    img = np.clip(img + rng.normal(0, 3, img.shape), 0, 255).astype(np.uint8)
    pipe = Pipeline.from_dict({"stages": [{"use": "otsu", "polarity": "bright"}, {"use": "label"}, {"use": "measure"}]})
    assert "nearly_full" in codes(pipe.run(img, 1.0))


def test_scale_bar_in_the_measured_image_is_flagged():
    rng = np.random.default_rng(9)
    img, _ = scene(rng, n=20, d_px=(24.0, 30.0))
    img[450:456, 60:300] = 250  # a burnt-in scale bar line
    res = run_pipeline(default_pipeline(), img, 1.0, detect_bar=False)
    assert "scale_bar" in codes(res)


def test_polarity_weak_from_the_stage_info():
    fig = {"n_objects": 10, "n_unresolved": 0, "unresolved_share": 0.0, "median_px_per_d": 20.0, "min_px_per_d": 10.0,
           "coverage": 0.2, "background_connected": 1.0, "n_fragments": 0, "fragment_share": 0.0, "noise_sd": 1.0,
           "contrast_noise": 30.0, "threshold_k": 20.0, "polarity_confidence": 0.2, "n_scale_bar": 0, "n_specks": 0, "speck_share": 0.0, "speck_px": 5.0, "blur_per_d": 0.05}
    assert [f.code for f in image_findings(fig)] == ["polarity_weak"]
    fig["polarity_confidence"] = 0.9
    assert image_findings(fig) == []


# ---------------------------------------------------------------------------- data bar and roi

def _with_bar(rng):
    img, _ = scene(rng, shape=(400, 600), n=30)
    img[340:380, 20:580] = 0  # the bar, 20 px above the bottom edge
    img[348:360, 40:200] = 255  # "text"
    img[366:370, 300:450] = 255  # scale bar
    return img


def test_data_bar_found_and_left_out():
    rng = np.random.default_rng(10)
    img = _with_bar(rng)
    assert find_data_bar(img) == ("bottom", 340, 380)
    res = run_pipeline(default_pipeline(), img, 1.0)
    assert codes(res)[0] == "data_bar"
    assert res.info["roi"]["y1"] == 340 and res.labels.shape == (340, 600)
    assert "scale_bar" not in codes(res)
    assert np.all(np.asarray(res.table["image_h_px"]) == 340)
    clean, _ = scene(np.random.default_rng(10), shape=(400, 600), n=30)
    assert find_data_bar(clean) is None
    drawing = np.full((300, 300), 255, np.uint8)
    drawing[100:140, 100:140] = 0  # noise-free drawing: flat everywhere, no bar
    assert find_data_bar(drawing) is None


@need_sem
def test_sem_sio2_data_bars():
    from katimage.imageio import read_micrographs

    files = sorted(SEM.glob("*.TIF"))
    assert len(files) == 9
    for f in files:
        (mg,) = read_micrographs(f, px_um=0.045)
        assert find_data_bar(mg.data) == ("bottom", 423, 463), f.name


def test_explicit_roi_rectangle_and_mask(tmp_path):
    rng = np.random.default_rng(11)
    img, _ = scene(rng, n=40)
    pipe = default_pipeline()
    full = pipe.run(img, 0.5)
    res = run_pipeline(pipe, img, 0.5, roi="100,50,400,450")
    assert res.labels.shape == (300, 400) and res.info["roi"]["source"] == "roi"
    y = np.asarray(res.table["y_um"]) / 0.5
    x = np.asarray(res.table["x_um"]) / 0.5
    assert y.min() >= 100 and y.max() <= 400 and x.min() >= 50 and x.max() <= 450
    # interior particles of the crop are the same particles as in the full image
    keep = ~np.asarray(res.table["edge"])
    fy, fx = np.asarray(full.table["y_um"]), np.asarray(full.table["x_um"])
    for yy, xx in zip(np.asarray(res.table["y_um"])[keep], np.asarray(res.table["x_um"])[keep]):
        assert np.min(np.hypot(fy - yy, fx - xx)) < 0.5
    with pytest.raises(ConfigError, match="reaches outside"):
        resolve_roi(img, "0,0,600,600")
    with pytest.raises(ConfigError, match="y0,x0,y1,x1"):
        resolve_roi(img, "5,5,1,1")
    from katimage.imageio import write_tiff

    m = np.zeros(img.shape, np.uint8)
    m[100:400, 50:450] = 255
    write_tiff(tmp_path / "mask.tif", m, 1.0)
    rm = run_pipeline(pipe, img, 0.5, roi=str(tmp_path / "mask.tif"))
    assert rm.labels.shape == (300, 400)
    assert len(rm.table) == len(res.table)


# ---------------------------------------------------------------------------- calibration

@need_sem
def test_fei_display_resolution_refused_and_magnification_table():
    from katimage.imageio import read_micrographs

    with pytest.raises(CalibrationError) as exc:
        read_micrographs(SEM_10K)
    msg = str(exc.value)
    assert "\n" not in msg and "display resolution" in msg and "--magnification-table" in msg and "10000x" in msg
    (mg,) = read_micrographs(SEM_10K, magnification_table=SEM / "ConversionFactors.csv")
    assert mg.px_um == pytest.approx(0.04505, abs=5e-6)
    assert mg.calibration_source == "magnification table"


@need_sem
def test_measure_cli_refuses_then_measures_the_sem_file(tmp_path, capsys):
    from katimage.cli.main import main

    rc = main(["measure", str(SEM_10K)])
    cap = capsys.readouterr()
    assert rc == 1
    lines = cap.err.strip().splitlines()
    assert len(lines) == 1 and "--magnification-table" in lines[0], cap.err
    rc = main(["measure", str(SEM_10K), "--magnification-table", str(SEM / "ConversionFactors.csv"),
               "--json", "--csv", str(tmp_path / "p.csv")])
    cap = capsys.readouterr()
    assert rc == 0, cap.err
    out = json.loads(cap.out)
    (im,) = out["images"]
    assert im["px_um"] == pytest.approx(0.04505, abs=5e-6)
    assert im["status"] in ("warning", "refused") and any("[data_bar]" in w for w in im["warnings"])
    assert out["lower_limit"]["lower_limit_um"][0] == pytest.approx(0.4505, abs=1e-3)


def _fei_helios_tiff(path, px_m=(4.5e-9, 4.5e-9)):
    import tifffile

    text = f"[User]\nDate=01/01/2024\n[Scan]\nPixelWidth={px_m[0]}\nPixelHeight={px_m[1]}\n[Beam]\nHV=5000\n"
    img = np.random.default_rng(0).integers(0, 255, (64, 64), dtype=np.uint8)
    tifffile.imwrite(path, img, resolution=(96, 96), resolutionunit="INCH",
                     extratags=[(34682, "s", 0, text, True)])


def test_fei_pixel_width_wins_over_the_resolution_tag(tmp_path):
    from katimage.imageio import read_micrographs

    _fei_helios_tiff(tmp_path / "fei.tif")
    (mg,) = read_micrographs(tmp_path / "fei.tif")
    assert mg.px_um == pytest.approx(0.0045) and mg.calibration_source == "FEI"
    _fei_helios_tiff(tmp_path / "rect.tif", (4.5e-9, 5.0e-9))
    with pytest.raises(CalibrationError, match="not square"):
        read_micrographs(tmp_path / "rect.tif")


def test_zeiss_pixel_size(tmp_path):
    import tifffile

    from katimage.imageio import read_micrographs

    text = "\r\n".join(["0", "AP_IMAGE_PIXEL_SIZE", "Image Pixel Size = 2.5 nm", "AP_MAG", "Mag = 10.00 K X", ""])
    tifffile.imwrite(tmp_path / "z.tif", np.zeros((32, 32), np.uint8), extratags=[(34118, "s", 0, text, True)])
    (mg,) = read_micrographs(tmp_path / "z.tif")
    assert mg.px_um == pytest.approx(0.0025) and mg.calibration_source == "Zeiss"


def test_non_square_resolution_tags_refused(tmp_path):
    import tifffile

    from katimage.imageio import read_micrographs

    tifffile.imwrite(tmp_path / "r.tif", np.zeros((32, 32), np.uint8), resolution=(1e4, 1.2e4), resolutionunit="CENTIMETER")
    with pytest.raises(CalibrationError, match="not square"):
        read_micrographs(tmp_path / "r.tif")
    tifffile.imwrite(tmp_path / "p.tif", np.zeros((32, 32), np.uint8), resolution=(300, 300), resolutionunit="INCH")
    with pytest.raises(CalibrationError):
        read_micrographs(tmp_path / "p.tif")  # 300 dpi: a print resolution, not a calibration


def test_magnification_table_columns(tmp_path):
    from katimage.imageio import read_magnification_table

    (tmp_path / "a.csv").write_text("Mag,nm/px\n1000,100\n2000,50\n")
    assert read_magnification_table(tmp_path / "a.csv") == [(1000.0, 0.1), (2000.0, 0.05)]
    (tmp_path / "b.csv").write_text("Mag,Size\n1000,100\n")
    with pytest.raises(ConfigError, match="need a magnification column"):
        read_magnification_table(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text("Mag,Pixels,Length [nm],Conversion\n1000,100,5000,60\n")
    with pytest.raises(ConfigError, match="fix one of them"):
        read_magnification_table(tmp_path / "c.csv")


def test_material_override_is_named():
    from katimage.physics.materials import material_from_table

    m = material_from_table({"material": "316L", "E_Pa": 2.0e11})
    assert "overridden: E_Pa = 2e+11, built-in 2.11e+11" in m.name
    assert material_from_table({"material": "316L"}).name == "316L stainless steel"
    assert material_from_table(m.to_dict(uncertainty=True)) == m  # the whole state round-trips


# ---------------------------------------------------------------------------- PSD lower limit

def test_psd_names_its_lower_limit():
    from katimage.psd import psd

    rng = np.random.default_rng(12)
    img, _ = scene(rng, n=60, d_px=(6.0, 30.0))
    res = default_pipeline().run(img, 0.2)
    dist = psd(res.table, min_px_per_d=10)
    lim = dist.limit
    assert lim["min_px_per_d"] == 10 and lim["lower_limit_um"] == [pytest.approx(2.0), pytest.approx(2.0)]
    n_nonedge = int(np.count_nonzero(~np.asarray(res.table["edge"])))
    assert lim["share_below"] == pytest.approx(lim["n_below"] / n_nonedge) and lim["n_below"] > 0
    assert "lower size limit: 10 px per diameter = 2 um" in dist.summary()
    assert dist.as_dict()["lower_limit"]["n_below"] == lim["n_below"]


# ---------------------------------------------------------------------------- d_C sanity

def _pair():
    from katimage.physics import ContactPair, material

    return ContactPair(material("316L"), material("UPVC"))


def test_specks_in_the_after_fields_are_not_ok():
    from katimage.dc import Sample, detect

    rng = np.random.default_rng(1)
    d = rng.lognormal(np.log(40), 0.3, 2000)
    b = Sample(d, np.ones_like(d), 10.0, name="before")
    kept = d[d < 47]
    clean = detect(b, Sample(kept, np.ones_like(kept), 10.0), pair=_pair(), v_m_s=1.4)
    assert clean.status == "ok" and clean.findings == []
    specks = rng.uniform(10.5, 14.0, 8 * len(kept))  # resolved specks from a threshold in the noise
    a = np.concatenate([kept, specks])
    res = detect(b, Sample(a, np.ones_like(a), 10.0), pair=_pair(), v_m_s=1.4)
    assert res.status != "ok"
    f = {x.code: x for x in res.findings}
    assert "retention_above_one" in f and "check the threshold of the after images" in f["retention_above_one"].fix
    d_json = res.to_dict()
    assert d_json["findings"][0]["code"] == "retention_above_one" and "interval_open" in d_json


def test_before_psd_that_stops_at_the_cut():
    from katimage.dc import Sample, detect

    rng = np.random.default_rng(2)
    d = rng.lognormal(np.log(40), 0.3, 3000)
    d = d[d < 60]  # the before PSD ends 3 % above the cut
    b = Sample(d, np.ones_like(d), 10.0)
    kept = d[d < 58]
    res = detect(b, Sample(kept, np.ones_like(kept), 10.0), pair=_pair(), v_m_s=1.4)
    assert res.d_c_um is not None and res.status == "warning"
    assert "before_short" in [x.code for x in res.findings]


def test_interval_sides():
    from katimage.dc.detect import _open_sides

    assert _open_sides((1.0, 2.0)) == []
    assert _open_sides((None, 2.0)) == ["lower"]
    assert _open_sides(None) == ["lower", "upper"]


def test_kat_run_with_specks_in_the_after_fields(tmp_path):
    """End to end: the demo experiment with specks added to its after fields is not "ok"."""
    from katimage.batch import run_batch
    from katimage.imageio import read_micrographs, write_tiff

    exp = tmp_path / "kat"
    shutil.copytree(DEMO, exp, ignore=shutil.ignore_patterns("ricm", "katimage-results"))
    text = (exp / "kat.toml").read_text()
    (exp / "kat.toml").write_text(text.split("[ricm]")[0])
    rng = np.random.default_rng(13)
    for f in sorted((exp / "after").glob("*.tif")):
        (mg,) = read_micrographs(f)
        img = mg.data.astype(float)
        h, w = img.shape
        yy, xx = np.mgrid[:h, :w]
        clean = default_pipeline().run(mg.data, mg.px_um).table  # specks at the particles' own grey level
        level, noise = float(np.median(clean["fg_grey"])), float(np.median(np.abs(np.diff(img, axis=1)))) + 1.0
        for _ in range(400):  # dust/specks of 11-13 px (resolved), as bright as the particles, noisy
            y, x, dd = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(11, 13)
            disc = (yy - y) ** 2 + (xx - x) ** 2 <= (dd / 2) ** 2
            img[disc] = level + rng.normal(0, max(noise, 2.0), int(disc.sum()))
        info = np.iinfo(mg.data.dtype) if mg.data.dtype.kind in "ui" else None
        out = np.clip(img, 0, info.max).astype(mg.data.dtype) if info else img.astype(mg.data.dtype)
        write_tiff(f, out, mg.px_um)
    res = run_batch(exp, workers=1, progress=False)
    rep = res.report
    primary = next(r for r in rep["impacts"] if r["primary"])
    assert primary["status"] != "ok", primary["reason"]
    assert all("data_bar" not in [f["code"] for f in im["findings"]] for im in rep["images"])
    assert rep["verdict"] != "ok"
    html = (res.out_dir / "report.html").read_text()
    assert "Verdicts" in html


# ---------------------------------------------------------------------------- batch

@need_sem
def test_batch_sem_with_magnification_table_and_roi(tmp_path):
    """kat.toml [calibration] magnification_table calibrates FEI files; [roi] and data bars reach the report."""
    from katimage.batch.experiment import load_experiment
    from katimage.batch.runner import run_batch

    exp = tmp_path / "sem"
    files = sorted(SEM.glob("*10000.TIF")) + sorted(SEM.glob("*25000.TIF"))
    for sub, group in (("before", files[:2]), ("after", files[2:])):
        (exp / sub).mkdir(parents=True)
        for f in group:
            shutil.copy(f, exp / sub / f.name.replace(" ", "_"))
    shutil.copy(SEM / "ConversionFactors.csv", exp / "mag.csv")
    base = ('[particle]\nmaterial = "borosilicate"\n[substrate]\nmaterial = "UPVC"\n'
            '[calibration]\nmagnification_table = "mag.csv"\n[before]\nimages = "before"\n'
            '[[impact]]\nname = "A"\nvelocity_m_s = 1.0\nimages = "after"\n')
    (exp / "kat.toml").write_text(base)
    rep = run_batch(exp, workers=1, progress=False).report
    px = {fr["name"]: fr["px_um"] for im in rep["images"] for fr in im["frames"]}
    assert px["R5_K3Me3_SiO2_2-3_10000.TIF"] == pytest.approx(0.04505, abs=5e-6)
    assert px["R5_K3Me3_SiO2_3-2_25000.TIF"] == pytest.approx(0.01802, abs=5e-6)
    for im in rep["images"]:
        assert im["status"] != "failed", im["error"]
        assert "data_bar" in [f["code"] for f in im["findings"]] and im["verdict"] != "ok"
        assert im["frames"][0]["h_px"] == 423  # the bar and the rows below it are left out
    assert rep["verdict"] != "ok"
    assert "[data_bar]" in (exp / "katimage-results" / "report.html").read_text()
    (exp / "kat.toml").write_text(base + "[roi]\nrect = [0, 0, 400, 700]\n")
    assert load_experiment(exp).roi == (0, 0, 400, 700)
    rep = run_batch(exp, workers=1, progress=False).report
    for im in rep["images"]:
        assert "data_bar" not in [f["code"] for f in im["findings"]]
        assert (im["frames"][0]["h_px"], im["frames"][0]["w_px"]) == (400, 700)
    (exp / "kat.toml").write_text(base.replace('magnification_table = "mag.csv"', 'magnification_table = "no.csv"'))
    with pytest.raises(ConfigError, match="magnification_table"):
        load_experiment(exp)


def test_psd_with_every_particle_below_the_limit_says_how_to_fix_it():
    from katimage.psd import psd

    rng = np.random.default_rng(4)
    img, _ = scene(rng, n=80, d_px=(5.0, 7.0), blur_px=0.7, noise=3.0, highlight=False)
    res = default_pipeline().run(img, 0.5)
    text = psd(res.table, min_px_per_d=10).summary()
    assert "every particle lies below the lower size limit" in text and "higher magnification" in text


def test_measure_json_lists_every_image_with_its_status(tmp_path, capsys):
    from katimage.cli.main import main

    files = sorted(str(p) for p in DEMO.glob("before/*.tif"))
    assert main(["measure", *files, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [im["status"] for im in out["images"]] == ["ok"] * len(files)
    assert out["status"] == "ok" and all(im["warnings"] == [] for im in out["images"])
    assert out["lower_limit"]["min_px_per_d"] == 10
