"""Default pipeline on real micrographs (no truth) and on near-empty independent fields.

Real images from ``../shared/data`` (skipped with a reason when absent): what can be
checked without hand-drawn outlines — polarity, fragments (objects inside a larger
object's convex hull), counts stable under small parameter changes. Near-empty fields are
drawn by ``tests/_truth_fields.py``, which shares no code with katimage.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from katimage.segment import Pipeline, default_pipeline
from katimage.segment.qa import fragment_share

from _truth_fields import match_truth, render_field

# beside the checkout (as tests/test_segment.py), or beside a worktree folder of it
DATA = next((p / "shared" / "data" for p in Path(__file__).resolve().parents[2:4] if (p / "shared" / "data").is_dir()),
            Path(__file__).resolve().parents[2] / "shared" / "data")
AMPIS = sorted((DATA / "ampis_powder_sem").glob("*.png"))
needs_ampis = pytest.mark.skipif(not AMPIS, reason=f"AMPIS powder SEM images not found at {DATA / 'ampis_powder_sem'}")
needs_sio2 = pytest.mark.skipif(not (DATA / "sem_sio2").is_dir(), reason=f"sem_sio2 images not found at {DATA / 'sem_sio2'}")
SEM_BAR_ROW = 410  # the SEM data bar of sem_sio2 starts below this row (not specimen)


def _default_with(**changes):
    d = default_pipeline().to_dict()
    for st in d["stages"]:
        st.update(changes.get(st["use"], {}))
    return Pipeline.from_dict(d)


@needs_ampis
@pytest.mark.parametrize("path", AMPIS, ids=lambda p: p.stem[:15])
def test_ampis_polarity_and_fragments(path):
    import imageio.v3 as iio

    img = iio.imread(path)
    r = default_pipeline().run(img, 1.0)
    assert r.polarity == "bright"  # bright metal spheres on a dark substrate
    assert r.info["polarity_confidence"] >= 0.5 and r.status == "ok"
    assert fragment_share(r.labels) < 0.02
    # the substrate is background: the particles cover far less than the whole frame
    assert 0.3 < np.mean(r.labels > 0) < 0.9
    assert len(r.table) >= 100


@needs_ampis
def test_ampis_counts_stable_under_small_parameter_changes():
    import imageio.v3 as iio

    img = iio.imread(AMPIS[0])
    base = len(default_pipeline().run(img, 1.0).table)
    for changes in ({"gaussian": {"sigma_px": 0.8}}, {"gaussian": {"sigma_px": 1.3}},
                    {"valley": {"floor_sd": 4.0}}, {"valley": {"floor_sd": 6.0}}):
        n = len(_default_with(**changes).run(img, 1.0).table)
        assert abs(n - base) <= 0.1 * base, (changes, n, base)


@needs_sio2
def test_sem_sio2_dense_touching_spheres():
    import tifffile

    for f in sorted((DATA / "sem_sio2").glob("*.TIF"))[:3]:
        img = tifffile.imread(f)[:SEM_BAR_ROW]
        r = default_pipeline().run(img, 1.0)
        assert r.polarity == "bright", f.name
        assert len(r.table) >= 100, f.name
        assert fragment_share(r.labels) < 0.02, f.name


def test_field_without_particles_gives_no_particles():
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[:512, :512]
    for img in (1000 + rng.normal(0, 20, (512, 512)),
                1000 * (1 + 0.2 * xx / 512) + rng.normal(0, 20, (512, 512))):  # with a gradient
        r = default_pipeline().run(img.astype(np.float32), 1.0)
        assert len(r.table) == 0


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_near_empty_field_has_under_one_percent_false_particles(seed):
    f = render_field((1024, 1024), d_median_px=12.0, n_particles=40, seed=seed)  # coverage ~0.5 %
    assert f.truth["d_px"][~f.truth["is_dust"]].size == 40
    r = default_pipeline().run(f.image, 1.0)
    t = r.table
    m = match_truth(f.truth, t["y_um"] - 0.5, t["x_um"] - 0.5, t["d_um"], edge=t["edge"], resolved=t["resolved"])
    assert len(m.false_index) < 0.01 * max(m.n_counted, 1) or len(m.false_index) == 0  # issue 13: < 1 %
    assert len(m.missed_index) <= 0.2 * m.n_true  # misses are touching pairs left unsplit (PSF up to 0.25 d)


def test_default_pipeline_identical_for_one_and_two_cv2_threads():
    import cv2

    f = render_field((512, 512), d_median_px=10.0, coverage=0.25, seed=5)
    before = cv2.getNumThreads()
    try:
        cv2.setNumThreads(1)
        a = default_pipeline().run(f.image, 1.0)
        cv2.setNumThreads(2)
        b = default_pipeline().run(f.image, 1.0)
    finally:
        cv2.setNumThreads(before)
    assert np.array_equal(a.labels, b.labels)
    assert all(np.array_equal(a.table[k], b.table[k], equal_nan=a.table[k].dtype.kind == "f") for k in a.table.columns)


@needs_sio2
def test_sem_sio2_multilayers_warn_that_the_background_is_structured():
    """Packed multilayers of spheres give caps, not spheres, and say so; monolayers do not warn.

    The first seven sem_sio2 images (sorted) are packed multilayers: the background class
    holds the deeper spheres (robust sd 0.32-0.45 of the particle contrast); the last two
    are monolayers on the substrate (0.14, 0.18).
    """
    import tifffile

    files = sorted((DATA / "sem_sio2").glob("*.TIF"))
    for f in files:
        r = default_pipeline().run(tifffile.imread(f)[:SEM_BAR_ROW], 1.0, keep_intermediates=False)
        codes = [x.code for x in r.findings]
        multilayer = not f.name.startswith("R5 K4Me3 ")
        assert ("background_structured" in codes) == multilayer, (f.name, codes, r.info["checks"]["background_structure"])


def test_particles_over_a_deeper_layer_warn_that_the_background_is_structured():
    """Independent scenes (tests/_truth_fields.py): particles over a blurred, dense layer of
    deeper particles warn ``background_structured``; the same particles on a flat substrate don't."""
    top = render_field((768, 768), d_median_px=16.0, coverage=0.12, polarity="bright", seed=21)
    deep = render_field((768, 768), d_median_px=16.0, coverage=0.55, polarity="bright", psf_sigma_px=3.0,
                        photons=None, read_sd=0.0, seed=22)
    layer = deep.image.astype(np.float64) / np.median(deep.image)
    flat = default_pipeline().run(top.image, 1.0, keep_intermediates=False)
    over = default_pipeline().run((top.image * layer).astype(np.float32), 1.0, keep_intermediates=False)
    assert "background_structured" not in [x.code for x in flat.findings], flat.info["checks"]["background_structure"]
    assert "background_structured" in [x.code for x in over.findings], over.info["checks"]["background_structure"]


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_clipped_particles_warn_saturated(polarity):
    """Independent fields (tests/_truth_fields.py) whose grey scale is stretched until the particles
    clip at 0 or 255: a stretch of 1.6 clips the cores of 28-41 % of them and biases d_um by about
    -2 %, and the image says so; unstretched, the same field does not."""
    f = render_field((768, 768), d_median_px=20, coverage=0.15, polarity=polarity, halo="none", psf_sigma_px=1.5,
                     photons=500, bits=8, seed=11)
    img = f.image.astype(np.float64)
    clipped = np.clip(img * 1.6, 0, 255) if polarity == "bright" else np.clip(255 - (255 - img) * 1.6, 0, 255)
    plain = default_pipeline().run(f.image, 1.0, keep_intermediates=False)
    sat = default_pipeline().run(clipped.astype(np.uint8), 1.0, keep_intermediates=False)
    assert plain.info["checks"]["clipped_share"] == 0.0 and "saturated" not in [x.code for x in plain.findings]
    assert sat.info["checks"]["clipped_share"] > 0.2 and "saturated" in [x.code for x in sat.findings]


def test_grainy_substrate_warns_and_is_segmented_again_with_more_smoothing():
    """Dense dark spheres (tests/_truth_fields.py, 24 px/d, 35 % covered, 100 photons a pixel) on a
    carbon-like grain (a Gaussian-correlated random field drawn here, sd 1.5 px, 10 % of the level):
    at the default Gaussian of 1 px the grain reaches the threshold and the split cuts the spheres
    into pieces (x50 about -30 %, status ok before the check), and the check says so; the default
    pipeline then segments the image again at 2 px and says that it did. Without the grain, neither."""
    import cv2

    f = render_field((768, 768), d_median_px=24, gsd=1.08, coverage=0.35, touching=0.35, ratio_min=0.6,
                     polarity="dark", halo="bright", psf_sigma_px=1.2, photons=100, bits=8, gradient=0.4,
                     vignetting=0.3, seed=3)
    grain = cv2.GaussianBlur(np.random.default_rng(5).standard_normal(f.image.shape).astype(np.float32), (0, 0), 1.5)
    grainy = np.clip(f.image * (1 + 0.1 * grain / grain.std()), 0, 255).astype(np.uint8)
    plain = default_pipeline().run(f.image, 1.0, keep_intermediates=False)
    assert not {"grainy", "smoothed"} & {x.code for x in plain.findings}, plain.info["checks"]["background_structure"]
    once = default_pipeline()
    once._grain_retry = False  # the check alone, at the configured 1 px
    cut = once.run(grainy, 1.0, keep_intermediates=False)
    assert "grainy" in [x.code for x in cut.findings], cut.info["checks"]["background_structure"]
    assert len(cut.table) > 1.5 * len(plain.table)  # the failure the verdict is about
    res = default_pipeline().run(grainy, 1.0, keep_intermediates=False)
    assert "smoothed" in [x.code for x in res.findings] and res.info["smoothing"]["gaussian_sigma_px"] == [1.0, 2.0]
    assert abs(len(res.table) - len(plain.table)) <= 0.1 * len(plain.table)

    def matched(r):
        t = r.table
        return match_truth(f.truth, t["y_um"] - 0.5, t["x_um"] - 0.5, t["d_um"], edge=t["edge"], resolved=t["resolved"])

    m_cut, m_res = matched(cut), matched(res)  # measured: precision 0.43 -> 0.96, bias -5.2 -> +1.9 %
    assert m_cut.precision < 0.6 and m_res.precision > 0.9 and m_res.recall > 0.98, (m_cut.precision, m_res.precision)
    assert abs(np.median(m_res.rel_err)) < 0.03  # what is left is the grain's own bias on the edge fit
