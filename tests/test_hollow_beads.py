"""Hollow-looking particles and bead fields, drawn outside the package (tests/_bead_fields.py).

A bead in bright field thresholds as a dark ring around a centre at or above the
background. Left a hole, the split's distance transform has its ridge along the ring and
cuts it into arcs; :func:`katimage.segment.geometry.hollow_holes` finds such centres (round,
inside a thin ring) and the split cuts the disc they outline. The default pipeline is told
the pixel size only.
"""

from __future__ import annotations

import numpy as np
import pytest

from _bead_fields import match, place, render
from katimage.segment import Pipeline, default_pipeline
from katimage.segment.geometry import hollow_holes


def _discs(shape, centres, r):
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    m = np.zeros(shape, bool)
    for y, x in centres:
        m |= (yy - y) ** 2 + (xx - x) ** 2 <= r * r
    return m


def test_a_ring_has_a_hollow_centre_and_pockets_between_particles_do_not():
    yy, xx = np.mgrid[:200, :200]
    r = np.hypot(yy - 100, xx - 100)
    ring = (r < 30) & (r >= 21)
    assert np.array_equal(hollow_holes(ring), r < 21)
    # an island inside the hole stays the island's
    island = ring | (r < 3)
    got = hollow_holes(island)
    assert not (got & island).any() and got.sum() == np.count_nonzero((r < 21) & (r >= 3))
    # the substrate enclosed by 3 and by 6 touching discs: cusped, or inside a thick ring
    for n in (3, 6):
        rr = 20.0 / np.sin(np.pi / n)
        cs = [(100 + rr * np.sin(2 * np.pi * k / n), 100 + rr * np.cos(2 * np.pi * k / n)) for k in range(n)]
        loop = _discs((200, 200), cs, 20.5)
        assert not hollow_holes(loop).any(), n
    # a ring the frame cuts open: its centre reaches the frame, and is the same particle's
    cut = (np.hypot(yy - 8, xx - 100) < 30) & (np.hypot(yy - 8, xx - 100) >= 21)
    assert np.array_equal(hollow_holes(cut), np.hypot(yy - 8, xx - 100) < 21)
    # a rim as wide as the hole: hollow only when the centre is lit beyond the background, away from
    # the particles' side (a dark rim around a bright centre); a centre at the background's level is not
    thick = (r < 30) & (r >= 13)
    rng = np.random.default_rng(0)
    img = 100.0 + rng.normal(0.0, 2.0, thick.shape) - 50.0 * thick
    assert not hollow_holes(thick).any() and not hollow_holes(thick, image=img, polarity="dark").any()
    img[r < 13] += 10.0
    assert np.array_equal(hollow_holes(thick, image=img, polarity="dark"), r < 13)
    assert not hollow_holes(thick, image=img, polarity="bright").any()
    assert not hollow_holes(np.zeros((50, 50), bool)).any()
    assert not hollow_holes(_discs((64, 64), [(32, 32)], 20)).any()


def _field(d_px, kind, seed, photons=2000.0):
    rng = np.random.default_rng(seed)
    shape = (768, 768)
    beads = place(rng, shape, int(0.12 * shape[0] * shape[1] / (np.pi * d_px**2 / 4)), d_px, touching=0.3)
    return render(shape, beads, kind, seed=seed, photons=photons), beads


def _interior(beads, shape, margin=2.0):
    r = beads[:, 2] / 2
    return ((beads[:, 0] - r > margin) & (beads[:, 0] + r < shape[0] - margin)
            & (beads[:, 1] - r > margin) & (beads[:, 1] + r < shape[1] - margin))


def _recall(res, beads, shape):
    t = res.table
    e = np.asarray(t["edge"], bool)
    inner = _interior(beads, shape)
    return match(beads[inner], np.asarray(t["y_um"])[~e] - 0.5, np.asarray(t["x_um"])[~e] - 0.5)


@pytest.mark.slow
@pytest.mark.parametrize("d_px, seed, min_recall, max_extra", [(12, 1, 0.9, 0.1), (20, 1, 0.98, 0.05), (30, 2, 0.98, 0.05)])
def test_brightfield_beads_are_one_object_each_and_say_they_are_hollow(d_px, seed, min_recall, max_extra):
    """Measured (interior beads): 12, 20, 30 px/d recall 0.937, 1.000, 1.000 and 0.063, 0.000, 0.011
    extra objects a bead; without ``hollow``: 0.71, 0.69, 0.79 and 0.38, 2.2, 1.1 (the rings cut
    into arcs). ImageJ (Gaussian 1, Otsu, Fill Holes, Watershed, Analyze Particles) on the same
    fields: 0.964, 1.000, 1.000 and 0.095, 0.033, 0.054."""
    img, beads = _field(d_px, "brightfield", seed)
    res = default_pipeline().run(img, 1.0, keep_intermediates=False)
    recall, extra = _recall(res, beads, img.shape)
    assert recall >= min_recall and extra <= max_extra, (recall, extra)
    assert "hollow" in [f.code for f in res.findings]
    d = default_pipeline().to_dict()
    for st in d["stages"]:
        if st["use"] == "watershed":
            st["hollow"] = False
    recall_off, extra_off = _recall(Pipeline.from_dict(d).run(img, 1.0, keep_intermediates=False), beads, img.shape)
    assert recall_off < recall - 0.1 and extra_off > extra, (recall_off, extra_off)


@pytest.mark.slow
def test_fluorescent_beads_are_sized_and_not_hollow():
    img, beads = _field(20, "fluorescent", 3)
    res = default_pipeline().run(img, 1.0, keep_intermediates=False)
    recall, extra = _recall(res, beads, img.shape)
    assert recall >= 0.99 and extra <= 0.02, (recall, extra)
    assert res.info["n_hollow"] == 0
    t = res.table
    ok = np.asarray(t["resolved"], bool) & ~np.asarray(t["edge"], bool)
    x50 = float(np.median(np.asarray(t["d_um"])[ok]))
    x50_true = float(np.median(beads[_interior(beads, img.shape), 2]))
    assert abs(x50 / x50_true - 1) < 0.01, (x50, x50_true)


def test_beads_mostly_under_the_resolution_limit_warn_that_the_psd_is_their_tail():
    """8 px beads: most lie under 10 px per diameter; the PSD of the few above is no x50 of them."""
    img, _ = _field(8, "fluorescent", 4)
    res = default_pipeline().run(img, 1.0, keep_intermediates=False)
    codes = [f.code for f in res.findings]
    assert "mostly_unresolved" in codes and res.status == "warning", codes
