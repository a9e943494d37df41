"""The split's core pass: dense islands of spheres are cut at their grey-level cores (issue 13).

Scenes are drawn by ``tests/_truth_fields.py`` (numpy/scipy only, nothing shared with
katimage). The pipeline is told the pixel size only: not the sphere size, the polarity,
the threshold or the number of spheres.

- hexagonally packed islands of nearly equal 20 px spheres under a 1.5 px PSF (a latex-like
  TEM field, :func:`_truth_fields.dense_islands`): their mask is one solid blob per island,
  which the shape split alone leaves in pieces of several spheres;
- large, strongly textured and highlighted single spheres, whose bright patches are cores
  too: each stays one particle.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from _truth_fields import dense_islands, islands_truth, match_truth, render_field
from katimage.plugins.stages.split import Watershed
from katimage.segment import default_pipeline
from katimage.segment.pipeline import Pipeline


def _pipeline(cores: bool) -> Pipeline:
    spec = default_pipeline().to_dict()
    for stage in spec["stages"]:
        if stage.get("use") == "watershed":
            stage["cores"] = cores
    return Pipeline.from_dict(spec)


def _islands_match(cores: bool, seed: int = 5):
    image, c, d, interior = dense_islands(seed, size=768, n_islands=12)
    t = _pipeline(cores).run(image, 1.0, keep_intermediates=False).table
    m = match_truth(islands_truth(c, d, interior), np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5,
                    np.asarray(t["d_um"]), edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"]))
    counted = np.asarray(t["resolved"]) & ~np.asarray(t["edge"])
    return m, np.asarray(t["d_um"])[counted], d[interior]


@pytest.mark.slow
def test_dense_islands_of_equal_spheres_are_cut_into_spheres():
    m, d_found, d_true = _islands_match(cores=True)
    assert d_true.size > 200
    assert m.recall >= 0.97, f"recall {m.recall:.3f}"
    assert m.precision >= 0.98, f"precision {m.precision:.3f}"
    merged = np.count_nonzero(d_found > 1.5 * np.median(d_true))
    assert merged <= 0.01 * d_found.size, f"{merged} pieces of several spheres left"
    assert abs(np.median(d_found) / np.median(d_true) - 1) <= 0.01
    assert np.median(np.abs(m.rel_err)) <= 0.01


@pytest.mark.slow
def test_the_shape_split_alone_leaves_the_islands_whole():
    # the scene needs the core pass: without it most spheres sit in pieces of several
    m, d_found, d_true = _islands_match(cores=False)
    assert m.recall < 0.8, f"recall {m.recall:.3f} without the core pass: the scene no longer tests it"
    assert np.count_nonzero(d_found > 1.5 * np.median(d_true)) > 10


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_textured_highlighted_large_spheres_are_not_cut_at_their_patches(polarity):
    f = render_field((768, 768), d_median_px=44.0, gsd=1.1, n_particles=60, touching=0.0, polarity=polarity,
                     texture=0.3, highlight=0.9, halo="dark" if polarity == "bright" else "bright",
                     psf_sigma_px=1.5, dust=0.0, seed=31 + (polarity == "dark"))
    res = default_pipeline().run(f.image, 1.0, keep_intermediates=False)
    t = res.table
    m = match_truth(f.truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                    edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"]))
    assert m.recall >= 0.98, f"recall {m.recall:.3f}"
    assert m.precision >= 0.99, f"precision {m.precision:.3f}: spheres cut into pieces"


def test_without_the_image_the_split_is_the_shape_split():
    image, *_ = dense_islands(2, size=384, n_islands=4)
    res = default_pipeline().run(image, 1.0, keep_intermediates=True)
    stage = Watershed()
    shape_only = stage.apply(res.mask, 2)
    with_cores = stage.apply(res.mask, 2, image=res.filtered, level=res.threshold, polarity=res.polarity)
    assert np.array_equal(shape_only > 0, with_cores > 0)  # the same foreground, only cut differently
    assert len(np.unique(with_cores)) > len(np.unique(shape_only))
    assert np.array_equal(Watershed(cores=False).apply(res.mask, 2, image=res.filtered, level=res.threshold,
                                                       polarity=res.polarity), shape_only)


def test_component_statistics_label_like_connected_components():
    # the split numbers components with connectedComponentsWithStats first and
    # connectedComponents later: the same algorithm, the same labels
    rng = np.random.default_rng(0)
    m = (cv2.GaussianBlur(rng.random((300, 400)), (0, 0), 3) > 0.5).view(np.uint8)
    for conn in (4, 8):
        a = cv2.connectedComponents(m, connectivity=conn, ltype=cv2.CV_32S)[1]
        b = cv2.connectedComponentsWithStats(m, connectivity=conn, ltype=cv2.CV_32S)[1]
        assert np.array_equal(a, b)


@pytest.mark.slow
def test_dense_field_of_large_dark_spheres_gets_its_polarity_from_the_segmentation():
    # 30 px spheres cover 60 % of the frame and join in networks: the dark spheres' shot
    # noise is lower than the bright background's, so the flat-background cue cancels and
    # the topology cue points the wrong way; segmented as bright, nearly every object is a
    # pocket of background inside a network's hull
    image, c, d, interior = dense_islands(1, d_px=30.0, sigma_px=2.0, cv=0.05, size=1024, n_islands=20)
    res = default_pipeline().run(image, 1.0, keep_intermediates=False)
    vote = res.info["polarity_vote"]
    assert vote["cues_confidence"] < 0.3  # the cues alone barely decide
    assert res.polarity == "dark"
    assert vote["fragment_share"]["bright"] > 0.5 > 0.05 > vote["fragment_share"]["dark"]
    assert "polarity_weak" not in [f.code for f in res.findings]
    t = res.table
    m = match_truth(islands_truth(c, d, interior), np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5,
                    np.asarray(t["d_um"]), edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"]))
    assert m.recall >= 0.97 and m.precision >= 0.97, (m.recall, m.precision)
    assert np.median(np.abs(m.rel_err)) <= 0.01


@pytest.mark.slow
@pytest.mark.parametrize("photons", [25, 10])
def test_dense_low_dose_dark_spheres_are_segmented_as_dark_when_the_cues_disagree(photons):
    # cryo-TEM-like: dark 20 px spheres cover 40 % of a bright field under shot noise of
    # 25 or 10 photons a background pixel (tests/_truth_fields.py). The spheres' interiors
    # are the flattest pixels (fewer photons), so the flat-background cue points to bright
    # particles (+0.8) while the topology cue points firmly to dark ones (-0.8 to -1); the
    # weighted confidence (0.39, 0.49) was above the vote's limit and the background was
    # segmented (9 and 673 objects for 1116 particles)
    f = render_field((1024, 1024), d_median_px=20, gsd=1.1, coverage=0.4, touching=0.35, ratio_min=0.5,
                     polarity="dark", halo="bright", psf_sigma_px=1.5, photons=photons, bits=8, gradient=0.3, seed=7)
    res = default_pipeline().run(f.image, 1.0, keep_intermediates=False)
    ev = res.info["polarity_vote"]
    assert ev["cues_polarity"] == "bright" and res.polarity == "dark", res.info["polarity_evidence"]
    t = res.table
    m = match_truth(f.truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                    edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"]))
    if photons == 25:
        assert m.recall >= 0.98 and m.precision >= 0.98, (m.recall, m.precision)
        assert abs(np.median(m.rel_err)) < 0.02, np.median(m.rel_err)
    else:  # 2.5 noise sd of contrast: ragged outlines and specks, and the image says so; segmented again
        # with more smoothing (grainy), recall 0.965, precision 0.96 (at 1 px: 1.000, 0.72)
        assert m.recall >= 0.95 and m.precision >= 0.9, (m.recall, m.precision)
        assert "low_contrast" in [x.code for x in res.findings]


@pytest.mark.slow
def test_packed_small_spheres_under_a_wide_psf_are_flagged_as_pixel_counts():
    # 12 px spheres under a PSF of 0.21 d, packed: no background around them, so neither
    # the edge fit nor the integral holds and d_um is the pixel count (about +12 %)
    image, *_ = dense_islands(1, d_px=12.0, sigma_px=2.5, size=768, n_islands=12)
    res = default_pipeline().run(image, 1.0, keep_intermediates=False)
    assert res.info["checks"]["count_fallback_share"] > 0.5
    assert "count_fallback" in [f.code for f in res.findings]
    assert res.status == "warning"


def test_sparse_truth_field_is_not_flagged_as_pixel_counts():
    f = render_field((768, 768), d_median_px=10.0, coverage=0.15, touching=0.35, psf_sigma_px=2.0, seed=8)
    res = default_pipeline().run(f.image, 1.0, keep_intermediates=False)
    assert res.info["checks"]["count_fallback_share"] < 0.1
    assert "count_fallback" not in [f.code for f in res.findings]


def test_dense_ranks_are_numpys_unique_inverse():
    """The core pass ranks labels with a look-up table (no sort, no int64 copy of a component
    as large as the frame): the inverse of ``np.unique``, shaped as its input."""
    from katimage.plugins.stages.split import _dense_ranks

    rng = np.random.default_rng(14)
    for _ in range(50):
        a = rng.integers(0, rng.integers(1, 500), tuple(rng.integers(1, 40, 2))).astype(np.int32)
        got = _dense_ranks(a)
        assert got.dtype == np.int32 and np.array_equal(got, np.unique(a, return_inverse=True)[1].reshape(a.shape))
        assert np.array_equal(_dense_ranks(a[0]), np.unique(a[0], return_inverse=True)[1])
