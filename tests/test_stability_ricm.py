"""Stability of RICM contact measurement on hard images, for every registered edge method.

Each case ends in a finite a0 (status ok or flagged) or a "not resolvable" verdict with
a reason; the contact table has no NaN/inf (it writes as CSV); few warnings.
"""

import math
import warnings

import numpy as np
import pytest

from katimage import registry
from katimage.physics import ContactPair, material
from katimage.ricm.measure import measure_contact, measure_contacts
from katimage.synth.ricm import load, render

PX_UM = 0.5
R_UM = 23.0
METHODS = sorted(registry.available("edge_method"))
PAIR = ContactPair(material("borosilicate"), material("borosilicate"))
MAX_WARNINGS = 2


def _scene(y_um=25.0, x_um=25.0, a0_um=3.0, effects=(), side_um=50.0):
    side = int(round(side_um / PX_UM))
    return load({
        "scene": {"shape_px": [side, side], "px_um": PX_UM, "seed": 3},
        "contacts": [{"y_um": y_um, "x_um": x_um, "R_um": R_UM, "a0_um": a0_um}],
        "effects": [{"use": "blur", "sigma_px": 0.6}, *effects],
    }, where="test scene")


def _contact(**kw):
    image, truth = render(_scene(**kw))
    return image, (float(truth["y_px"][0]), float(truth["x_px"][0]))


def _check(res, a0_true=None, tol=0.05):
    """Finite; a reason with every verdict; an ``ok`` result is right (or there was nothing to find).

    ``a0_true`` None: there is no contact, so the result must not be ``ok``. Otherwise an
    ``ok`` a0 must be within ``tol`` of the truth: a wrong number needs a flag or a verdict.
    """
    assert math.isfinite(res.a0_um) and math.isfinite(res.a0_err_um)
    assert res.status == "ok" or res.status.startswith(("flagged: ", "not resolvable: ")), res.status
    if res.status.startswith("not resolvable"):
        assert len(res.status) > len("not resolvable: ")
    else:
        assert 0 < res.a0_um < 50
    if res.status == "ok":
        assert a0_true is not None, f"ok a0 = {res.a0_um:.3g} um where there is no contact"
        assert abs(res.a0_um / a0_true - 1) < tol, f"ok but a0 = {res.a0_um:.4g} um, truth {a0_true} um"


def _measure(image, centre, method, a0_true=None, **kw):
    if method == "jkr_fit" and kw.pop("psf_given", True):
        method = {"use": "jkr_fit", "psf_sigma_um": 0.3}  # the scenes' blur (0.6 px); estimation: test_ricm_truth
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res, _, _ = measure_contact(image, centre, PX_UM, R_um=kw.pop("R_um", R_UM), method=method, **kw)
    assert len(caught) <= MAX_WARNINGS, [str(w.message) for w in caught]
    _check(res, a0_true)
    return res


@pytest.mark.parametrize("method", METHODS)
def test_no_contact_uniform_image(method):
    image = np.full((100, 100), 1000.0)
    res = _measure(image, (50.0, 50.0), method)
    assert res.status.startswith("not resolvable") or res.status.startswith("flagged")


@pytest.mark.parametrize("method", METHODS)
def test_noise_only_image(method):
    image = np.random.default_rng(1).normal(1000.0, 30.0, (100, 100))
    _measure(image, (50.0, 50.0), method)


@pytest.mark.parametrize("method", METHODS)
def test_saturated_contact(method):
    image, centre = _contact()
    sat = np.minimum(image, np.percentile(image, 20))  # clip everything above the darkest fifth
    mask = sat < sat.max()
    _measure(sat, centre, method, a0_true=3.0)
    res = _measure(sat, centre, method, a0_true=3.0, mask=mask)
    assert res.status != "ok"


@pytest.mark.parametrize("method", METHODS)
def test_contrast_below_noise(method):
    image, centre = _contact(effects=[{"use": "read_noise", "sigma": 3.0}])
    _measure(image, centre, method, a0_true=3.0)


@pytest.mark.parametrize("method", METHODS)
def test_contact_at_the_image_edge(method):
    image, centre = _contact(y_um=0.3, x_um=25.0)
    res = _measure(image, centre, method, a0_true=3.0)
    assert res.status != "ok"


@pytest.mark.parametrize("method", METHODS)
def test_fit_started_far_from_the_truth(method):
    """Centre 1.5 um off, R 40 % off and a wide a0 search range: finite, flagged or verdict."""
    image, (cy, cx) = _contact(a0_um=2.5)
    # R 40 % off gives a wrong a0 (the rings are placed by R): never silently "ok"; the
    # centre, 3 px off, is refined by jkr_fit
    _measure(image, (cy + 3.0, cx - 1.0), method, a0_true=2.5, R_um=1.4 * R_UM, a0_max_um=20.0)


def test_jkr_fit_recovers_a0_with_a_wide_search_range():
    if "jkr_fit" not in METHODS:
        pytest.skip("jkr_fit not registered")
    image, centre = _contact(a0_um=2.5)
    res = _measure(image, centre, "jkr_fit", a0_true=2.5, a0_max_um=20.0, psf_given=False)
    assert res.a0_um == pytest.approx(2.5, rel=0.05)


def test_contact_table_is_finite_and_writes(tmp_path):
    image, _ = _contact(effects=[{"use": "read_noise", "sigma": 0.01}])
    empty = np.full((80, 80), 1.0)
    for img in (image, empty):
        table = measure_contacts(img, PX_UM, R_um=R_UM, pair=PAIR, method="threshold_area")
        table.to_csv(tmp_path / "c.csv")  # refuses NaN/inf
