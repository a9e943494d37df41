"""Consistency of Gamma across impacts and routes (katimage.dc.combine, issue 19)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from _budget_scenes import GAMMA, RANGES, one_seed
from katimage.dc.combine import Measurement, combine, compare_routes, measurement_from_row
from katimage.errors import InputError
from katimage.physics import ContactPair, material
from katimage.physics.uncertainty import eq14_budget
from katimage.verdict import Finding

#: one pair's true conditions, shared by its impacts (materials inside their class ranges, pixel 0.5 % large)
TRUE_MATERIALS = {"particle": [7950.0, 2.02e11, 0.29], "substrate": [1400.0, 3.4e9, 0.36]}
PX_TRUE = 4.0 * 1.005


def _row(res):
    return {"name": res.label, "gamma_J_m2": res.gamma_J_m2, "budget": res.budget, "velocity_m_s": res.v_m_s}


@pytest.fixture(scope="module")
def impacts():
    out = {}
    for label, v, g, seed in (("A", 1.4, GAMMA, 11), ("B", 2.2, GAMMA, 12), ("B20", 2.2, 1.2 * GAMMA, 12)):
        res = one_seed(seed, 4.0, gamma=g, v_m_s=v, label=label, true_materials=TRUE_MATERIALS, px_true_um=PX_TRUE)
        assert res is not None and res.budget
        out[label] = measurement_from_row(_row(res))
    return out


def test_independent_values_weighted_mean_and_chi2():
    ms = [Measurement(f"m{i}", "KAT", g, ({"contribution_J_m2": u, "correlation_key": None},))
          for i, (g, u) in enumerate(((10.0, 1.0), (12.0, 2.0), (11.0, 1.0)))]
    c = combine(ms)
    w = np.array([1, 0.25, 1]) / 2.25
    assert c.gamma_J_m2 == pytest.approx(float(w @ [10, 12, 11]))
    assert c.u_J_m2 == pytest.approx(math.sqrt(1 / 2.25))
    chi2 = sum((g - c.gamma_J_m2) ** 2 / u**2 for g, u in ((10, 1), (12, 2), (11, 1)))
    assert c.chi2 == pytest.approx(chi2) and c.dof == 2
    assert c.birge_ratio == pytest.approx(math.sqrt(chi2 / 2))
    assert c.status == "ok" and not c.findings


def test_a_shared_term_does_not_average_down():
    shared = {"contribution_J_m2": 1.0, "correlation_key": "material:E"}
    ms = [Measurement(f"m{i}", "KAT", 10.0, ({"contribution_J_m2": 0.5, "correlation_key": None}, shared))
          for i in range(4)]
    c = combine(ms)
    assert c.u_J_m2 == pytest.approx(math.sqrt(0.25 / 4 + 1.0))  # the material error stays whole
    with pytest.raises(InputError):
        combine([])


def test_two_impacts_combine_consistently_with_the_truth(impacts):
    c = combine([impacts["A"], impacts["B"]])
    assert c.status == "ok", c.findings
    assert c.interval_J_m2[0] <= GAMMA <= c.interval_J_m2[1]
    assert c.n == 2 and c.dof == 1 and 0 < c.p_value <= 1


def test_a_20_percent_disagreement_is_flagged(impacts):
    c = combine([impacts["A"], impacts["B20"]])
    assert c.status == "warning"
    (f,) = c.findings
    assert isinstance(f, Finding) and f.code == "gamma_inconsistent" and "Birge ratio" in f.message
    assert c.p_value < 0.01 and c.scaled
    d = c.to_dict()
    assert d["findings"][0]["code"] == "gamma_inconsistent"


def test_ricm_against_kat(impacts):
    pair = ContactPair(material("316L"), material("UPVC"))
    # RICM through Eq. 14 with the nominal K reads Gamma K_nominal / K_true; the same material error moves the KAT
    # value by (K_nominal / K_true)^(2/5). The UPVC modulus (18 %) enters the two routes differently, so only a
    # large disagreement (here a factor 2) is significant: u of the difference is about 20 %.
    from _budget_scenes import _K

    k_ratio = pair.K_Pa / _K(*TRUE_MATERIALS["particle"][1:], *TRUE_MATERIALS["substrate"][1:])
    for factor, status in ((1.0, "ok"), (2.0, "warning")):
        g = GAMMA * k_ratio * factor
        b = eq14_budget(pair, gamma_J_m2=g, u_stat_J_m2=0.04 * g, a0_um=3.5, R_um=23.0, u_px_rel=0.007, n_mc=0,
                        calibration_key="kat")
        ricm = Measurement("RICM", "RICM", g, tuple(e.to_dict() for e in b.entries))
        out = compare_routes([impacts["A"], impacts["B"]], ricm)
        assert out["status"] == status, out
        if status == "warning":
            assert out["findings"][0]["code"] == "routes_inconsistent"


def test_ranges_of_the_scene_hold_the_true_materials():
    for role, vals in TRUE_MATERIALS.items():
        for v, (lo, hi) in zip(vals, RANGES[role]):
            assert lo <= v <= hi
