"""Independent truth fields: particle micrographs drawn with code that shares nothing with katimage.

This module imports numpy and scipy only (never ``katimage``), in the spirit of trackpy's
``artificial.py``: it draws a field of spheres whose exact projected diameters are known,
with the appearance real micrographs show, and matches a detector's output against them.
Accuracy tests and benchmarks use it so that the scene and the estimator cannot share a
mistake (same pixel convention, same blur model, same idea of an edge).

Optics of one field (:func:`render_field`)
------------------------------------------
The object is drawn on a supersampled grid (``s`` samples per pixel, 2 to 8, finer for
small particles; edges anti-aliased by the signed distance), as a background of level 1
plus, for each unit (a singleton or a touching pair), a local perturbation:

- body: the particle's level ``1 + c`` (``c < 0`` dark, ``c > 0`` bright particles,
  varying +-12 % from particle to particle), a limb term (rim darker or brighter,
  ``c * limb * (1 - z)`` with ``z`` the sphere's height), surface texture (a random
  sum of plane waves of wavelength 0.1-0.3 d, amplitude ``texture * |c|``) and a
  specular highlight (a Gaussian spot 0.25-0.45 r off the centre, toward the field's
  light direction, always brighter);
- halo: a ring outside the edge, ``h * |c| * exp(-(r - R) / w)``, ``w = 0.06 d``, bright
  or dark for the whole field;
- overlap: in an overlapping pair the front particle hides the back one; halos are
  drawn only outside every body of the unit.

The perturbation is convolved with the Gaussian PSF *and* the pixel's box in one step,
``K(t) = Phi((t + 1/2) / sigma) - Phi((t - 1/2) / sigma)`` per axis (the exact pixel
integral of the blurred object), applied as two small matrix products per unit (separable),
so the PSF acts before the pixel binning. Then the illumination (a linear gradient and a
radial vignetting) multiplies the field, and the camera adds shot noise (``photons`` at the
background level), read noise (``read_sd`` of the background level) and quantises to
``bits`` (the brightest noise-free pixel at 85 % of full scale).

Pixel convention: pixel ``(i, j)`` covers ``[i - 1/2, i + 1/2) x [j - 1/2, j + 1/2)``, so
a centre at ``(y, x)`` lies at row ``y``, column ``x`` as scikit-image's ``regionprops``
centroid reports it.

Placement is random (never a grid, unless ``placement="grid"`` is asked for as a best
case), with rejection so that particles that are not partners keep ``gap_px`` apart.
A share ``touching`` of the particles sits in touching pairs: one partner drawn from the
size distribution, the other larger by a ratio drawn log-uniform in ``[1, 1/ratio_min]``
(unequal pairs down to 1 : 5), in contact (``overlap=(0, 0)``) or overlapping by a share
of the smaller diameter. Dust specks (1-3 px, flagged ``is_dust``) are not particles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.special import ndtr

__all__ = ["TruthField", "Match", "CROWDED_LOOK", "crowded_field", "lognormal_diameters", "render_field", "render_units",
           "match_truth"]


# ----------------------------------------------------------------------------- data


@dataclass
class TruthField:
    """A rendered field and its truth.

    Attributes
    ----------
    image : (M, N) ndarray
        uint8 (``bits <= 8``) or uint16 camera image.
    truth : dict of (K,) ndarray
        ``y_px``, ``x_px`` (centre, pixel-centre convention), ``d_px`` (exact projected
        diameter), ``is_dust`` (bool), ``edge`` (bool: the particle, blurred, reaches
        within one pixel of the border), ``partner`` (index of the touching partner or
        -1), ``overlap_px`` (how far the pair's discs overlap, 0 when in contact).
    params : dict
        What was drawn for the field: ``polarity``, ``halo``, ``psf_sigma_px``,
        ``light_deg``, ``limb``, ``supersample`` ... (never given to an estimator).
    """

    image: np.ndarray
    truth: dict
    params: dict = field(default_factory=dict)

    @property
    def particles(self) -> np.ndarray:
        """Boolean mask of the rows that are particles (not dust)."""
        return ~self.truth["is_dust"]

    @property
    def coverage(self) -> float:
        """Share of the field covered by particle bodies (overlaps counted twice)."""
        d = self.truth["d_px"][self.particles]
        return float(np.sum(np.pi / 4.0 * d**2) / self.image.size)


@dataclass
class Match:
    """Detections matched one to one with the truth (see :func:`match_truth`)."""

    truth_index: np.ndarray  # matched truth rows
    det_index: np.ndarray  # matched detection rows (same order)
    rel_err: np.ndarray  # d_detected / d_true - 1 of each matched pair
    n_true: int  # interior truth particles (the recall denominator)
    n_counted: int  # detections that count (TP + FP)
    false_index: np.ndarray  # detections counted as false particles
    missed_index: np.ndarray  # interior truth particles without a detection
    dust_counted: int  # false particles that are dust specks taken for particles

    @property
    def recall(self) -> float:
        return len(self.truth_index) / self.n_true if self.n_true else float("nan")

    @property
    def precision(self) -> float:
        return len(self.truth_index) / self.n_counted if self.n_counted else float("nan")

    @property
    def false_share(self) -> float:
        """False particles / counted detections (0 when nothing was counted)."""
        return len(self.false_index) / self.n_counted if self.n_counted else 0.0

    def stats(self) -> dict:
        """median |e|, p95 |e|, bias (median e), recall, precision, counts."""
        a = np.abs(self.rel_err)
        return {
            "median": float(np.median(a)) if a.size else float("nan"),
            "p95": float(np.percentile(a, 95)) if a.size else float("nan"),
            "bias": float(np.median(self.rel_err)) if a.size else float("nan"),
            "recall": self.recall,
            "precision": self.precision,
            "n_true": self.n_true,
            "n_matched": len(self.truth_index),
            "n_false": len(self.false_index),
            "n_dust_counted": self.dust_counted,
        }


# ----------------------------------------------------------------------------- sizes


def lognormal_diameters(rng, n: int, median_px: float, gsd: float, *, min_px: float = 0.0) -> np.ndarray:
    """``n`` diameters from a lognormal of ``median_px`` and geometric sd ``gsd`` (>= ``min_px``)."""
    d = median_px * np.exp(np.log(gsd) * rng.standard_normal(n)) if gsd > 1.0 else np.full(n, float(median_px))
    while min_px > 0 and np.any(d < min_px):
        bad = d < min_px
        d[bad] = median_px * np.exp(np.log(gsd) * rng.standard_normal(int(bad.sum())))
    return d


# ----------------------------------------------------------------------------- placement


class _Hash:
    """Uniform grid of placed discs for the rejection test."""

    def __init__(self, cell: float):
        self.cell = float(cell)
        self.cells: dict = {}
        self.y: list = []
        self.x: list = []
        self.r: list = []

    def free(self, y, x, r, gap) -> bool:
        c = self.cell
        reach = r + gap
        span = int(math.ceil(reach / c)) + 1
        cy, cx = int(y // c), int(x // c)
        for iy in range(cy - span, cy + span + 1):
            for ix in range(cx - span, cx + span + 1):
                for k in self.cells.get((iy, ix), ()):
                    if math.hypot(self.y[k] - y, self.x[k] - x) < self.r[k] + r + gap:
                        return False
        return True

    def add(self, y, x, r) -> None:
        k = len(self.y)
        self.y.append(y)
        self.x.append(x)
        self.r.append(r)
        self.cells.setdefault((int(y // self.cell), int(x // self.cell)), []).append(k)


def _units(rng, shape, d_median_px, gsd, coverage, n_particles, touching, ratio_min, overlap, min_px):
    """Diameters grouped in units: list of (d_a,) or (d_a, d_b, overlap_share)."""
    q = touching / (2.0 - touching) if touching > 0 else 0.0  # share of units that are pairs
    target = coverage * shape[0] * shape[1] if n_particles is None else None
    units, area, count = [], 0.0, 0
    while (target is not None and area < target) or (target is None and count < n_particles):
        d_a = float(lognormal_diameters(rng, 1, d_median_px, gsd, min_px=min_px)[0])
        if rng.random() < q and (target is not None or count + 2 <= n_particles):
            ratio = math.exp(rng.uniform(math.log(ratio_min), 0.0))
            d_b = d_a / ratio
            o = rng.uniform(*overlap)
            units.append((d_a, d_b, o))
            area += np.pi / 4 * (d_a**2 + d_b**2)
            count += 2
        else:
            units.append((d_a,))
            area += np.pi / 4 * d_a**2
            count += 1
    return units


def _units_from(rng, d, touching, overlap):
    """Units of given diameters: a share ``touching`` of them paired as they come (random order)."""
    q = touching / (2.0 - touching) if touching > 0 else 0.0
    d = d[rng.permutation(d.size)]
    units, i = [], 0
    while i < d.size:
        if i + 1 < d.size and rng.random() < q:
            units.append((float(d[i]), float(d[i + 1]), rng.uniform(*overlap)))
            i += 2
        else:
            units.append((float(d[i]),))
            i += 1
    return units


def _place(rng, shape, units, gap_px, placement, tries=60):
    """Centres of every particle of the units: list of (y, x, d, partner_offset, overlap_px)."""
    M, N = shape
    dmax = max(max(u[:2]) if len(u) == 3 else u[0] for u in units) if units else 1.0
    grid = _Hash(max(dmax + gap_px, 4.0))
    out = []
    order = sorted(range(len(units)), key=lambda i: -sum(units[i][:2]) if len(units[i]) == 3 else -units[i][0])
    if placement == "grid":
        pitch = dmax + 2 * gap_px + 2.0
        n_side_y, n_side_x = int(M // pitch), int(N // pitch)
        slots = [((iy + 0.5) * pitch, (ix + 0.5) * pitch) for iy in range(n_side_y) for ix in range(n_side_x)]
        for slot, i in zip(slots, order):
            u = units[i]
            if len(u) == 3:  # a pair on one grid slot
                d_a, d_b, o = u
                dist = (d_a + d_b) / 2 - o * min(d_a, d_b)
                theta = rng.uniform(0, 2 * np.pi)
                wa = d_b / (d_a + d_b)
                ya, xa = slot[0] + wa * dist * math.sin(theta), slot[1] + wa * dist * math.cos(theta)
                yb, xb = ya - dist * math.sin(theta), xa - dist * math.cos(theta)
                out += [(ya, xa, d_a, 1, o * min(d_a, d_b)), (yb, xb, d_b, -1, o * min(d_a, d_b))]
            else:
                out.append((slot[0], slot[1], u[0], 0, 0.0))
        return out
    for i in order:
        u = units[i]
        for _ in range(tries):
            yc, xc = rng.uniform(0, M), rng.uniform(0, N)
            if len(u) == 1:
                if grid.free(yc, xc, u[0] / 2, gap_px):
                    grid.add(yc, xc, u[0] / 2)
                    out.append((yc, xc, u[0], 0, 0.0))
                    break
                continue
            d_a, d_b, o = u
            ov = o * min(d_a, d_b)
            dist = (d_a + d_b) / 2 - ov
            theta = rng.uniform(0, 2 * np.pi)
            ya, xa = yc, xc
            yb, xb = yc + dist * math.sin(theta), xc + dist * math.cos(theta)
            if grid.free(ya, xa, d_a / 2, gap_px) and grid.free(yb, xb, d_b / 2, gap_px):
                grid.add(ya, xa, d_a / 2)
                grid.add(yb, xb, d_b / 2)
                out += [(ya, xa, d_a, 1, ov), (yb, xb, d_b, -1, ov)]
                break
    return out


# ----------------------------------------------------------------------------- optics


def _pixel_kernel(out0: int, n_out: int, start: float, n_samples: int, s: int, sigma_px: float) -> np.ndarray:
    """(n_out, n_samples) float32 weights: Gaussian PSF convolved with the pixel box.

    Sample ``u`` lies at ``start + (u + 1/2) / s`` (pixel-centre convention) and stands
    for ``1/s`` px of the object (midpoint rule on the supersampled grid); output pixel
    ``i`` is centred at ``out0 + i``. The weight depends on ``i * s - u`` only, so the
    kernel is evaluated once per offset and indexed.
    """
    lag = (np.arange(n_out) * s)[:, None] - np.arange(n_samples)[None, :]
    lags = np.arange(lag.min(), lag.max() + 1)
    t = out0 - start - 0.5 / s + lags / s
    if sigma_px <= 1e-6:
        k = (np.abs(t) < 0.5).astype(np.float64)
    else:
        k = ndtr((t + 0.5) / sigma_px) - ndtr((t - 0.5) / sigma_px)
    return (k / s).astype(np.float32)[lag - lags[0]]


def _texture(rng, yy, xx, d, n_waves=6):
    """Separable random sum of plane waves (zero mean, sd ~ 1) on the grid yy (H,) x xx (W,)."""
    lam = rng.uniform(0.1, 0.3, n_waves) * d
    ang = rng.uniform(0, np.pi, n_waves)
    ph = rng.uniform(0, 2 * np.pi, n_waves)
    ky, kx = 2 * np.pi / lam * np.sin(ang), 2 * np.pi / lam * np.cos(ang)
    ay = ky[None, :] * yy[:, None] + ph[None, :]
    ax = kx[None, :] * xx[:, None]
    # cos(ay + ax) = cos ay cos ax - sin ay sin ax
    cy = np.concatenate([np.cos(ay), -np.sin(ay)], axis=1)
    cx = np.concatenate([np.cos(ax), np.sin(ax)], axis=1)
    return np.einsum("ik,jk->ij", cy, cx, optimize=False) * math.sqrt(2.0 / n_waves)


def _body(rng, dy, dx, d, c, look, s):
    """(coverage, body perturbation) of one sphere on its local grid (dy (H,), dx (W,) from the centre)."""
    R = d / 2.0
    r = np.sqrt(dy[:, None] ** 2 + dx[None, :] ** 2)
    cov = np.clip(0.5 - (r - R) * s, 0.0, 1.0)
    z = np.sqrt(np.clip(1.0 - (r / R) ** 2, 0.0, 1.0))
    val = c * (1.0 + look["limb"] * (1.0 - z))
    if look["texture"] > 0:
        val = val + look["texture"] * abs(c) * _texture(rng, dy, dx, d)
    if look["highlight"] > 0:
        off = rng.uniform(0.25, 0.45) * R
        ang = look["light_rad"] + rng.normal(0, 0.2)
        hy, hx = off * math.sin(ang), off * math.cos(ang)
        hs = rng.uniform(0.1, 0.18) * R
        gy = np.exp(-0.5 * ((dy - hy) / hs) ** 2)
        gx = np.exp(-0.5 * ((dx - hx) / hs) ** 2)
        val = val + look["highlight"] * abs(c) * rng.uniform(0.7, 1.3) * np.outer(gy, gx)
    return cov, r, val


def render_units(image_shape, centres, look, rng, sigma_px, supersample=None, accumulate=None):
    """Sum of the blurred, pixel-integrated perturbations of units into an (M, N) float64 array.

    ``centres``: list of units, each a list of ``(y, x, d, contrast, is_dust)``; the first
    listed particle of a unit is at the back.
    """
    M, N = image_shape
    out = np.zeros(image_shape) if accumulate is None else accumulate
    reach_psf = int(math.ceil(4.0 * sigma_px)) + 1
    for unit in centres:
        d_max = max(p[2] for p in unit)
        s = int(supersample) if supersample else int(np.clip(math.ceil(48.0 / d_max), 2, 8))
        halo_w = 0.06 * d_max + 0.3
        ext = 0.0 if all(p[4] for p in unit) else (look["halo"] != 0) * 5.0 * halo_w
        ys = [p[0] for p in unit]
        xs = [p[1] for p in unit]
        rs = [p[2] / 2 for p in unit]
        y0 = int(math.floor(min(y - r for y, r in zip(ys, rs)) - ext)) - 1
        y1 = int(math.ceil(max(y + r for y, r in zip(ys, rs)) + ext)) + 2
        x0 = int(math.floor(min(x - r for x, r in zip(xs, rs)) - ext)) - 1
        x1 = int(math.ceil(max(x + r for x, r in zip(xs, rs)) + ext)) + 2
        oy0, oy1 = max(0, y0 - reach_psf), min(M, y1 + reach_psf)
        ox0, ox1 = max(0, x0 - reach_psf), min(N, x1 + reach_psf)
        if oy0 >= oy1 or ox0 >= ox1:
            continue
        sy = y0 - 0.5 + (np.arange((y1 - y0) * s) + 0.5) / s
        sx = x0 - 0.5 + (np.arange((x1 - x0) * s) + 0.5) / s
        pert = np.zeros((sy.size, sx.size))
        union = np.zeros_like(pert)
        halo = np.zeros_like(pert)
        for (y, x, d, c, dust) in unit:
            cov, r, val = _body(rng, sy - y, sx - x, d, c, look if not dust else _DUST_LOOK, s)
            pert = pert * (1.0 - cov) + cov * val  # the later particle is in front
            union = np.maximum(union, cov)
            if look["halo"] != 0 and not dust:
                w = 0.06 * d + 0.3
                halo = halo + look["halo"] * abs(c) * np.exp(-np.clip(r - d / 2, 0.0, None) / w) * (r < d / 2 + 5 * w)
        pert = pert + halo * (1.0 - union)
        ky = _pixel_kernel(oy0, oy1 - oy0, y0 - 0.5, sy.size, s, sigma_px)
        kx = _pixel_kernel(ox0, ox1 - ox0, x0 - 0.5, sx.size, s, sigma_px)
        pert = pert.astype(np.float32)
        if pert.size < 40_000:  # einsum's own loops: small GEMMs pay OpenBLAS's thread start-up
            out[oy0:oy1, ox0:ox1] += \
                np.einsum("iv,jv->ij", np.einsum("iu,uv->iv", ky, pert, optimize=False), kx, optimize=False)
        else:
            out[oy0:oy1, ox0:ox1] += (ky @ pert) @ kx.T
    return out


_DUST_LOOK = {"limb": 0.0, "texture": 0.0, "highlight": 0.0, "halo": 0.0, "light_rad": 0.0}


def _illumination(shape, gradient, vignetting, angle_rad):
    M, N = shape
    yy = (np.arange(M) - (M - 1) / 2) / max(M, N)
    xx = (np.arange(N) - (N - 1) / 2) / max(M, N)
    ramp = 1.0 + gradient * (yy[:, None] * math.sin(angle_rad) + xx[None, :] * math.cos(angle_rad))
    rr = (yy[:, None] ** 2 + xx[None, :] ** 2) / 0.5
    return ramp * (1.0 - vignetting * rr)


def _camera(rng, signal, photons, read_sd, bits):
    """Shot noise, read noise and quantisation of a noise-free signal (1 = background level)."""
    full = 2**bits - 1
    gain = 0.85 * full / (float(signal.max()) * (photons or 1.0))
    e = rng.poisson(np.clip(signal, 0, None) * photons).astype(np.float64) if photons else signal.copy()
    if read_sd:
        e += rng.normal(0.0, read_sd * (photons or 1.0), signal.shape)
    out = np.clip(np.rint(e * gain), 0, full)
    return out.astype(np.uint8 if bits <= 8 else np.uint16)


# ----------------------------------------------------------------------------- field


def render_field(
    shape_px=(1024, 1024),
    *,
    d_median_px: float = 10.0,
    gsd: float = 1.15,
    min_d_px: float = 0.0,
    coverage: float = 0.15,
    n_particles: int | None = None,
    diameters_px=None,
    touching: float = 0.35,
    ratio_min: float = 0.2,
    overlap=(0.0, 0.0),
    gap_px: float = 1.5,
    placement: str = "random",
    polarity: str | None = None,
    contrast: float | None = None,
    highlight: float = 0.6,
    halo: str | None = None,
    halo_amp: float = 0.2,
    texture: float = 0.12,
    limb: float | None = None,
    gradient: float = 0.3,
    vignetting: float = 0.25,
    psf_sigma_px: float | None = None,
    photons: float | None = 2000.0,
    read_sd: float = 0.005,
    bits: int = 12,
    dust: float = 0.05,
    supersample: int | None = None,
    seed: int = 0,
) -> TruthField:
    """Draw one micrograph of spheres with exact diameters.

    Parameters
    ----------
    shape_px : (int, int)
        Image shape (M, N).
    d_median_px, gsd, min_d_px : float
        Lognormal size distribution of the particles drawn (median, geometric sd, lower
        cut) [px]. The larger partner of an unequal pair lies outside it (see module notes).
    coverage : float
        Share of the field the particle bodies cover (ignored when ``n_particles`` or
        ``diameters_px`` is given).
    n_particles : int, optional
        Number of particles instead of a coverage.
    diameters_px : (K,) array_like, optional
        Exact diameters to place instead of drawing them (a share ``touching`` paired as
        they come, no larger partners added). For KAT fields whose particles are a given set.
    touching : float
        Share of the particles that sit in touching pairs.
    ratio_min : float
        Smallest diameter ratio of a pair (log-uniform in ``[ratio_min, 1]``).
    overlap : (float, float)
        Range of the overlap of a pair's discs, as a share of the smaller diameter
        (``(0, 0)``: in contact).
    gap_px : float
        Least distance between the edges of particles that are not partners.
    placement : {"random", "grid"}
        Random (default) or a square grid (a labelled best case for benchmarks).
    polarity : {"bright", "dark"}, optional
        Particles brighter or darker than the background (random when None).
    contrast : float, optional
        ``|c|`` of the particle level ``1 + c`` (drawn when None: 0.45-0.7 dark, 0.6-1.2 bright).
    highlight : float
        Specular highlight amplitude as a share of ``|c|`` (0: none).
    halo : {"bright", "dark", "none"}, optional
        Halo ring outside the edge (random bright or dark when None).
    halo_amp : float
        Halo amplitude as a share of ``|c|``.
    texture : float
        Surface texture amplitude (sd) as a share of ``|c|``.
    limb : float, optional
        Rim term: the level at the rim is ``1 + c * (1 + limb)`` (drawn in [-0.3, 0.4] when None).
    gradient, vignetting : float
        Illumination: a linear ramp of that peak-to-peak share across the field at a random
        angle, and a radial fall-off of that share at the corners.
    psf_sigma_px : float, optional
        Gaussian PSF sd [px] (drawn in [0.1, 0.25] x ``d_median_px`` when None).
    photons : float or None
        Expected photo-electrons per pixel at the background level (None: no shot noise).
    read_sd : float
        Read noise sd as a share of the background level.
    bits : int
        Bit depth of the output (uint8 up to 8 bits, else uint16).
    dust : float
        Dust specks (1-3 px, ``is_dust``) per particle.
    supersample : int, optional
        Samples per pixel (2-8 chosen from the size when None).
    seed : int
        Seed of the random generator (the field is reproducible).

    Returns
    -------
    TruthField
    """
    if placement not in ("random", "grid"):
        raise ValueError(f"placement={placement!r}; expected 'random' or 'grid'")
    rng = np.random.default_rng(seed)
    M, N = int(shape_px[0]), int(shape_px[1])
    pol = polarity or ("bright" if rng.random() < 0.5 else "dark")
    if pol not in ("bright", "dark"):
        raise ValueError(f"polarity={polarity!r}; expected 'bright', 'dark' or None")
    halo_kind = halo or ("bright" if rng.random() < 0.5 else "dark")
    sign = 1.0 if pol == "bright" else -1.0
    c0 = contrast if contrast is not None else (rng.uniform(0.6, 1.2) if pol == "bright" else rng.uniform(0.45, 0.7))
    sigma = float(psf_sigma_px) if psf_sigma_px is not None else float(rng.uniform(0.1, 0.25) * d_median_px)
    look = {
        "limb": float(limb) if limb is not None else float(rng.uniform(-0.3, 0.4)),
        "texture": float(texture),
        "highlight": float(highlight),
        "halo": {"bright": 1.0, "dark": -1.0, "none": 0.0}[halo_kind] * halo_amp,
        "light_rad": float(rng.uniform(0, 2 * np.pi)),
    }
    if pol == "dark":  # a dark particle cannot go below zero light
        look["limb"] = min(look["limb"], 0.9 / c0 - 1.0)
    if diameters_px is not None:
        units = _units_from(rng, np.asarray(diameters_px, float), touching, overlap)
    else:
        units = _units(rng, (M, N), d_median_px, gsd, coverage, n_particles, touching, ratio_min, overlap, min_d_px)
    placed = _place(rng, (M, N), units, gap_px, placement)
    n_p = len(placed)
    # dust specks: placed clear of the particles
    n_dust = int(rng.poisson(dust * n_p)) if dust > 0 else 0
    tree = cKDTree(np.array([(p[0], p[1]) for p in placed])) if placed else None
    r_max = max((p[2] / 2 for p in placed), default=0.0)
    specks = []
    for _ in range(n_dust * 20):
        if len(specks) >= n_dust:
            break
        y, x, d = rng.uniform(0, M), rng.uniform(0, N), rng.uniform(1.0, 3.0)
        if tree is not None:
            near = tree.query_ball_point((y, x), r_max + d + gap_px + 2)
            if any(math.hypot(placed[k][0] - y, placed[k][1] - x) < placed[k][2] / 2 + d / 2 + gap_px + 2 for k in near):
                continue
        specks.append((y, x, d))
    # units for the renderer, contrast per particle
    render_list, i = [], 0
    while i < n_p:
        y, x, d, link, ov = placed[i]
        c = sign * c0 * rng.uniform(0.88, 1.12)
        if link == 1:
            y2, x2, d2, _, _ = placed[i + 1]
            c2 = sign * c0 * rng.uniform(0.88, 1.12)
            render_list.append([(y, x, d, c, False), (y2, x2, d2, c2, False)][:: 1 if rng.random() < 0.5 else -1])
            i += 2
        else:
            render_list.append([(y, x, d, c, False)])
            i += 1
    for y, x, d in specks:
        render_list.append([(y, x, d, sign * c0 * rng.uniform(0.5, 1.0), True)])
    pert = render_units((M, N), render_list, look, rng, sigma, supersample)
    light_rad = rng.uniform(0, 2 * np.pi)
    signal = (1.0 + pert) * _illumination((M, N), gradient, vignetting, light_rad)
    image = _camera(rng, signal, photons, read_sd, bits)
    # truth table
    ys = np.array([p[0] for p in placed] + [s[0] for s in specks], dtype=np.float64)
    xs = np.array([p[1] for p in placed] + [s[1] for s in specks], dtype=np.float64)
    ds = np.array([p[2] for p in placed] + [s[2] for s in specks], dtype=np.float64)
    partner = np.full(ys.size, -1, dtype=np.int64)
    overlap_px = np.zeros(ys.size)
    for k, p in enumerate(placed):
        if p[3] == 1:
            partner[k], partner[k + 1] = k + 1, k
            overlap_px[k] = overlap_px[k + 1] = p[4]
    margin = ds / 2 + 3.0 * sigma + 1.0
    edge = (ys < margin) | (xs < margin) | (ys > M - 1 - margin) | (xs > N - 1 - margin)
    is_dust = np.zeros(ys.size, bool)
    is_dust[n_p:] = True
    truth = {"y_px": ys, "x_px": xs, "d_px": ds, "is_dust": is_dust, "edge": edge,
             "partner": partner, "overlap_px": overlap_px}
    params = {"polarity": pol, "halo": halo_kind, "psf_sigma_px": sigma, "contrast": c0,
              "limb": look["limb"], "texture": texture, "highlight": highlight,
              "light_deg": math.degrees(look["light_rad"]), "gradient": gradient,
              "vignetting": vignetting, "illumination_deg": math.degrees(light_rad),
              "photons": photons, "read_sd": read_sd, "bits": bits, "placement": placement,
              "n_particles": n_p, "n_dust": len(specks), "seed": seed}
    return TruthField(image=image, truth=truth, params=params)


# ----------------------------------------------------------------------------- matching


def match_truth(truth: dict, y_px, x_px, d_px, *, edge=None, resolved=None, tol: float = 0.35) -> Match:
    """Match detections to the truth one to one, nearest centres first.

    Parameters
    ----------
    truth : dict
        :attr:`TruthField.truth`.
    y_px, x_px, d_px : (K,) array_like
        Detected centres (pixel-centre convention) and diameters [px].
    edge : (K,) array_like of bool, optional
        Detections the detector flags as cut by the border (ignored: neither true nor false).
    resolved : (K,) array_like of bool, optional
        Detections the detector counts in its PSD. A detection of dust that is not resolved
        is ignored (the detector saw it and left it out); a resolved one is a false particle.
    tol : float
        A detection matches a truth object when their centres lie within ``tol`` x the true
        diameter (at least 1.5 px).

    Returns
    -------
    Match
        Recall over the interior particles (``~edge & ~is_dust``), precision over the counted
        detections, relative diameter errors of the matched interior particles.

    Notes
    -----
    Detections matched to an edge particle of the truth are ignored. Any other detection
    without a match is a false particle (noise specks, fragments, background cells), as is
    a resolved detection of dust.
    """
    y = np.asarray(y_px, np.float64)
    x = np.asarray(x_px, np.float64)
    d = np.asarray(d_px, np.float64)
    k = y.size
    det_edge = np.zeros(k, bool) if edge is None else np.asarray(edge, bool)
    det_res = np.ones(k, bool) if resolved is None else np.asarray(resolved, bool)
    ty, tx, td = truth["y_px"], truth["x_px"], truth["d_px"]
    t_dust, t_edge = truth["is_dust"], truth["edge"]
    n_t = ty.size
    t_of_det = np.full(k, -1)
    if k and n_t:
        reach = np.maximum(tol * td, 1.5)
        tt = cKDTree(np.c_[ty, tx])
        cand = tt.query_ball_point(np.c_[y, x], r=float(reach.max()))
        pairs = []
        for j, lst in enumerate(cand):
            for i in lst:
                dist = math.hypot(ty[i] - y[j], tx[i] - x[j])
                if dist <= reach[i]:
                    pairs.append((dist, i, j))
        pairs.sort()
        used_t = np.zeros(n_t, bool)
        for dist, i, j in pairs:
            if not used_t[i] and t_of_det[j] < 0:
                used_t[i] = True
                t_of_det[j] = i
    interior = ~t_dust & ~t_edge
    matched = t_of_det >= 0
    mt = np.where(matched, t_of_det, 0)
    ignore = det_edge.copy()
    ignore |= matched & t_edge[mt]  # detections of edge truth
    ignore |= matched & t_dust[mt] & ~det_res  # dust seen and left out of the PSD
    counted = ~ignore
    tp = counted & matched & interior[mt]
    fp = counted & ~tp
    det_idx = np.flatnonzero(tp)
    tru_idx = t_of_det[det_idx]
    rel = d[det_idx] / td[tru_idx] - 1.0
    found = np.zeros(n_t, bool)
    found[tru_idx] = True
    missed = np.flatnonzero(interior & ~found)
    return Match(truth_index=tru_idx, det_index=det_idx, rel_err=rel, n_true=int(interior.sum()),
                 n_counted=int(counted.sum()), false_index=np.flatnonzero(fp), missed_index=missed,
                 dust_counted=int(np.sum(fp & matched & t_dust[mt])))


#: the look of benchmarks/bench_segmentation.py's crowded fields (bright, highlighted, textured
#: particles with a dark halo, a gradient and vignetting, 8 bits, dust)
CROWDED_LOOK = dict(polarity="bright", halo="dark", highlight=0.6, texture=0.12, gradient=0.3, vignetting=0.25,
                    photons=2000.0, read_sd=0.01, bits=8, dust=0.02)


def crowded_field(seed: int, touching: float, size: int = 4096, placement: str = "random") -> TruthField:
    """One crowded field of the speed benchmark: about 5600 particles per 4096^2 (lognormal,
    median 26 px, GSD 1.35, 16-60 px), ``touching`` of them in touching or overlapping pairs
    (overlap 0-15 % of the smaller diameter), PSF 2.6 px, :data:`CROWDED_LOOK`."""
    rng = np.random.default_rng(seed)
    n = int(round(5600 * (size / 4096.0) ** 2))
    d = lognormal_diameters(rng, n, 26.0, 1.35, min_px=16.0)
    d = np.where(d > 60.0, 60.0 * rng.uniform(0.8, 1.0, d.size), d)
    return render_field((size, size), diameters_px=d, touching=touching, overlap=(0.0, 0.15), gap_px=1.5,
                        placement=placement, psf_sigma_px=2.6, seed=seed, **CROWDED_LOOK)


def dense_islands(seed: int, d_px: float = 20.0, cv: float = 0.03, size: int = 1536, n_islands: int = 40,
                  fill: float = 0.9, sigma_px: float = 1.5, gradient: float = 0.3):
    """Dense monolayer islands of nearly equal spheres, hexagonally packed (a latex-like TEM field).

    Spheres of ``d_px`` (lognormal, ``cv``) in islands of 2-7 diameters' radius placed at
    random, each lattice site filled with probability ``fill``; spheres of islands that meet
    do not overlap (the first is kept). 4 x 4 area sampling, thickness shading
    (transmission: darker at the centre), Gaussian PSF ``sigma_px``, an illumination
    gradient and vignetting, shot and read noise, 8 bits.

    Returns (image (size, size) uint8, centres (k, 2) [px], diameters (k,) [px],
    interior (k,) bool: at least one diameter from the frame's edge).
    """
    rng = np.random.default_rng(seed)
    cand = []
    for _ in range(n_islands):
        cy, cx = rng.uniform(0, size, 2)
        R, ang = rng.uniform(2, 7) * d_px, rng.uniform(0, np.pi)
        i, j = np.mgrid[-12:13, -12:13]
        y, x = (i + 0.5 * (j % 2)) * d_px, j * d_px * np.sqrt(3) / 2  # a hexagonal lattice, touching
        inside = (y * y + x * x < R * R) & (rng.uniform(size=y.shape) < fill)
        y, x = y[inside], x[inside]
        cand.append(np.c_[cy + y * np.cos(ang) - x * np.sin(ang), cx + y * np.sin(ang) + x * np.cos(ang)])
    cand = np.concatenate(cand)
    d_all = d_px * np.exp(rng.normal(0, cv, len(cand)))
    tree, keep = cKDTree(cand), np.ones(len(cand), bool)
    for a, b in sorted(tree.query_pairs(1.2 * d_px)):  # overlapping spheres (islands that meet): first kept
        if keep[a] and keep[b] and np.hypot(*(cand[a] - cand[b])) < 0.5 * (d_all[a] + d_all[b]) - 0.3:
            keep[b] = False
    c, d = cand[keep], d_all[keep]
    inb = (c[:, 0] > -d) & (c[:, 0] < size + d) & (c[:, 1] > -d) & (c[:, 1] < size + d)
    c, d = c[inb], d[inb]
    s = 4
    sub = (np.arange(size * s) + 0.5) / s - 0.5
    thick = np.zeros((size, size))
    for (cy, cx), dd in zip(c, d):
        r = dd / 2
        y0, y1 = max(int(cy - r - 2), 0), min(int(cy + r + 3), size)
        x0, x1 = max(int(cx - r - 2), 0), min(int(cx + r + 3), size)
        if y1 <= y0 or x1 <= x0:
            continue
        yy, xx = sub[y0 * s:y1 * s, None] - cy, sub[None, x0 * s:x1 * s] - cx
        t = np.sqrt(np.clip(1 - (yy**2 + xx**2) / r**2, 0, 1))
        a = ((yy**2 + xx**2 <= r * r) * (0.6 + 0.4 * t)).reshape(y1 - y0, s, x1 - x0, s).mean((1, 3))
        thick[y0:y1, x0:x1] = np.maximum(thick[y0:y1, x0:x1], a)
    yy, xx = np.mgrid[:size, :size] / size
    illum = 1.0 + gradient * (xx - 0.5) + 0.15 * ((yy - 0.5) ** 2 + (xx - 0.5) ** 2)
    img = illum * (0.85 - 0.5 * ndimage.gaussian_filter(thick, sigma_px))
    img = rng.poisson(img * 800) / 800 + rng.normal(0, 0.01, img.shape)
    img = np.clip(img / img.max() * 255, 0, 255).astype(np.uint8)
    interior = (c[:, 0] > d) & (c[:, 0] < size - d) & (c[:, 1] > d) & (c[:, 1] < size - d)
    return img, c, d, interior


def islands_truth(centres, diameters, interior) -> dict:
    """The truth dict of :func:`match_truth` for a scene of :func:`dense_islands`."""
    n = len(diameters)
    return {"y_px": np.asarray(centres)[:, 0], "x_px": np.asarray(centres)[:, 1], "d_px": np.asarray(diameters),
            "is_dust": np.zeros(n, bool), "edge": ~np.asarray(interior), "partner": np.full(n, -1),
            "overlap_px": np.zeros(n)}
