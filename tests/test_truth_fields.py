"""The independent truth renderer and matcher (tests/_truth_fields.py) hold what they promise."""

import numpy as np
import pytest

from _truth_fields import match_truth, render_field, render_units

_FLAT = {"limb": 0.0, "texture": 0.0, "highlight": 0.0, "halo": 0.0, "light_rad": 0.0}


@pytest.mark.parametrize("d_px", [5.0, 10.3, 37.7])
@pytest.mark.parametrize("sigma_px", [0.0, 1.0, 2.5])
def test_pixel_integral_keeps_the_area(d_px, sigma_px):
    """PSF and pixel box conserve the particle's integrated contrast: its area is exact."""
    out = render_units((120, 120), [[(60.3, 59.7, d_px, -0.5, False)]], _FLAT, np.random.default_rng(0), sigma_px)
    ecd = np.sqrt(4.0 * out.sum() / -0.5 / np.pi)
    assert abs(ecd / d_px - 1.0) < 5e-4


def test_centre_convention_is_pixel_centre():
    out = render_units((40, 40), [[(17.0, 23.0, 8.0, 1.0, False)]], _FLAT, np.random.default_rng(0), 1.0)
    yy, xx = np.mgrid[:40, :40]
    assert np.isclose((out * yy).sum() / out.sum(), 17.0, atol=1e-3)
    assert np.isclose((out * xx).sum() / out.sum(), 23.0, atol=1e-3)


def test_field_truth_and_reproducibility():
    a = render_field((512, 512), seed=3, touching=0.35, dust=0.1)
    b = render_field((512, 512), seed=3, touching=0.35, dust=0.1)
    assert np.array_equal(a.image, b.image)
    t = a.truth
    part = ~t["is_dust"]
    share = np.mean(t["partner"][part] >= 0)
    assert 0.25 < share < 0.45
    p = np.flatnonzero(t["partner"] >= 0)
    ratio = t["d_px"][p] / t["d_px"][t["partner"][p]]
    assert ratio.min() < 0.4  # unequal pairs
    dist = np.hypot(t["y_px"][p] - t["y_px"][t["partner"][p]], t["x_px"][p] - t["x_px"][t["partner"][p]])
    assert np.allclose(dist, (t["d_px"][p] + t["d_px"][t["partner"][p]]) / 2)  # in contact
    assert t["is_dust"].sum() > 0 and t["d_px"][t["is_dust"]].max() <= 3.0
    assert 0.1 < a.coverage < 0.25
    assert a.image.dtype == np.uint16


def test_near_empty_and_polarity():
    f = render_field((512, 512), coverage=0.005, polarity="bright", seed=4)
    assert f.coverage < 0.01 and f.params["polarity"] == "bright"
    bg = np.median(f.image)
    t = f.truth
    k = np.flatnonzero(~t["is_dust"] & ~t["edge"])[0]
    assert f.image[int(round(t["y_px"][k])), int(round(t["x_px"][k]))] > bg


def test_matcher_counts():
    f = render_field((256, 256), seed=5, dust=0.2, touching=0.0)
    t = f.truth
    keep = ~t["is_dust"] & ~t["edge"]
    y, x, d = t["y_px"][keep], t["x_px"][keep], t["d_px"][keep] * 1.01
    gy, gx = np.mgrid[20:236:4, 20:236:4]
    free = np.min(np.hypot(gy.ravel()[:, None] - t["y_px"], gx.ravel()[:, None] - t["x_px"]) - t["d_px"], axis=1)
    k = np.argmax(free)  # a speck far from every truth object
    m = match_truth(t, np.r_[y, gy.ravel()[k]], np.r_[x, gx.ravel()[k]], np.r_[d, 2.0])
    assert m.recall == 1.0 and len(m.false_index) == 1
    assert np.allclose(m.rel_err, 0.01)
    dust = t["is_dust"]
    if dust.any():  # dust seen but left out of the PSD is no false particle; counted, it is
        yd, xd = t["y_px"][dust], t["x_px"][dust]
        m2 = match_truth(t, np.r_[y, yd], np.r_[x, xd], np.r_[d, t["d_px"][dust]],
                         resolved=np.r_[np.ones(y.size, bool), np.zeros(yd.size, bool)])
        assert m2.precision == 1.0
        m3 = match_truth(t, np.r_[y, yd], np.r_[x, xd], np.r_[d, t["d_px"][dust]])
        assert m3.dust_counted == dust.sum() - np.sum(t["edge"][dust])
