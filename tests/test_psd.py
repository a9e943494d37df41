"""ISO 9276 PSDs: quantiles, moments, classes, Miles-Lantuejoul edge correction, bootstrap."""

from __future__ import annotations

import numpy as np
import pytest

from katimage.psd import class_table, moment_ratio, psd, weighted_quantile
from katimage.table import Table
from katimage.segment.geometry import ml_weights


def _field_table(rng, W=400, H=400, n=100, name="f"):
    """Boolean-model field: lognormal disks with uniform centres; the truth is the population."""
    d = rng.lognormal(np.log(30.0), 0.25, n)
    y, x = rng.uniform(0, H, n), rng.uniform(0, W, n)
    fx = fy = np.ceil(d)
    edge = (y - d / 2 < 0) | (x - d / 2 < 0) | (y + d / 2 > H) | (x + d / 2 > W)
    t = Table({
        "image": np.full(n, name, dtype=object), "d_um": d, "edge": edge, "resolved": np.ones(n, bool),
        "ml_weight": ml_weights(fx, fy, W, H, edge), "px_um": np.ones(n), "image_h_px": np.full(n, H),
        "image_w_px": np.full(n, W),
    })
    return t, d


def test_quantiles_and_moments():
    x = np.array([1.0, 2.0, 3.0, 4.0])
    assert weighted_quantile(x, np.ones(4), 0.5) == pytest.approx(2.5)
    assert moment_ratio(x, np.ones(4), 3, 2) == pytest.approx(np.sum(x**3) / np.sum(x**2))
    assert moment_ratio(x, np.ones(4), 4, 3) == pytest.approx(np.sum(x**4) / np.sum(x**3))


def test_class_table_sums_and_density():
    d = np.array([1.5, 2.5, 2.6, 7.0])
    t = class_table(d, np.ones(4), [1.0, 2.0, 4.0, 8.0], area_mm2=2.0)
    np.testing.assert_array_equal(t["n"], [1, 2, 1])
    assert t["Q0"][-1] == pytest.approx(1.0) and t["Q3"][-1] == pytest.approx(1.0)
    np.testing.assert_allclose(t["dQ3"], np.array([1.5**3, 2.5**3 + 2.6**3, 7.0**3]) / np.sum(d**3))
    np.testing.assert_allclose(t["number_per_mm2"], [0.5, 1.0, 0.5])


def test_miles_lantuejoul_unbiased_and_plain_exclusion_biased():
    rng = np.random.default_rng(11)
    tables, truth = zip(*[_field_table(rng, name=f"f{i}") for i in range(200)])
    pooled = Table.concat(tables)
    true = weighted_quantile(np.concatenate(truth), np.concatenate(truth) ** 3, 0.5)
    ml = psd(pooled).stats["x50_3"]
    plain = psd(pooled, weighting="none").stats["x50_3"]
    assert abs(ml / true - 1) <= 0.01
    assert plain / true - 1 < -0.01 and abs(ml / true - 1) < abs(plain / true - 1)  # big ones touch the edge more
    n_true = np.mean([len(t) for t in truth]) / (400 * 400 * 1e-6)
    assert psd(pooled).stats["number_per_mm2"] == pytest.approx(n_true, rel=0.03)


def test_exclusion_counts_and_bootstrap():
    rng = np.random.default_rng(2)
    t, _ = _field_table(rng, n=80)
    t = t.with_column("resolved", np.arange(80) % 10 != 0)
    p = psd(t, n_boot=200)
    c = p.counts
    assert c["n_total"] == 80 and c["n_unresolved"] == 8
    assert c["n_used"] == int(np.sum(~t["edge"] & t["resolved"]))
    lo, hi = p.ci["x50_0"]
    assert lo <= p.stats["x50_0"] <= hi and hi > lo
    assert psd(t, include_unresolved=True).counts["n_used"] == int(np.sum(~t["edge"]))
    assert "x50_3" in p.summary()


def test_psd_csv(tmp_path):
    from katimage.table import read_csv

    t, _ = _field_table(np.random.default_rng(4))
    psd(t).to_csv(tmp_path / "psd.csv")
    back = read_csv(tmp_path / "psd.csv", required=["x_lo_um", "Q0", "Q3", "number_per_mm2"])
    assert back["Q0"][-1] == pytest.approx(1.0)


def test_psd_names_which_diameter_its_particles_carry():
    rng = np.random.default_rng(5)
    t, _ = _field_table(rng, n=30)
    used = ~np.asarray(t["edge"], bool) & np.asarray(t["resolved"], bool)
    method = np.where(np.arange(len(t)) % 3 == 0, "count", "edge").astype(object)
    cols = {k: t[k] for k in t.columns}
    cols["d_method"] = method
    p = psd(Table(cols))
    n_count = int(np.count_nonzero(used & (method == "count")))
    n_edge = int(np.count_nonzero(used & (method == "edge")))
    assert p.methods == {"edge": n_edge, "count": n_count} and n_count and n_edge
    assert f"edge fit {n_edge} (" in p.summary() and f"pixel count {n_count} (" in p.summary()
    assert p.as_dict()["d_method"] == {"edge": n_edge, "count": n_count}
    assert psd(t).methods == {}  # a table without the column
