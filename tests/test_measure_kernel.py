"""The measure kernel (katimage.segment.measure_kernel) and core geometry (katimage.segment.geometry).

- the whole-image pass equals a per-particle reference built from exact Euclidean
  distances, crowded particles included (1e-12);
- the isolated (dilated-owner) and crowded (nearest-label) owner rules agree on the same
  particles (1e-12);
- the Miles-Lantuejoul weight is unbiased (Monte Carlo);
- unknown levels are NaN (empty CSV cells), never another particle's or 0.0;
- the core never imports a plugin module.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from katimage.segment.geometry import ml_weights
from katimage.segment.measure_kernel import N_CLASSES, nearest_owner, particle_sums

KW = dict(margin_px=4.0, bg_width_px=3.0, core_depth_px=3.0, ring_px=2.0)


def _field(rng, shape, n, r_lo, r_hi, dtype):
    """Random overlapping discs (touching, crowded and isolated ones) and a noisy grey image."""
    H, W = shape
    lab = np.zeros(shape, np.int32)
    yy, xx = np.mgrid[:H, :W]
    for k in range(1, n + 1):
        cy, cx, r = rng.uniform(0, H), rng.uniform(0, W), rng.uniform(r_lo, r_hi)
        lab[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = k
    u = np.unique(lab)
    lut = np.zeros(lab.max() + 1, np.int32)
    lut[u] = np.arange(u.size)
    lab = lut[lab]
    img = ndimage.gaussian_filter(np.where(lab > 0, 60.0, 200.0), 1.0) + rng.normal(0, 6, shape)
    img = np.clip(img, 0, 255)
    return lab, img.astype(dtype) if dtype != np.uint8 else np.rint(img).astype(np.uint8)


def _reference(image, lab):
    """Per-particle sums from exact distances (scipy EDT) and the kernel's owner rule, one particle at a time."""
    m, R, D, w = KW["margin_px"], KW["margin_px"] + KW["bg_width_px"], KW["core_depth_px"], KW["ring_px"]
    d1 = ndimage.distance_transform_edt(lab == 0)  # background: distance to the nearest particle pixel
    depth = ndimage.distance_transform_edt(lab != 0)  # particle: distance to the nearest background pixel
    part = lab > 0
    cls = np.zeros(lab.shape, np.int64)
    cls[~part & (d1 <= m)] = 1
    cls[part & (depth < D)] = 2
    cls[part & (depth >= D) & (depth < D + w)] = 3
    cls[part & (depth >= D + w)] = 4
    cls[~part & (d1 > m) & (d1 <= R)] = 5
    owner = nearest_owner(lab)
    out = {}
    for k in range(1, lab.max() + 1):
        own = owner == k
        g = image.astype(np.float64)
        sums = np.array([g[own & (cls == c)].sum() for c in range(N_CLASSES)])
        nums = np.array([np.count_nonzero(own & (cls == c)) for c in range(N_CLASSES)], float)
        ys, xs = np.nonzero(lab == k)
        med = {}
        for name, cs in (("ring", (3,)), ("deep", (4,)), ("core", (3, 4)), ("annulus", (5,))):
            v = g[own & np.isin(cls, cs)]
            med[name] = np.median(v) if v.size else np.nan
        out[k] = (sums, nums, ys.mean(), xs.mean(), ys.size, med)
    return out


@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.uint16])
def test_whole_image_pass_equals_per_particle_reference(dtype, monkeypatch):
    import katimage.segment.measure_kernel as mk

    monkeypatch.setattr(mk, "_ROWS_PER_STRIP", 37)  # many strips: particles cut by strip boundaries
    rng = np.random.default_rng(5)
    lab, img = _field(rng, (150, 170), 45, 3.0, 13.0, dtype)
    s = particle_sums(img, lab, **KW)
    assert s.crowded.sum() > 10 and (~s.crowded).sum() >= 1  # both kinds present
    ref = _reference(img, lab)
    for j, k in enumerate(s.ids.tolist()):
        sums, nums, cy, cx, count, med = ref[k]
        np.testing.assert_allclose(s.grey_sum[j, 1:], sums[1:], rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(s.n_px[j, 1:], nums[1:])
        assert s.count[j] == count
        assert abs(s.cy[j] - cy) < 1e-12 * max(1.0, cy) and abs(s.cx[j] - cx) < 1e-12 * max(1.0, cx)
        for name, v in med.items():
            np.testing.assert_allclose(s.median[name][j], v, rtol=1e-12, equal_nan=True)


def test_isolated_and_crowded_owner_rules_agree():
    """Particles without neighbours: the dilated owner (fast path) and the nearest label (crowded path)."""
    rng = np.random.default_rng(8)
    H = W = 240
    lab = np.zeros((H, W), np.int32)
    yy, xx = np.mgrid[:H, :W]
    k = 0
    for cy in range(20, H - 10, 40):
        for cx in range(20, W - 10, 40):
            k += 1
            r = rng.uniform(3.0, 11.0)
            lab[(yy - cy - rng.uniform(-3, 3)) ** 2 + (xx - cx - rng.uniform(-3, 3)) ** 2 <= r * r] = k
    img = np.clip(ndimage.gaussian_filter(np.where(lab > 0, 50.0, 190.0), 1.2) + rng.normal(0, 5, lab.shape), 0, 255)
    from katimage.segment.measure_kernel import label_moments

    ids = np.arange(1, lab.max() + 1)
    count, cy, cx = label_moments(lab, ids)
    prof = (cy, cx, np.sqrt(count / np.pi), 6.0, 0.25, 3)
    for image in (np.rint(img).astype(np.uint8), img):
        a = particle_sums(image, lab, profile=prof, **KW)
        b = particle_sums(image, lab, owner_rule="nearest", profile=prof, **KW)
        assert not a.crowded.any()
        np.testing.assert_allclose(a.cy, cy, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(a.count, count)
        for x, y in ((a.grey_sum, b.grey_sum), (a.n_px, b.n_px), (a.cy, b.cy), (a.cx, b.cx),
                     (a.prof_n, b.prof_n), (a.prof_grey, b.prof_grey), (a.prof_r, b.prof_r)):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=0)
        for name in a.median:
            np.testing.assert_allclose(a.median[name], b.median[name], rtol=1e-12, atol=0, equal_nan=True)


def test_measure_stage_isolated_and_crowded_particles_agree():
    """The same particle gets the same sub-pixel diameter whether a neighbour sits within the reach or not."""
    from katimage.registry import create

    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[:120, :200]
    disc = lambda cy, cx, r: (yy - cy) ** 2 + (xx - cx) ** 2 <= r * r  # noqa: E731
    img = np.full((120, 200), 200.0) + rng.normal(0, 3, (120, 200))
    lab = np.zeros((120, 200), np.int32)
    lab[disc(60, 50, 9)] = 1
    lab[disc(60, 150, 9)] = 2
    img[disc(60, 50, 9)] = img[disc(60, 150, 9)] = 60.0
    # a neighbour 15 px right of particle 2 (beyond its classes and theirs, inside the reach): crowded
    lab2 = lab.copy()
    lab2[disc(60, 177, 2)] = 3
    img2 = img.copy()
    img2[disc(60, 177, 2)] = 60.0
    # same class limits in both images; the grey-level integral (the edge fit shares its optics
    # image-wide, so a new particle may move them: its kernel sums are compared above)
    meas = create("stage", {"use": "measure", "adapt_to_blur": False, "diameter": "subpixel"})
    t1, t2 = meas.apply(img, lab, 1.0), meas.apply(img2, lab2, 1.0)
    from katimage.segment.geometry import crowded

    box = np.array([[s[0].start, s[0].stop, s[1].start, s[1].stop] for s in ndimage.find_objects(lab2)])
    assert crowded(*box.T, 8).tolist() == [False, True, True]
    for col in ("d_um", "area_subpx_um2", "bg_grey", "fg_grey", "y_um", "x_um"):
        np.testing.assert_allclose(t2[col][:2], t1[col], rtol=1e-12, atol=0)


@pytest.mark.parametrize("d_px", [10.0, 40.0])
def test_miles_lantuejoul_weight_is_unbiased(d_px):
    """Disc centres thrown uniformly over a 100 px frame: the weighted count of the kept
    particles (no pixel on row/column 0 or 99) equals the number thrown."""
    rng = np.random.default_rng(int(d_px))
    W = H = 100
    r = rng.uniform(0.95, 1.05, 80000) * d_px / 2
    n = r.size
    cy, cx = rng.uniform(0, H, n), rng.uniform(0, W, n)  # a kept disc has its centre in the frame

    def extent(c, c_other):
        """First and last pixel row covered by the disc (pixel centres at i + 0.5)."""
        near = np.abs(np.floor(c_other) + 0.5 - c_other)  # the column nearest the centre
        half = np.sqrt(np.clip(r * r - near * near, 0, None))
        return np.ceil(c - 0.5 - half), np.floor(c - 0.5 + half)

    y0, y1 = extent(cy, cx)
    x0, x1 = extent(cx, cy)
    kept = (y0 >= 1) & (y1 <= H - 2) & (x0 >= 1) & (x1 <= W - 2)
    fy, fx = y1 - y0 + 1, x1 - x0 + 1
    w = ml_weights(fx, fy, W, H, ~kept)
    expected = n
    se = w.std() * np.sqrt(n) / expected
    assert abs(w.sum() / expected - 1) < 4 * se, (w.sum() / expected, se)
    old = np.where(kept, W * H / ((W - fx) * (H - fy)), 0.0)  # the former weight: biased low
    assert old.sum() / expected < 1 - 4 * se


def test_unknown_levels_are_empty_not_borrowed(tmp_path):
    """A particle without core has fg_grey NaN (an empty CSV cell) and the pixel-count diameter."""
    from katimage.registry import create
    from katimage.table import read_csv

    yy, xx = np.mgrid[:80, :80]
    img = np.full((80, 80), 200.0)
    lab = np.zeros((80, 80), np.int32)
    big = (yy - 25) ** 2 + (xx - 25) ** 2 <= 10**2
    small = (yy - 60) ** 2 + (xx - 60) ** 2 <= 1.5**2
    img[big] = 40.0
    img[small] = 100.0
    lab[big], lab[small] = 1, 2
    t = create("stage", {"use": "measure", "diameter": "subpixel"}).apply(img, lab, 1.0)
    assert t["fg_local"].tolist() == [True, False] and t["subpx_ok"].tolist() == [True, False]
    assert t["fg_grey"][0] == 40.0 and np.isnan(t["fg_grey"][1]) and t["bg_grey"][1] == 200.0
    assert t["d_um"][1] == t["d_count_um"][1]
    t.to_csv(tmp_path / "p.csv")
    line = (tmp_path / "p.csv").read_text().splitlines()[2].split(",")
    assert line[t.columns.index("fg_grey")] == ""
    back = read_csv(tmp_path / "p.csv")
    assert np.isnan(back["fg_grey"][1]) and back["bg_grey"][1] == 200.0
    import json

    from katimage.jsonio import json_safe

    row = json.loads(json.dumps(json_safe(list(t.filter([1]).rows())), allow_nan=False))[0]
    assert row["fg_grey"] is None and row["bg_grey"] == 200.0


def test_core_never_imports_a_plugin_module(tmp_path):
    code = ("import sys, katimage.synth.kat, katimage.overlay, katimage.segment.geometry, "
            "katimage.segment.measure_kernel; print(sorted(m for m in sys.modules if m.startswith('katimage.plugins')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=tmp_path).stdout.strip()  # the installed package, not the source folder
    assert out == "[]"


def test_blur_estimate_follows_the_psf():
    """The blur measured on the particles' edges tracks the PSF drawn by the independent renderer."""
    from _truth_fields import render_field

    from katimage.segment.measure_kernel import blur_sigma_px

    for d_px, psf in ((10.0, 1.0), (20.0, 2.0), (20.0, 4.0)):
        f = render_field((384, 384), d_median_px=d_px, gsd=1.1, touching=0.0, psf_sigma_px=psf, halo="none",
                         highlight=0.0, texture=0.0, limb=0.0, seed=3)
        t = f.truth
        lab = np.zeros(f.image.shape, np.int32)
        yy, xx = np.mgrid[: f.image.shape[0], : f.image.shape[1]]
        for k, i in enumerate(np.flatnonzero(~t["is_dust"]), 1):  # labels a threshold would give (not the truth)
            lab[(yy - t["y_px"][i]) ** 2 + (xx - t["x_px"][i]) ** 2 < (t["d_px"][i] / 2 + 0.5) ** 2] = k
        s = particle_sums(f.image, lab, **KW)
        got = blur_sigma_px(f.image, lab, s.box, s.ids, s.count)
        total = np.hypot(psf, np.sqrt(1 / 12))  # PSF and pixel box
        assert abs(got / total - 1) < 0.25, (d_px, psf, got)


def _blurred_discs(rng, shape, n, d_lo, d_hi, sigma, halo=0.0, halo_w=0.9, dark=True):
    """Discs (analytic pixel coverage by 8 x 8 supersampling), an optional exponential halo ring,
    Gaussian blur and noise; returns image, labels (threshold at half contrast) and true radii."""
    H, W = shape
    s = 8
    yy, xx = (np.mgrid[: H * s, : W * s] + 0.5) / s - 0.5
    obj = np.zeros((H * s, W * s))
    radii, cen = [], []
    while len(radii) < n:
        r = rng.uniform(d_lo, d_hi) / 2
        cy, cx = rng.uniform(r + 8, H - r - 8), rng.uniform(r + 8, W - r - 8)
        if any(np.hypot(cy - a, cx - b) < r + q + 10 for (a, b), q in zip(cen, radii)):
            continue
        radii.append(r)
        cen.append((cy, cx))
        y0, y1, x0, x1 = (int(max(0, (cy - r - 8) * s)), int(min(H * s, (cy + r + 8) * s)),
                          int(max(0, (cx - r - 8) * s)), int(min(W * s, (cx + r + 8) * s)))
        rr = np.hypot(yy[y0:y1, x0:x1] - cy, xx[y0:y1, x0:x1] - cx)
        obj[y0:y1, x0:x1] += np.where(rr <= r, 1.0, -halo * np.exp(-(rr - r) / halo_w) * (rr < r + 6 * halo_w))
    obj = obj.reshape(H, s, W, s).mean((1, 3))
    c = -0.5 if dark else 0.6
    img = 1000.0 * (1.0 + c * ndimage.gaussian_filter(obj, sigma)) + rng.normal(0, 5.0, shape)
    lab, _ = ndimage.label(ndimage.gaussian_filter(obj, sigma) > 0.5)
    order = [lab[int(round(a)), int(round(b))] for a, b in cen]
    return img, lab, np.array(radii), np.array(order)


@pytest.mark.parametrize("halo", [0.0, 0.2])
def test_edge_fit_finds_the_radius_under_blur_and_halo(halo):
    """The edge-profile diameter of blurred discs (with a bright halo ring outside the edge, where
    the grey-level integral is biased) is within 0.5 % (median) of the drawn one; not told the PSF."""
    from katimage.registry import create

    rng = np.random.default_rng(11)
    img, lab, radii, order = _blurred_discs(rng, (260, 260), 40, 9.0, 13.0, 1.0, halo=halo)
    t = create("stage", {"use": "measure", "min_px_per_d": 0.0}).apply(img, lab, 1.0)
    row = {k: i for i, k in enumerate(np.asarray(t["label"]).tolist())}
    j = np.array([row[k] for k in order.tolist()])
    rel = np.asarray(t["d_um"])[j] / (2 * radii) - 1
    assert np.asarray(t["edge_ok"])[j].all()
    assert abs(t["edge_sigma_px"][0] / np.hypot(1.0, np.sqrt(1 / 12)) - 1) < 0.1
    assert np.median(np.abs(rel)) < 0.005, np.median(rel)
    if halo:
        integral = 2 * np.sqrt(np.asarray(t["area_subpx_um2"])[j] / np.pi) / (2 * radii) - 1
        assert np.median(integral) < -0.01  # the integral counts the halo's light


def test_edge_fit_finds_the_radius_of_a_disc_blurred_over_most_of_its_width():
    """R / sigma about 1.7 (d 9-11 px, PSF sigma 3 px): the blob's width still gives R once the
    image's blur is known (fitted, not told); the grey-level integral's window misses the tails."""
    from katimage.registry import create

    rng = np.random.default_rng(12)
    img, lab, radii, order = _blurred_discs(rng, (200, 200), 20, 9.0, 11.0, 3.0)
    t = create("stage", {"use": "measure", "min_px_per_d": 0.0}).apply(img, lab, 1.0)
    row = {k: i for i, k in enumerate(np.asarray(t["label"]).tolist())}
    j = np.array([row[k] for k in order.tolist()])
    assert np.asarray(t["edge_ok"])[j].all()
    assert abs(t["edge_sigma_px"][0] / 3.0 - 1) < 0.1
    rel = np.asarray(t["d_um"])[j] / (2 * radii) - 1
    assert np.median(np.abs(rel)) < 0.01, np.median(rel)


def test_edge_fit_flags_a_blob_blurred_over_its_width():
    """R / sigma below RHO_MIN (d 9-11 px, PSF sigma 4 px): edge_ok is False and d_um is another estimate."""
    from katimage.registry import create

    rng = np.random.default_rng(12)
    img, lab, radii, order = _blurred_discs(rng, (200, 200), 20, 9.0, 11.0, 4.0)
    t = create("stage", {"use": "measure", "min_px_per_d": 0.0}).apply(img, lab, 1.0)
    ok = np.asarray(t["edge_ok"])
    assert ok.mean() < 0.2
    np.testing.assert_array_equal(np.isnan(np.asarray(t["d_edge_um"])), ~ok)
    assert np.all(np.isfinite(np.asarray(t["d_um"])))


def test_levenberg_marquardt_finds_scipy_least_squares_minimum_within_bounds():
    """The optics fit's Levenberg-Marquardt (kept out of the measure command's imports)
    reaches scipy's bounded least-squares minimum, inside the box and on its bound."""
    from scipy.optimize import least_squares

    from katimage.segment.edge_profile import _levenberg_marquardt

    t = np.linspace(0.0, 4.0, 60)
    y = 2.0 * np.exp(-0.7 * t) + 0.3 * np.cos(2.0 * t) + 0.01 * np.random.default_rng(3).standard_normal(t.size)

    def resid(x):
        return x[0] * np.exp(-x[1] * t) + x[2] * np.cos(2.0 * t) - y

    for hi in (np.inf, 0.2):  # the third parameter free, then held by its bound
        lo_b, hi_b = np.array([0.0, 0.0, -1.0]), np.array([10.0, 5.0, hi])
        x, cost = _levenberg_marquardt(resid, np.array([1.0, 0.2, 0.0]), lambda x: np.clip(x, lo_b, hi_b),
                                       xtol=1e-9, ftol=1e-14, max_iter=200)
        ref = least_squares(resid, [1.0, 0.2, 0.0], bounds=(lo_b, hi_b), xtol=1e-12, ftol=1e-14).x
        np.testing.assert_allclose(x, ref, atol=2e-5)
        assert cost == pytest.approx(float(resid(x) @ resid(x)), rel=1e-12)
        assert np.all(x <= hi_b) and np.all(x >= lo_b)
    assert x[2] == 0.2


def test_dome_table_is_the_blurred_projected_thickness():
    """The limb term's table (a sphere's projected thickness sqrt(1 - r^2 / R^2) on the disc, blurred
    by a unit Gaussian) against a brute-force 2-D blur of the same dome on a fine grid."""
    from katimage.segment.edge_profile import _base_cells, _lookup

    for R in (2.5, 5.0, 12.0):
        ss = 12  # samples per unit sigma
        half = int((R + 7) * ss)
        yy, xx = np.mgrid[-half:half + 1, -half:half + 1] / ss
        rr = np.hypot(yy, xx)
        dome = np.sqrt(np.clip(1 - (rr / R) ** 2, 0, 1))
        blurred = ndimage.gaussian_filter(dome, ss, truncate=6.0)
        t = np.arange(max(R - 12.0, 0.0), R + 5, 0.5)  # the profile window reaches 12 sigma inside
        ref = blurred[half, half + np.rint(t * ss).astype(int)]
        got = _lookup(np.full((1, 1), R), ((t - R))[None, :], _base_cells()[1])[0][0]
        np.testing.assert_allclose(got, ref, atol=2e-3)


def test_tabulated_model_agrees_with_the_direct_one():
    """fit_radii's one-table model (disc, dome and halo folded into one bilinear table per optics)
    against the disc and dome tables with the halo evaluated at the bins (the optics fit's)."""
    from katimage.segment.edge_profile import EdgeOptics, _basis

    rng = np.random.default_rng(5)
    R = rng.uniform(3.0, 30.0, 200)
    r = np.clip(R[:, None] + rng.uniform(-20, 20, (200, 60)), 0.05, None)  # |v| up to 22: the window's reach
    for o in (EdgeOptics(1.3), EdgeOptics(2.1, -0.3, 1.2), EdgeOptics(0.9, 0.25, 0.6, limb_amp=0.3)):
        B, dB = _basis(r, R, o)
        Bt, dBt = _basis(r, R, o, tabulated=True)
        np.testing.assert_allclose(Bt, B, atol=2e-4)
        np.testing.assert_allclose(dBt, dB, atol=2e-4 / o.sigma_px)


def _limb_field(d_px, psf_share, limb, pol, seed):
    from _truth_fields import render_field

    return render_field((768, 768), d_median_px=d_px, gsd=1.15, coverage=0.15, touching=0.35, ratio_min=0.2,
                        polarity=pol, psf_sigma_px=psf_share * d_px, limb=limb, highlight=0.0, halo="none",
                        texture=0.0, gradient=0.0, vignetting=0.0, seed=seed)


def _rel_err(f):
    from _truth_fields import match_truth
    from katimage.segment import default_pipeline

    t = default_pipeline().run(f.image, 1.0, keep_intermediates=False).table
    m = match_truth(f.truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                    edge=np.asarray(t["edge"]), resolved=np.asarray(t["resolved"]))
    return m.rel_err, t


@pytest.mark.parametrize("d_px,psf_share", [(10, 0.1), (20, 0.15)])
@pytest.mark.parametrize("limb,pol", [(0.35, "bright"), (-0.3, "dark")])
def test_edge_fit_fits_the_limb_shading_of_resolved_spheres(d_px, psf_share, limb, pol):
    """Spheres whose rim has 35 % more or 30 % less contrast than their centre (tests/_truth_fields.py,
    crowded, touching pairs; not told the PSF or the limb): the image's fitted limb is within 0.1 of
    the drawn one and the ECD unbiased (the flat-disc model was 3-4 % off here)."""
    rel, t = _rel_err(_limb_field(d_px, psf_share, limb, pol, seed=21))
    assert abs(float(t["limb_amp"][0]) - limb) < 0.1, float(t["limb_amp"][0])
    assert abs(np.median(rel)) < 0.004 and np.median(np.abs(rel)) < 0.006, (np.median(rel), np.median(np.abs(rel)))


@pytest.mark.parametrize("psf_share", [0.1, 0.25])
def test_flat_discs_get_no_limb_nor_halo(psf_share):
    """Flat discs without a halo: the optics' halo and limb terms fail their F test (noise alone
    does not add them: an unwanted narrow halo moved every edge by +0.5 %), and under a PSF of
    0.25 d (R / sigma 2, below RHO_LIMB) the limb is not fitted (there it ran to its bound, +17 %):
    there ``limb_amp == 0`` holds by that gate, and the bias is what tests it."""
    for pol in ("bright", "dark"):
        rel, t = _rel_err(_limb_field(10, psf_share, 0.0, pol, seed=22))
        assert float(t["limb_amp"][0]) == 0.0 and float(t["halo_amp"][0]) == 0.0, (t["limb_amp"][0], t["halo_amp"][0])
        assert abs(np.median(rel)) < 0.005, np.median(rel)


def _pairs_under_wide_psf(seed: int, sigma_px: float = 5.0):
    """Nine large discs (R 24-28 px), each with a small one (R 8-10 px) touching it at a random
    angle, and 18 isolated discs (R 9-11 px) for the optics; 4 x 4 area-sampled discs, a
    Gaussian PSF of ``sigma_px``, noise; labels: the true discs (drawn here, not by katimage)."""
    rng = np.random.default_rng(seed)
    H = W = 600
    discs = []
    for cy, cx in [(y, x) for y in (80, 230, 380) for x in (80, 230, 380)]:
        a, R, r = rng.uniform(0, 2 * np.pi), 26.0 + rng.uniform(-2, 2), 9.0 + rng.uniform(-1, 1)
        discs += [(cy, cx, R), (cy + (R + r) * np.sin(a), cx + (R + r) * np.cos(a), r)]
    discs += [(cy, 520 + rng.uniform(-3, 3), 10.0 + rng.uniform(-1, 1)) for cy in range(60, 560, 55)]
    discs += [(510 + rng.uniform(-3, 3), cx, 10.0 + rng.uniform(-1, 1)) for cx in range(60, 460, 55)]
    yy, xx = np.mgrid[:H, :W]
    lab = np.zeros((H, W), np.int32)
    cover = np.zeros((H, W))
    s = 4
    sub = (np.arange(H * s) + 0.5) / s - 0.5
    for i, (cy, cx, r) in enumerate(discs):
        lab[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = i + 1
        y0, y1, x0, x1 = int(cy - r - 2), int(cy + r + 3), int(cx - r - 2), int(cx + r + 3)
        m = (sub[y0 * s:y1 * s, None] - cy) ** 2 + (sub[None, x0 * s:x1 * s] - cx) ** 2 <= r * r
        cover[y0:y1, x0:x1] += m.reshape(y1 - y0, s, x1 - x0, s).mean((1, 3))
    img = 40.0 + 160.0 * ndimage.gaussian_filter(np.clip(cover, 0, 1), sigma_px) + rng.normal(0, 2.0, (H, W))
    return img, lab, 2.0 * np.array([r for _, _, r in discs])


def test_small_particle_touching_a_large_one_keeps_its_interior_under_a_wide_psf():
    """Under a PSF of 5 px the pixels near the large label and their mirror images cover a small
    partner's whole interior; its profile then keeps the mirror images (measure stage,
    ``_profiles_with_interior``), and its edge diameter stays within 1 % (median) of the truth.
    With the symmetric profile alone the same partners came out 2.1-3.0 % (median) large, up to +9.6 %.

    A unit test of the measure stage: it is given the true partition (its input), so the split is
    not tested here. Through the whole default pipeline the same small partners are -2 to +10 %
    off (median |error| 3.6 %, seed 5): the split places their boundary elsewhere."""
    from katimage.registry import create

    img, lab, d_px = _pairs_under_wide_psf(5)
    t = create("stage", {"use": "measure"}).apply(img, lab, 1.0)
    e = np.asarray(t["d_um"]) / d_px - 1
    small, large = e[1:18:2], e[0:18:2]
    assert np.all(np.asarray(t["edge_ok"])[:18])
    assert abs(float(np.asarray(t["edge_sigma_px"])[0]) - 5.0) < 0.25
    assert np.median(np.abs(small)) <= 0.01 and np.max(np.abs(small)) <= 0.04, np.round(100 * small, 2)
    assert np.max(np.abs(large)) <= 0.005, np.round(100 * large, 2)


def test_sharp_pixel_box_spheres_with_a_limb_get_the_edge_fit():
    """Spheres with no PSF beyond the pixel box and a rim with 30 % more contrast than the centre
    (tests/_truth_fields.py): the blur alone is fitted under SIGMA_MIN_PX, the full model (limb
    included) above it, so the edge fit holds. The blur test used to come first: every particle
    then kept the grey-level integral, +3.4 % at 10 px/d."""
    rel, t = _rel_err(_limb_field(10, 0.0, 0.3, "bright", seed=40))
    method = np.asarray(t["d_method"]).astype(str)
    assert np.mean(method == "edge") > 0.95, np.unique(method, return_counts=True)
    assert np.median(np.abs(rel)) < 0.004, np.median(np.abs(rel))


def _step_edge_field(rng, shape=(512, 512), n=60):
    """Point-sampled discs (a pixel is in where its centre is: a step edge, no partial pixels) with an
    edge-enhanced rim (an SEM's edge brightening inside, an undershoot outside) and surface texture."""
    H, W = shape
    yy, xx = np.mgrid[:H, :W].astype(float)
    img = np.full(shape, 40.0)
    truth = []
    for _ in range(n * 20):
        if len(truth) == n:
            break
        r = rng.uniform(8, 20)
        cy, cx = rng.uniform(r + 4, H - r - 4), rng.uniform(r + 4, W - r - 4)
        if any(np.hypot(cy - y, cx - x) < r + q + 6 for y, x, q in truth):
            continue
        truth.append((cy, cx, r))
        d = np.hypot(yy - cy, xx - cx) - r
        body = d < 0
        img[body] = 150.0 + 60.0 * np.exp(d[body] / 1.5) + 20.0 * np.sin(0.9 * yy[body] + 1.3 * xx[body])
        ring = (d >= 0) & (d < 2)
        img[ring] -= 15.0
    img = np.clip(img + rng.normal(0, 4, shape), 0, 255)
    return np.rint(img).astype(np.uint8), np.array(truth)


def test_step_edges_are_counted_at_each_particles_mid_level():
    """Where the edges are one-pixel steps (the fitted blur is under SIGMA_MIN_PX), d_um is the
    count of raw pixels on the particle's side of its own mid-level near its edge: the
    integral's one-interior-level premise fails on an edge-brightened, textured particle, and
    the mask of the filtered image moves with the global threshold's place."""
    from katimage.segment import default_pipeline

    img, truth = _step_edge_field(np.random.default_rng(3))
    t = default_pipeline().run(img, 1.0, keep_intermediates=False).table
    assert float(t["edge_sigma_px"][0]) < 0.3
    assert set(np.asarray(t["d_method"]).astype(str)) == {"midlevel"}
    y, x = np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5
    k = np.argmin(np.hypot(y[:, None] - truth[None, :, 0], x[:, None] - truth[None, :, 1]), axis=1)
    d_true = 2 * truth[k, 2]
    rel = np.asarray(t["d_um"]) / d_true - 1
    assert len(t) == len(truth) and len(set(k)) == len(truth)
    assert np.median(np.abs(rel)) < 0.005 and np.percentile(np.abs(rel), 95) < 0.015, \
        (np.median(np.abs(rel)), np.percentile(np.abs(rel), 95))
    # the scene tests the rule: the integral and the filtered mask's count are biased here
    d_int = 2 * np.sqrt(np.asarray(t["area_subpx_um2"]) / np.pi) / d_true - 1
    assert np.median(d_int) > 0.005 and np.median(np.asarray(t["d_count_um"]) / d_true - 1) > 0.03


@pytest.mark.slow
def test_absorbing_spheres_are_sized_with_the_concave_shading_term():
    """Spheres in transmission (Beer-Lambert thickness contrast, tests/_lit_spheres.py), 20 px/d,
    PSF 0.05 d: the limb and the concave curvature of the thickness profile are fitted
    (without the curvature term d_um was -1.2 % here)."""
    from _lit_spheres import match, render
    from katimage.segment import default_pipeline

    img, truth = render(d_median_px=20, mode="absorb", psf="gauss", psf_px=1.0, seed=25)
    t = default_pipeline().run(img, 1.0, keep_intermediates=False).table
    rel, _, _, _ = match(truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]), img.shape)
    assert float(t["curv_amp"][0]) > 0.05 and float(t["limb_amp"][0]) < -0.8, (t["limb_amp"][0], t["curv_amp"][0])
    assert abs(np.median(rel)) < 0.004 and np.median(np.abs(rel)) < 0.005, (np.median(rel), np.median(np.abs(rel)))
