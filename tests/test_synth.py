"""Synthetic particle fields: exact coverage, effects, determinism, calibration."""

from __future__ import annotations

import numpy as np
import pytest

from katimage.errors import ConfigError
from katimage.registry import available
from katimage.synth import FieldScene, Placement, Population, load_scene, render_particle_field
from katimage.synth.effects import EffectContext
from katimage.synth.particles import place
from katimage.synth.scene import parse_effects
from katimage.synth.shapes import ParticleSet, disc_coverage, random_harmonics, rasterize
from katimage.tomlio import dumps_toml, loads_toml

FULL = [
    {"use": "ellipse", "aspect_max": 1.4}, {"use": "rough", "rms": 0.05}, {"use": "appearance"},
    {"use": "halo"}, {"use": "highlight"}, {"use": "blur", "sigma_px": 1.0}, {"use": "vignetting"},
    {"use": "gradient"}, {"use": "texture"}, {"use": "shot_noise"}, {"use": "read_noise"}, {"use": "bit_depth"},
]


def scene(effects=(), *, n=60, seed=3, shape=(256, 256), median=10.0, gsd=1.2, **placement):
    return FieldScene(shape, 1.0, seed, Population("lognormal", median_um=median, gsd=gsd, count=n),
                      Placement(**placement), parse_effects(list(effects), "test"))


def test_disc_coverage_matches_brute_force_per_pixel():
    yc, xc, r = 5.37, 6.11, 5.0  # 10 px per diameter
    cov = disc_coverage(yc, xc, r, 0, 0, 12, 13)
    m = 300
    off = (np.arange(m) + 0.5) / m
    Y, X = np.meshgrid(off, off, indexing="ij")
    brute = np.array([[np.mean((i + Y - yc) ** 2 + (j + X - xc) ** 2 < r * r) for j in range(13)] for i in range(12)])
    assert np.abs(cov - brute).max() < 2e-4  # the brute-force grid's own error
    assert cov.min() >= 0 and cov.max() <= 1
    assert abs(cov.sum() - np.pi * r * r) < 1e-9


def test_no_effect_scene_coverage_sum_is_exact_per_particle():
    sc = scene(n=80, median=10.0, gsd=1.05, gap_um=1.0)
    image, truth = render_particle_field(sc)
    inner = ~truth["edge"]
    assert inner.sum() == len(truth)
    rel = truth["area_in_frame_um2"] / (np.pi / 4 * truth["d_um"] ** 2) - 1
    assert np.abs(rel).max() < 1e-3
    assert abs(image.sum() / np.sum(np.pi / 4 * truth["d_um"] ** 2) - 1) < 1e-9


@pytest.mark.parametrize("effects", [[{"use": "ellipse", "aspect_min": 1.3, "aspect_max": 1.8}],
                                     [{"use": "rough", "rms": 0.08}],
                                     [{"use": "ellipse"}, {"use": "rough"}]])
def test_non_spherical_truth_is_area_equivalent_diameter(effects):
    sc = scene(effects, n=40, median=12.0, gap_um=2.0)
    image, truth = render_particle_field(sc)
    rel = truth["area_in_frame_um2"] / (np.pi / 4 * truth["d_um"] ** 2) - 1
    assert np.abs(rel).max() < 2e-3
    assert np.any(truth["aspect"] > 1) or "rough" in str(effects)
    # centroid truth: moments of the coverage around each particle
    from scipy import ndimage

    lab, n = ndimage.label(image > 0)
    assert n == len(truth)
    cy, cx = np.array(ndimage.center_of_mass(image, lab, np.arange(1, n + 1))).T + 0.5
    for y, x in zip(truth["y_um"], truth["x_um"]):
        assert np.min(np.hypot(cy - y, cx - x)) < 0.02


def test_no_effect_scene_is_noise_free():
    image, truth = render_particle_field(scene(n=50))
    assert image.dtype == np.float64
    assert set(np.unique(image[image <= 0])) == {0.0} and image.max() == 1.0
    ps = ParticleSet(truth["y_um"], truth["x_um"], truth["d_um"])
    np.testing.assert_array_equal(image, rasterize(ps, image.shape)[0])


def test_blur_keeps_total_intensity():
    rng = np.random.default_rng(0)
    img = rng.random((64, 80))
    img[0, :] += 5.0  # mass at the border
    blur = available("effect")["blur"](sigma_px=3.0)
    out = blur.apply(img, EffectContext(rng, 1.0))
    assert abs(out.sum() - img.sum()) < 1e-9 * img.sum()
    assert out.std() < img.std()


def test_noise_has_the_stated_variance():
    eff = available("effect")
    rng = np.random.default_rng(1)
    flat = np.full((512, 512), 0.5)
    ctx = EffectContext(rng, 1.0)
    shot = eff["shot_noise"](photons=200.0).apply(flat, ctx)
    assert abs(shot.var() / (0.5 / 200.0) - 1) < 0.03
    assert abs(shot.mean() - 0.5) < 1e-3
    read = eff["read_noise"](sigma=0.02).apply(flat, ctx)
    assert abs(read.std() / 0.02 - 1) < 0.02
    assert abs(read.mean() - 0.5) < 1e-3


def test_bit_depth_quantises_and_saturates():
    sc = scene([{"use": "appearance", "background": 1.2, "particle": 0.0}, {"use": "read_noise", "sigma": 0.1},
                {"use": "bit_depth", "bits": 8}])
    image, _ = render_particle_field(sc)
    assert image.dtype == np.uint8 and image.max() == 255 and image.min() == 0
    sc12 = scene([{"use": "appearance"}, {"use": "bit_depth", "bits": 12}])
    im12, _ = render_particle_field(sc12)
    assert im12.dtype == np.uint16 and im12.max() == round(0.8 * 4095)


def test_only_listed_effects_are_constructed_and_called(monkeypatch):
    classes = available("effect")
    built, called = [], []
    for name, cls in classes.items():
        orig_post, orig_apply, orig_shape = cls.__post_init__, cls.apply, cls.shape

        def post(self, _o=orig_post):
            built.append(self.name)
            _o(self)

        def apply(self, image, ctx, _o=orig_apply):
            called.append(self.name)
            return _o(self, image, ctx)

        def shape(self, ps, ctx, _o=orig_shape):
            called.append(self.name)
            return _o(self, ps, ctx)

        monkeypatch.setattr(cls, "__post_init__", post)
        monkeypatch.setattr(cls, "apply", apply)
        monkeypatch.setattr(cls, "shape", shape)
    sc = load_scene({"scene": {"type": "particles", "shape_px": [96, 96], "px_um": 1.0, "seed": 1},
                     "population": {"distribution": "uniform", "min_um": 8, "max_um": 12, "count": 10},
                     "effects": [{"use": "blur"}, {"use": "ellipse"}, {"use": "appearance"}]})
    render_particle_field(sc)
    assert built == ["blur", "ellipse", "appearance"]
    assert called == ["ellipse", "blur", "appearance"]  # geometry before rasterisation, then list order


def test_same_seed_gives_byte_identical_images():
    a, ta = render_particle_field(scene(FULL, n=40))
    b, tb = render_particle_field(scene(FULL, n=40))
    assert a.dtype == np.uint8 and a.tobytes() == b.tobytes()
    np.testing.assert_array_equal(ta["d_um"], tb["d_um"])
    c, _ = render_particle_field(scene(FULL, n=40, seed=4))
    assert c.tobytes() != a.tobytes()


def test_touching_pairs_and_no_overlap():
    sc = scene(n=60, pairs_fraction=0.5, gap_um=1.0)
    _, t = render_particle_field(sc)
    y, x, r, pair = t["y_um"], t["x_um"], t["d_um"] / 2, t["pair"]
    assert np.sum(pair >= 0) == 30
    for i in np.flatnonzero(pair >= 0):
        j = pair[i]
        assert pair[j] == i
        assert abs(np.hypot(y[i] - y[j], x[i] - x[j]) - (r[i] + r[j])) < 1e-9
    dist = np.hypot(y[:, None] - y, x[:, None] - x) - (r[:, None] + r)
    np.fill_diagonal(dist, np.inf)
    dist[np.arange(len(t))[pair >= 0], pair[pair >= 0]] = np.inf
    assert dist.min() >= 1.0 - 1e-9


def test_edge_policy():
    _, t = render_particle_field(scene(n=80, edge="allow", seed=5))
    cut = t["edge"]
    assert cut.any()
    full = np.pi / 4 * t["d_um"] ** 2
    assert np.all(t["area_in_frame_um2"][cut] < full[cut])
    assert np.allclose(t["area_in_frame_um2"][~cut], full[~cut], rtol=1e-9)
    _, t2 = render_particle_field(scene(n=80, edge="avoid", seed=5))
    assert not t2["edge"].any()


def test_crowded_field_is_a_clear_error():
    with pytest.raises(ConfigError, match="too crowded"):
        render_particle_field(scene(n=400, shape=(64, 64), max_tries=20))


def test_scene_round_trip_through_toml():
    doc = {"scene": {"type": "particles", "shape_px": [128, 96], "px_um": 0.93, "seed": 2},
           "population": {"distribution": "lognormal", "median_um": 9.0, "gsd": 1.3, "min_um": 3.0, "coverage": 0.1},
           "placement": {"edge": "allow", "pairs_fraction": 0.2, "gap_um": 0.5}, "effects": FULL}
    sc = load_scene(doc)
    back = load_scene(loads_toml(dumps_toml(sc.to_dict())))
    assert back == sc and back.to_dict() == sc.to_dict()
    _, t = render_particle_field(sc)
    assert np.sum(np.pi / 4 * t["d_um"] ** 2) >= 0.1 * 128 * 96 * 0.93**2


@pytest.mark.parametrize("bad, match", [
    ({"population": {"distribution": "lognormal", "median_um": 9.0, "count": 3}}, "needs gsd"),
    ({"population": {"distribution": "uniform", "min_um": 1, "max_um": 2, "count": 3, "colour": 1}}, "unknown key"),
    ({"effects": [{"use": "blurr"}]}, "Did you mean 'blur'"),
    ({"placement": {"edge": "maybe"}}, "edge"),
])
def test_config_errors_name_the_problem(bad, match):
    doc = {"scene": {"type": "particles", "shape_px": [64, 64], "px_um": 1.0, "seed": 1},
           "population": {"distribution": "list", "diameters_um": [10.0]}, **bad}
    with pytest.raises(ConfigError, match=match):
        load_scene(doc)


def test_rough_harmonics_have_the_stated_rms():
    c = random_harmonics(200, 0.05, np.arange(2, 10), 1.0, np.random.default_rng(0))
    ps = ParticleSet(np.zeros(200), np.zeros(200), np.full(200, 20.0), harm_c=c, harm_k=np.arange(2, 10))
    prof = ps.unit_profile(np.linspace(0, 2 * np.pi, 1024, endpoint=False))
    assert np.allclose(prof.std(axis=1), 0.05, rtol=1e-9)


def test_place_respects_obstacles():
    rng = np.random.default_rng(0)
    obst = (np.array([50.0]), np.array([50.0]), np.array([30.0]))
    y, x, _ = place(np.full(20, 6.0), np.full(20, 3.0), (100, 100), Placement(), 1.0, rng, obstacles=obst)
    assert np.all(np.hypot(y - 50, x - 50) >= 33.0 - 1e-9)
