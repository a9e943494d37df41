"""Stability of the d_C detector on degenerate PSDs, for every registered estimator.

Every case ends in ``status == "ok"`` with finite positive numbers, or a documented
verdict (a status of :data:`katimage.dc.STATUSES` with a reason) -- never NaN, never a
traceback; the JSON form is valid strict JSON; few warnings.
"""

import json
import math
import warnings

import numpy as np
import pytest

from katimage import registry
from katimage.dc import STATUSES, DcData, Sample, detect
from katimage.physics import ContactPair, material

PAIR = ContactPair(material("borosilicate"), material("borosilicate"))
ESTIMATORS = sorted(registry.available("estimator"))
MAX_WARNINGS = 3


def _sample(d_um, name, area_mm2=1.0):
    d = np.asarray(d_um, dtype=np.float64)
    return Sample(d, np.ones(d.size), area_mm2, name=name)


def _cases():
    rng = np.random.default_rng(7)
    logn = 40.0 * np.exp(0.35 * rng.standard_normal(800))
    cut = 40.0
    yield "one_particle", [30.0], [30.0]
    yield "one_particle_detached", [30.0], []
    yield "identical_sizes_half_kept", np.full(400, 30.0), np.full(200, 30.0)
    yield "empty_after", logn, []
    yield "nothing_detached", logn, logn
    yield "everything_but_dust_detached", logn, [3.0, 4.0]
    yield "one_particle_above_cut", logn, np.append(logn[logn < cut], 120.0)
    yield "hard_cut", logn, logn[logn < cut]
    heavy = 20.0 * (1.0 + rng.pareto(1.2, 1500))  # heavy-tailed (Pareto) sizes
    yield "heavy_tailed", heavy, heavy[heavy < 60.0]
    yield "tiny_and_huge", np.r_[np.full(50, 1e-3), np.full(50, 1e4)], np.full(50, 1e-3)


CASES = list(_cases())


def _check(res):
    assert res.status in STATUSES, res.status
    assert res.reason or res.status == "ok"
    text = json.dumps(res.to_dict(), allow_nan=False)  # strict JSON
    assert "NaN" not in text and "Infinity" not in text
    if res.status == "ok":
        for v in (res.d_c_um, res.gamma_J_m2):
            assert v is not None and math.isfinite(v) and v > 0
        for iv in (res.d_c_interval_um, res.gamma_interval_J_m2):
            if iv is not None:
                assert all(x is None or (math.isfinite(x) and x > 0) for x in iv)
    else:
        assert res.d_c_um is None and res.gamma_J_m2 is None


@pytest.mark.parametrize("estimator", ESTIMATORS)
@pytest.mark.parametrize("name,before,after", CASES, ids=[c[0] for c in CASES])
def test_degenerate_psds_end_in_a_number_or_a_verdict(estimator, name, before, after):
    data = DcData(_sample(before, "before"), _sample(after, "after"))
    spec = {"use": estimator}
    if "n_boot" in {s.name for s in registry.get("estimator", estimator).param_specs()}:
        spec["n_boot"] = 20
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = detect(data, pair=PAIR, v_m_s=2.0, estimator=spec, seed=1)
    assert len(caught) <= MAX_WARNINGS, [str(w.message) for w in caught]
    assert len(res.warnings) <= MAX_WARNINGS, res.warnings
    _check(res)
    if name in ("empty_after", "one_particle_detached", "everything_but_dust_detached"):
        assert res.status == "all_detached"
    if name in ("nothing_detached", "identical_sizes_half_kept"):
        assert res.status != "ok", f"{name}: no size-dependent removal, yet d_C = {res.d_c_um}"
    if name == "hard_cut" and res.status == "ok":
        assert 25.0 < res.d_c_um < 45.0


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_matched_fields_with_everything_or_nothing_kept(estimator):
    rng = np.random.default_rng(3)
    d = 40.0 * np.exp(0.3 * rng.standard_normal(300))
    before = _sample(d, "before")
    for kept in (np.ones(d.size, bool), np.zeros(d.size, bool), d < 40.0):
        data = DcData(before, before.take(kept), retained=kept)
        _check(detect(data, pair=PAIR, v_m_s=2.0, estimator={"use": estimator}, seed=1))


def test_empty_before_set_is_a_clear_error_or_verdict():
    from katimage.errors import KatimageError

    data = DcData(_sample([], "before"), _sample([], "after"))
    try:
        res = detect(data, pair=PAIR, v_m_s=2.0)
    except KatimageError as exc:
        assert "before" in str(exc)
    else:
        _check(res)
        assert res.status != "ok"
