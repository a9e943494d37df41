"""Issue 13's acceptance, on scenes katimage did not draw (tests/_truth_fields.py).

The default pipeline (:func:`katimage.segment.default_pipeline`) is told the pixel size
only: never the polarity, the PSF, the threshold, the centres or the sizes. Scenes:

- ``10 px/d``, ``20 px/d``: 1024 x 1024 fields, lognormal sizes (gsd 1.15), 15 %
  coverage, 35 % of the particles in touching pairs (ratio down to 1 : 5), dust, specular
  highlight, halo, texture, limb shading, gradient and vignetting, shot + read noise,
  12 bits; four fields: bright and dark particles, bright and dark halos, a Gaussian PSF
  of 0.10, 0.15, 0.20 and 0.25 d;
- near-empty fields (0.5 % coverage, 8 bits, read noise as in the demo) and an empty one;
- a KAT experiment at 2.96 m/s, 316L on borosilicate (Eq. 12 via katimage.physics),
  survivors about 1 % of the particles.

Errors are ``d_um / d_true - 1`` of the detections matched one to one with interior
particles of the truth; recall over the interior particles, precision over the counted
detections (a dust speck counts as false when the table calls it resolved).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from _truth_fields import lognormal_diameters, match_truth, render_field
from katimage.segment import default_pipeline

PX_UM = 0.5
#: (polarity, halo, PSF sd as a share of the median diameter) of the four fields of a scene
LOOKS = (("dark", "bright", 0.10), ("bright", "dark", 0.15), ("dark", "dark", 0.20), ("bright", "bright", 0.25))


def _px(table, px_um):
    """Table centroids and diameters in px, pixel-centre convention.

    katimage's ``y_um``/``x_um`` put a pixel's centre at +0.5 px (ImageJ, katimage.table).
    """
    return (np.asarray(table["y_um"]) / px_um - 0.5, np.asarray(table["x_um"]) / px_um - 0.5,
            np.asarray(table["d_um"]) / px_um)


def _measure(f, px_um=PX_UM):
    res = default_pipeline().run(f.image, px_um, keep_intermediates=False)
    y, x, d = _px(res.table, px_um)
    m = match_truth(f.truth, y, x, d, edge=np.asarray(res.table["edge"]), resolved=np.asarray(res.table["resolved"]))
    return res, m


@lru_cache(maxsize=None)
def realistic(ppd: int):
    """Pooled match statistics of the four fields at ``ppd`` px per median diameter."""
    rel, n_true, n_match, n_counted, n_false, polar = [], 0, 0, 0, 0, []
    for k, (pol, halo, psf) in enumerate(LOOKS):
        f = render_field((1024, 1024), d_median_px=ppd, gsd=1.15, coverage=0.15, touching=0.35, ratio_min=0.2,
                         polarity=pol, halo=halo, psf_sigma_px=psf * ppd, seed=100 * ppd + k)
        res, m = _measure(f)
        rel.append(m.rel_err)
        n_true += m.n_true
        n_match += len(m.truth_index)
        n_counted += m.n_counted
        n_false += len(m.false_index)
        polar.append((pol, res.polarity))
    rel = np.concatenate(rel)
    a = np.abs(rel)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "bias": float(np.median(rel)),
            "recall": n_match / n_true, "precision": n_match / max(n_counted, 1), "n_true": n_true,
            "n_false": n_false, "polarity": polar}


#: Targets the default pipeline misses today, with the figure measured (re-measured at each commit).
MISSES = {
    "ecd10": "median 1.11 %, p95 5.03 % (bias -0.2 %) misses 0.5 % / 2 %",
    "ecd20": "median 1.73 %, p95 6.07 % (bias +0.7 %) misses 0.3 % / 1 %",
}


def _miss(key):
    return pytest.mark.xfail(strict=True, reason=MISSES[key]) if key in MISSES else (lambda f: f)


def _fmt(s):
    return (f"median {100 * s['median']:.2f} %, p95 {100 * s['p95']:.2f} %, bias {100 * s['bias']:+.2f} %, "
            f"recall {s['recall']:.3f}, precision {s['precision']:.3f} (n = {s['n_true']})")


@pytest.mark.slow
def test_polarity_found_on_every_realistic_field():
    for ppd in (10, 20):
        for truth, found in realistic(ppd)["polarity"]:
            assert found == truth, f"{ppd} px/d: {truth} particles taken for {found}"


@pytest.mark.slow
@_miss("ecd10")
def test_ecd_error_at_10_px_per_d():
    s = realistic(10)
    assert s["median"] <= 0.005 and s["p95"] <= 0.02, _fmt(s)


@pytest.mark.slow
@_miss("rp10")
def test_recall_precision_at_10_px_per_d():
    s = realistic(10)
    assert s["recall"] >= 0.98 and s["precision"] >= 0.99, _fmt(s)


@pytest.mark.slow
@_miss("ecd20")
def test_ecd_error_at_20_px_per_d():
    s = realistic(20)
    assert s["median"] <= 0.003 and s["p95"] <= 0.01, _fmt(s)


@pytest.mark.slow
@_miss("rp20")
def test_recall_precision_at_20_px_per_d():
    s = realistic(20)
    assert s["recall"] >= 0.98 and s["precision"] >= 0.99, _fmt(s)


# ------------------------------------------------------------------ near-empty fields


def _near_empty(pol, seed, coverage=0.005):
    # noise as in the demo (katimage sample: read noise 0.01 of full scale on a 0.8 background), 8 bits
    return render_field((1024, 1024), d_median_px=14, gsd=1.3, coverage=coverage, touching=0.0, polarity=pol,
                        photons=None, read_sd=0.0125, bits=8, dust=0.5, seed=seed)


@_miss("near_empty")
def test_near_empty_fields_give_under_1_percent_false_particles():
    counted = false = 0
    for k, pol in enumerate(("dark", "bright", "dark", "bright")):
        f = _near_empty(pol, 500 + k)
        assert f.coverage < 0.01
        _, m = _measure(f)
        counted += m.n_counted
        false += len(m.false_index)
    assert counted > 0
    assert false / counted < 0.01, f"{false} false of {counted} counted detections on 4 near-empty fields"


@_miss("empty")
def test_empty_field_gives_no_particles():
    f = render_field((1024, 1024), n_particles=0, polarity="dark", photons=None, read_sd=0.0125, bits=8, seed=600)
    res = default_pipeline().run(f.image, PX_UM, keep_intermediates=False)
    resolved = int(np.sum(np.asarray(res.table["resolved"], bool))) if len(res.table) else 0
    assert resolved == 0, f"{resolved} resolved particles ({len(res.table)} rows) on an empty field"


# ------------------------------------------------------------------ KAT near-empty case

KAT_V_M_S = 2.96
KAT_PX_UM = 2.0
KAT_FIELDS = 5
KAT_MEDIAN_UM, KAT_GSD = 60.0, 1.25  # survivors (d < d_C = 35.6 um) about 1 % of the particles
KAT_PER_FIELD = 200


@lru_cache(maxsize=None)
def kat_case():
    """Gamma of the near-empty KAT experiment, measured from rendered fields (see the module notes)."""
    from katimage.dc import detect
    from katimage.physics import ContactPair, material
    from katimage.table import Table

    pair = ContactPair(material("316L"), material("borosilicate"))
    gamma_true = 102.84  # J/m2: d_C = 35.6 um at 2.96 m/s (the paper's case B, Eq. 12)
    dc_px = pair.dc_from_gamma(gamma_true, KAT_V_M_S) * 1e6 / KAT_PX_UM
    rng = np.random.default_rng(13)
    before, after, n_before, n_surv = [], [], 0, 0
    for k in range(KAT_FIELDS):
        d_b = lognormal_diameters(rng, KAT_PER_FIELD, KAT_MEDIAN_UM / KAT_PX_UM, KAT_GSD)
        d_a = lognormal_diameters(rng, KAT_PER_FIELD, KAT_MEDIAN_UM / KAT_PX_UM, KAT_GSD)
        d_a = d_a[d_a < dc_px]  # Eq. 12 fate at the true Gamma: smaller particles stay
        pol = "bright" if k % 2 else "dark"
        fb = render_field((1024, 1024), diameters_px=d_b, touching=0.2, polarity=pol, seed=700 + k)
        fa = render_field((1024, 1024), diameters_px=d_a, polarity=pol, seed=800 + k)
        n_before += fb.params["n_particles"]
        n_surv += fa.params["n_particles"]
        before.append(default_pipeline().run(fb.image, KAT_PX_UM, name=f"before_{k}", keep_intermediates=False).table)
        after.append(default_pipeline().run(fa.image, KAT_PX_UM, name=f"after_{k}", keep_intermediates=False).table)
    area_mm2 = KAT_FIELDS * 1024 * 1024 * KAT_PX_UM**2 * 1e-6
    # detect's defaults: the survivors are told from false detections by a count test
    res = detect(Table.concat(before), Table.concat(after), pair=pair, v_m_s=KAT_V_M_S,
                 area_before_mm2=area_mm2, area_after_mm2=area_mm2)
    return {"status": res.status, "reason": res.reason, "gamma": res.gamma_J_m2, "gamma_true": gamma_true,
            "d_c_um": res.d_c_um, "d_c_true_um": dc_px * KAT_PX_UM, "n_before": n_before, "n_surv": n_surv,
            "rows_after": int(sum(len(t) for t in after))}


def _fmt_kat(k):
    if k["status"] != "ok":
        return f"{k['status']}: {k['reason']}"
    return (f"Gamma {k['gamma']:.2f} vs {k['gamma_true']} J/m2 ({100 * (k['gamma'] / k['gamma_true'] - 1):+.1f} %), "
            f"d_C {k['d_c_um']:.2f} vs {k['d_c_true_um']:.2f} um, {k['n_surv']} survivors of {k['n_before']}, "
            f"{k['rows_after']} rows in the after tables")


@pytest.mark.slow
@_miss("kat")
def test_kat_run_with_one_percent_survivors_gives_gamma_within_4_percent():
    k = kat_case()
    assert 0.004 < k["n_surv"] / k["n_before"] < 0.02
    assert k["status"] == "ok", _fmt_kat(k)
    assert abs(k["gamma"] / k["gamma_true"] - 1.0) <= 0.04, _fmt_kat(k)

if __name__ == "__main__":  # the figures behind the assertions: python tests/test_accuracy_independent.py
    for ppd in (10, 20):
        print(f"{ppd} px/d, 4 fields (every effect):", _fmt(realistic(ppd)), realistic(ppd)["polarity"])
    print("KAT 2.96 m/s, about 1 % survivors:", _fmt_kat(kat_case()))
