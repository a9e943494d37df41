"""Edge-profile diameter: the radius at which each particle's own radial grey profile steps.

The grey-level integral (:func:`katimage.segment.measure_kernel.subpixel_area`) counts
every grey value around a particle that differs from its background: a halo, limb
shading and the tails of a wide PSF enter the area. This module locates the edge instead.

Model
-----
Around its centre (the label's centroid), a particle's radial profile ``I(r)`` (the
mean grey of its own pixels, background pixels nearest to it included, in bins of
``bin_px`` of the distance ``r``) is fitted in the window ``|r - r0| <= half_px`` by

    ``I(r) = b + a [(1 + lambda + mu) P - lambda D - mu Q + eta H(r - R; w, sigma)]``

(``P``, ``D``, ``Q`` at ``(r; R, sigma)``)

- ``P``: a uniform disc of radius ``R`` blurred by a Gaussian of sd ``sigma`` (exactly:
  ``P = F(R^2 / sigma^2; 2, r^2 / sigma^2)``, the cdf of a non-central chi-square, so the
  curvature of a small blurred disc is in the model, not a bias to correct);
- ``D``: the sphere's projected thickness ``sqrt(1 - r^2 / R^2)`` on the disc, blurred the
  same way (limb shading: the contrast is ``a`` at the centre and ``a (1 + lambda)`` at the
  rim, following the thickness in between; transmission contrast goes with the thickness,
  an SEM's edge brightening and a reflection's limb darkening are rims brighter or darker
  than the centre);
- ``Q``: the paraboloid ``1 - r^2 / R^2`` (the thickness squared), blurred: with ``mu >= 0``
  the contrast on the disc, ``1 + lambda (1 - z) + mu (1 - z^2)`` times the centre's, is
  concave in the thickness ``z``, as an absorbing sphere's ``1 - exp(-k z)`` (Beer-Lambert);
- ``H``: an exponential ring ``exp(-(s - R) / w)`` just outside the edge (``s > R``),
  blurred by the same Gaussian (closed form for a straight edge, plus the ring's
  curvature to first order, ``+ sigma^2 / (2 r) dH/dr``: within 0.5 % of the exact
  2-D blur at ``R = 5 sigma``, where the straight edge alone is 5-25 % off): a halo
  (``w >= sigma / 2``: a narrower ring, once blurred, is an edge shift);
- ``a``, ``b``: the particle's own contrast and background (linear, solved exactly for
  each trial ``R``), so gradients and neighbours' levels never enter; ``R``: a 7-point
  grid search over ``r0 +- span``, then Gauss-Newton steps (:func:`_fit_block`).

``P``, ``D`` and ``Q`` are tabulated once per process in ``(R / sigma, (r - R) / sigma)``
(:func:`_disc_tables`, or read from the disk cache of :mod:`katimage._cache`);
:func:`fit_radii` folds the whole model of the image's optics, halo included, into one
table of bilinear cell coefficients (one gather per bin).

The optics (``sigma``, ``eta``, ``w``, ``lambda``, ``mu``) are shared by the whole image. They are
estimated from the image itself, on up to ``OPTICS_SAMPLE`` = 80 median-sized particles
whose profile is whole (no neighbour, frame or two-label zone takes pixels out of it; the
caller picks them), on the sum of their fits' residuals, each divided by its profile's own
spread about its mean (a fixed, model-independent weight), by bounded Levenberg-Marquardt
steps (:func:`_levenberg_marquardt`) from the edge-gradient blur estimate: the cost is a sum
of squares whose residuals are smooth in the optics (the sample's radii take a fixed
``_OPTICS_STEPS`` = 3 Gauss-Newton steps from one warm start per trial), so a step costs one
evaluation per parameter plus one. On a crowded 4096^2 field (80 particles, blur + halo +
limb) that is 89 evaluations of the sample's fits where Nelder-Mead took 295 (and stopped
at its budget of 150 in the four-parameter fit, short of its minimum): 2.65 -> 0.79 s of CPU,
three of its four fits at a lower cost, the halo fit 6e-5 above Nelder-Mead's. The test
scenes' figures moved within their noise (10 px/d 1.18 / 5.19 -> 1.19 / 5.23 %,
20 px/d 1.89 / 8.78 -> 1.81 / 8.56 %; seed sets
+7000 and +9000: 1.32, 1.36 -> 1.33, 1.38 % and 1.03, 0.76 -> 0.95, 0.76 %). A sample of
240 instead of 80 moved the 10 px/d fields by -0.3 to +0.6 % with no consistent sign (1.05,
1.43, 1.59 %) and was not kept. The blur is always fitted; the halo (2 parameters) and the
limb (1) are added by forward selection, each only when an F test against the current
model says the profiles call for it (``TERM_ALPHA`` = 1 %, the chi-square limit of
``F(k, dof)``, dof = bins - 3 per profile - 1 - the terms': thousands; a nominal level, the
residuals being weighted by each profile's spread, not by the noise); a halo fitted at a bound
of its amplitude is not taken and the selection goes on without it: ``HALO_MAX`` = 1 of the
contrast for a ring of the opposite sign (a dark halo around bright particles, a bright Fresnel
fringe around dark ones), ``HALO_SAME_MAX`` = 0.6 for a ring of the particle's own sign (beyond,
it stands for a highlight or a bright rim, not a halo). The limb is a candidate only where the
sample's ``R / sigma`` is at least ``RHO_LIMB`` = 3, the curvature ``mu`` (1 parameter)
only once the limb is in the model, within ``[0, -lambda / 2]`` (the contrast then rises
with the thickness over the whole disc), and a curvature fitted above ``CURV_SHARE_MAX`` = 0.7
of that bound is not taken (the profile is then flat at the centre and falls at the rim: the
profiles ask for a bulge inside the particle, not a thickness profile). Nothing is told: not the PSF, the
polarity, the halo, the limb, nor the sizes.

Why the curvature, and why concave only (measured on ``tests/_lit_spheres.py``, absorbing
spheres of optical depth 0.4-0.8 with a small rim step, Gaussian PSF; median error,
without -> with the term): 20 px/d at a PSF of 0.05 d -1.19 -> 0.00 %, 40 px/d at 0.05 d
-0.29 -> +0.05 %, at 0.025 d -0.49 -> -0.08 %, 80 px/d at 0.02 d -0.32 -> -0.07 %
(``mu`` 0.17-0.24; the limb -0.93 to -1). At 10-20 px/d and 0.1 d (``R / sigma`` 5) it
is not selected (-1.2 and -2.4 % remain). Allowed both signs, it fitted a convex bump
(a limb of +0.5-0.6 with ``mu`` under 0) on Phong-lit spheres with a specular spot: +4.0
-> -8.8 % at 10 px/d. Allowed up to 1, it fitted the off-centre highlights of the demo's
particles as a ring-shaped bulge (limb -1, ``mu`` 0.95-1.0) and moved the demo's d_C by
+1.1 %: the bound ``-lambda / 2`` and the rule above leave the demo's optics as they were.
Taken up to the bound itself, it fitted the highlights of bright particles in one field of the
speed benchmark (``benchmarks/bench_segmentation.py``, random 15 %, field 0: limb -0.20 -> -0.92,
``mu`` 0.42, 0.91 of its bound, F-test p 0.009) and moved the median |ECD error| from 0.60 to
1.85 %; on the absorbing spheres ``mu`` is 0.34-0.44 of its bound, hence ``CURV_SHARE_MAX``.
Phong-lit spheres, flat discs and issue 13's test fields are unchanged (``mu`` 0).

Why the tests and the limit (measured, ``tests/_truth_fields.py`` scenes, 768^2, 15 %
coverage, 35 % touching, seed 3, 10 px/d): without them, noise alone gave a narrow halo
(amplitude -0.04 at the width bound) that moved every edge of a flat bright field by
+0.5 %; with them flat fields get neither term (bias 0.00 / -0.01 %). Under a PSF of
0.25 d (``R / sigma`` 2) the limb traded against the blur and the neighbours' light: on
flat discs it ran to its bound (-1) and the ECD came out +17 %; the F test did not stop it
(the neighbours' light in the profiles is a real misfit it takes up). At ``R / sigma`` 2.5
a limb of +0.35 was fitted as 0.17-0.23 and failed the test; at 3.3 it is found within
0.02 and the ECD is within 0.2 %. Rims of 35 % more or 30 % less contrast than the centre
(PSF 0.1-0.15 d): ECD bias -0.15 to +0.19 % (the flat-disc model: 3-4 %).

Why that weight (measured): dividing each residual by the *fitted* contrast squared, as
before, rewards a degenerate fit. Shrink ``R`` towards 0 and widen ``sigma``: the blurred
disc becomes a faint Gaussian, its contrast ``a`` grows without bound and ``e / a^2`` falls
to 0 although the residual ``e`` grows. On issue 13's fields with a wide PSF the optics fit
slid there (10 px/d: sigma 5.0 px for a true 2.0, 6.6 for 2.5; 20 px/d: 9.4 for 5.0; it
stopped at its bound, 3 x the first guess), every particle then had ``R / sigma`` under
the limit and fell back to the grey-level integral (+8 %). With the profile's own spread
as the weight and the whole-profile sample (5-16 particles there before: the old rule,
no neighbour within the kernel's reach, kept 0-6 % of the particles at 15-35 % coverage),
the same fields give sigma 2.02, 2.64 and 5.03 px.

Where the model cannot hold, ``ok`` is False: the fit found no minimum inside the search
range, its contrast has the sign opposite to most particles', ``R / sigma < rho_min``
(``RHO_MIN`` = 1.5: a blob blurred over its whole width, its width mostly the blur's), or
the image's fitted blur is below the pixel box's (``SIGMA_MIN_PX``: a binary or
hard-thresholded rendering, or an SEM's point-sampled, edge-enhanced scan, not a camera's
area-integrating pixels; on the ISO TR 19672 binary disks the fit is 0.14 px low at 5 px
and 0.04 px at 30-90 px, where the pixel count is within 0.05 px). The caller keeps another
diameter there and says so (the measure stage: the mid-level count). Why 1.5 (measured,
with the optics fitted as above): a blurred disc's profile
still gives ``R`` once the blur is known -- flat discs of 9-11 px under a PSF of 3 px
(``R / sigma`` about 1.7) come out 0.2 % off (median; ``tests/test_measure_kernel.py``)
-- and on issue 13's fields (two seed sets, eight 1024^2 fields each) the edge fit beats
the grey-level integral in every bin of ``R / sigma`` (median |error|): 1.5-2: 1.7 %
against 11 %; 2-2.5: 2.3 % against 8.4 %; 2.5-3: 2.9 % against 7.1 %; 3-4: 2.0 % against
4.9 %; above 4: 0.7-0.8 % against 1.4-1.8 %. Under 1.5 (73 particles) the edge fit's p95
is 31 % (median 3.7 %, integral 7.8 %): flagged.

What it does not model (measured; the remaining error):

- a limb at ``R / sigma`` under 3: about 10 x ``lambda`` % (``lambda`` +0.34 at a PSF of
  0.2 d, 20 px/d: +4.1 %);
- a halo narrower than half the blur: an edge shift of about ``eta w`` (only the
  profile's third and fourth moments tell it from one), +0.3 to +3.5 % per field at a PSF
  of 0.2-0.25 d (true ``eta`` 0.2, ``w`` 0.3 ``sigma``, fitted at the width bound);
- the off-centre highlight: its angular mean is a bump inside the particle that the limb
  term partly takes up (bright particles: ``lambda`` about -0.2, dark ones +0.26 with no
  limb drawn), so ``R`` is +0.7 % (bright) and -0.9 % (dark) on highlight-only fields at
  10 px/d (the flat model: +1.2 %), and -0.8 to -1.3 % on the dark fields with a highlight,
  a bright halo and a small limb of issue 13's scenes;
- lit spheres (``tests/_lit_spheres.py``: diffuse light from one side and a sharp specular
  spot): +2.4 to +5.4 % at 10-20 px/d and a PSF of 0.05-0.1 d, the limb at or near -1
  (the ``shading`` verdict of :mod:`katimage.segment.checks` where it is pinned);
- a ring that an exponential ring of amplitude ``HALO_MAX`` cannot follow: a flat bright fringe
  1.5 px wide outside dense absorbing spheres (``tests/_lit_spheres.py``, ``fringe`` 0.15: about
  -0.3 x the contrast; TEM at defocus) is fitted as a halo of -0.7 to -1 at 20-30 px/d (x50
  +1.0 and -0.3 %), but at 16 px/d (PSF 0.8 px) it would need more than -1: the halo is refused,
  x50 is -2.8 %, and the refused model's share of the misfit (``EdgeOptics.misfit`` 0.86) makes
  the image warn (``shading``).

Why the opposite-sign halo may reach the contrast (was 0.6 for both signs, measured): the fringe
fields above were -2.6 and -2.9 % (x50, 20 and 30 px/d) with no verdict, and the demo's dark
halos (``sample_images/kat``, -0.52 to -0.63) were taken on 5 of its 8 fields and refused on 3.
An experiment's fields then had two optics models: per particle against the demo's truth the
median |error| was 0.81 % (bias +0.04 %); with every halo taken 0.37 % (bias +0.35 %, p95 1.72
-> 1.67 %), and the demo's d_C moved from 46.22 to 46.46 um (truth 46.07; its 90 % interval is
+-12 %). Issue 13's fields, the lit spheres and the speed benchmark's fields are unchanged. A
ring of the particle's own sign is kept at 0.6: on the AMPIS image Sc3Tile_010-001 (SEM edge
brightening) a bound of 1 took a halo of +0.84 with the blur at 0.3 px and turned the image to
step edges (the diameters moved by +-10 % at p5/p95).

Tried and not kept (this module's history): a per-particle interior shape term (``(r/R)^2``,
``1 - r^2/R^2``, ``1 - sqrt(1 - r^2/R^2)``), which trades against ``R`` once ``R / sigma`` is
under about 3 (p95 13-50 %); a per-particle interior bump ``(1 - r^2/R^2)^2`` (zero with zero
slope at the rim) chosen by the F test: it removed the highlight's bias (+0.08 / -0.08 %)
but took up the limb (limb +0.35 fitted as 0-0.12: +0.6 to +1.0 %) and widened the flat
fields' spread (median 0.24 -> 0.39 %); an image-wide highlight term (the angular mean of an
off-centre blurred Gaussian spot): as significant as the limb on highlight fields, and the
limb, added first, left it insignificant; each profile bin's grey as the median of its 8
angular sectors (to reject a highlight or a neighbour's light): at 10 px/d the blurred
highlight spans most sectors, the highlight's error grew (0.83 -> 1.13 %); the limb told
from the largest particles (R / sigma >= 3, profiles 70 % whole) where the median-sized
ones are too blurred: right at 20 px/d (+0.34 fitted as +0.33, +4.1 -> +1.6 %), wrong at
10 px/d, where those are the large partners of touching pairs (+0.6 -> +5.1 %); the halo
parametrised by its light ``eta w`` instead of ``eta``; a narrower halo bound (``w >= 0.2-0.3
sigma``), which fixed some fields and moved others further; leaving the profile's centre
out of the fits (deeper than 2 sigma inside the search range), which halved the highlight's
error but raised the limb's and the all-effects scene's at 20 px/d (1.14 -> 2.12 %); the
optics fitted on robust profiles of the sample (each bin's median grey, or its mean without
the brightest quarter, to reject a specular spot; the radii still on the means): on issue
13's fields the median moved 1.19 -> 1.02 % (10 px/d) and 1.73 -> 1.50 % (20 px/d) with the
median but the p95 rose 4.94 -> 6.64 and 6.07 -> 6.59 %, and on the lit spheres of
``tests/_lit_spheres.py`` one field improved (+2.4 -> -0.3 %) and another got worse (+3.0 ->
+5.3 %); the trimmed mean was worse on both.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from katimage._threads import n_threads

__all__ = ["EdgeOptics", "HALO_MAX", "HALO_SAME_MAX", "LIMB_MAX", "LIMB_MIN", "OPTICS_SAMPLE", "RHO_LIMB", "RHO_MIN", "SIGMA_MIN_PX", "TERM_ALPHA", "fit_optics",
           "fit_radii", "profile_window"]

#: least R / sigma at which the edge of a blurred disc is located (module notes)
RHO_MIN = 1.5
#: least image blur [px] of the model: an area-integrating pixel alone has sd sqrt(1/12) = 0.29 px
#: (fitted 0.32-0.36 px on pixel-box renderings without a PSF); a sharper profile is a hard
#: rendering (binary: 0.23-0.25 px on the ISO TR 19672 disks) or point-sampled and edge-enhanced
#: (an SEM: 0.04-0.15 px on the AMPIS images), whose edge is a step the model does not describe
SIGMA_MIN_PX = 0.3
_LOG_RHO = np.linspace(np.log(0.3), np.log(1000.0), 188)
# v = (r - R) / sigma: the window (profile_window of the first blur guess sigma0) reaches
# (span + half) / sigma <= 5 / sigma0 + 14.4 for a fitted sigma >= sigma0 / 2 (fit_optics)
_V = np.linspace(-24.0, 24.0, 769)
_GL_POINTS, _GL_REACH = 40, 8.5  # quadrature of the tables (_disc_tables)
_CHUNK = 1024  # particles per fitting block (bounds the (n, K, bins) temporaries; the unit of the threads)
OPTICS_SAMPLE = 80  # particles the optics are fitted on (the median-sized isolated ones)
_OPTICS_STEPS = 3  # Gauss-Newton steps of the sample's radii per trial optics (fit_optics)
_LM_ITER = 30  # most Levenberg-Marquardt steps of one optics fit
#: largest halo amplitude (share of the contrast) of a ring of the opposite sign (a dark halo around bright
#: particles, a bright fringe around dark ones), and of the particle's own sign (fit_optics: a halo at the bound is refused)
HALO_MAX, HALO_SAME_MAX = 1.0, 0.6
#: significance level of the optics' halo and limb terms (fit_optics: a term the profiles do not call for is left out)
TERM_ALPHA = 0.01
#: least R / sigma of the optics sample for a limb term (fit_optics)
RHO_LIMB = 3.0
#: range of the limb shading fitted (rim contrast / centre contrast - 1): down to a rim without
#: contrast (a pure dome of thickness contrast; below, a bump inside the particle such as a
#: specular spot is taken for shading: on Phong-lit spheres a bound of -2 gave -1.4 and d +15 %,
#: where -1 gives +4 %), up to a rim 4 x the centre's contrast (an SEM's edge brightening: two
#: AMPIS images fit +1.16 and +1.69, their diameters within 0.14 % of a bound of +1)
LIMB_MIN, LIMB_MAX = -1.0, 3.0
#: largest curvature (EdgeOptics.curv_amp) fitted
CURV_MAX = 1.0
#: largest share of its bound ``-limb / 2`` at which a fitted curvature is taken (fit_optics; beyond,
#: the profile is flat at the centre and falls at the rim: a highlight's bulge, not a thickness profile)
CURV_SHARE_MAX = 0.7


def _curv_bound(limb_amp: float) -> float:
    """Largest ``curv_amp`` that keeps the shading's contrast rising with the thickness ``z``
    over the whole disc (``-limb - 2 curv z >= 0`` up to ``z = 1``), at most ``CURV_MAX``."""
    return float(min(CURV_MAX, max(0.0, -0.5 * limb_amp)))


@dataclass(frozen=True)
class EdgeOptics:
    """The image-wide part of the edge model.

    Attributes
    ----------
    sigma_px : float
        Gaussian blur sd [px] (PSF and pixel box).
    halo_amp : float
        Halo amplitude as a share of the particle's contrast (0: none).
    halo_w_px : float
        Halo decay length [px].
    limb_amp : float
        Limb shading: the contrast at the rim is ``1 + limb_amp`` times the contrast at the
        centre, in between it follows the sphere's projected thickness (0: a flat disc).
    curv_amp : float
        Curvature of the shading in the thickness ``z``: the contrast on the disc is
        ``1 + limb_amp (1 - z) + curv_amp (1 - z^2)`` times the centre's (an absorbing
        sphere's ``1 - exp(-k z)`` is concave in ``z``).
    misfit : float
        What the fit left out, not a part of the model: the share of the selected model's cost
        that a model refused at a bound (:func:`fit_optics`: a halo at a bound of its amplitude, a bulging
        curvature) would have removed (0: none). A large share says that the profiles hold a
        ring or a shading the model cannot follow.
    """

    sigma_px: float
    halo_amp: float = 0.0
    halo_w_px: float = 1.0
    limb_amp: float = 0.0
    curv_amp: float = 0.0
    misfit: float = field(default=0.0, compare=False)  # a diagnostic: equal optics share their tables


def profile_window(sigma_px: float) -> tuple[float, float, float]:
    """(search span, half window, bin width) [px] for an image blur ``sigma_px`` (NaN: 1 px)."""
    s = float(sigma_px) if np.isfinite(sigma_px) and sigma_px > 0 else 1.0
    span = 1.0 + 0.6 * s
    return span, span + 6.0 * s + 0.5, 0.25


@lru_cache(maxsize=1)
def _disc_tables() -> tuple[np.ndarray, ...]:
    """:func:`_compute_disc_tables`, once per process, from the disk cache when it holds them
    (:mod:`katimage._cache`: about 1 s of CPU a process saved, the same bytes)."""
    from katimage._cache import cached_arrays

    grid = (_LOG_RHO, _V, np.array([_GL_POINTS, _GL_REACH], np.float64))
    return tuple(_frozen(a) for a in cached_arrays("edge_disc_tables", _compute_disc_tables, grid))


def _compute_disc_tables() -> tuple[np.ndarray, ...]:
    """Unit-sigma blurred shapes of radius ``rho`` at distance ``|rho + v|``, and sigma times
    their derivative with respect to the radius at fixed distance: ``(P, dP, D, dD, Q, dQ)``.

    ``P(rho, t) = int_0^rho s exp(-(s - t)^2 / 2) I0e(s t) ds``, the uniform disc (the
    non-central chi-square cdf ``F(rho^2; 2, t^2)``); ``D`` the same integral weighted by
    the sphere's projected thickness ``z = sqrt(1 - s^2 / rho^2)`` (a dome, 1 at the centre,
    0 at the rim), by the substitution ``s = rho (1 - u^2)`` that takes the square root out
    of the integrand; ``Q`` weighted by the paraboloid ``z^2 = 1 - s^2 / rho^2`` (deep inside,
    ``1 - (t^2 + 2) / rho^2``, to 4e-15). ``_GL_POINTS``-point Gauss-Legendre over
    ``|s - t| <= _GL_REACH`` (the rest weighs below 1e-15; 1e-10 of the 64-point rule), all
    entries at once.
    """
    from scipy.special import i0e

    rho = np.broadcast_to(np.exp(_LOG_RHO)[:, None], (_LOG_RHO.size, _V.size))
    t = np.abs(rho + _V[None, :])
    x, wq = np.polynomial.legendre.leggauss(_GL_POINTS)
    lo = np.maximum(t - _GL_REACH, 0.0)
    hi = np.minimum(t + _GL_REACH, rho)
    # the disc: 1 or 0 (to 1e-16) farther than the reach from its rim, the integral near it
    P = (t < rho).astype(np.float64)
    m = np.abs(t - rho) <= _GL_REACH
    half = 0.5 * np.maximum(hi[m] - lo[m], 0.0)
    sq = (lo[m] + half)[:, None] + half[:, None] * x
    tm = t[m][:, None]
    P[m] = (wq * sq * np.exp(-0.5 * (sq - tm) ** 2) * i0e(sq * tm)).sum(-1) * half
    # the dome, where it reaches: u = sqrt(1 - s / rho) from u(hi) to u(lo); ds = -2 rho u du,
    # z = u sqrt(2 - u^2)
    D = np.zeros_like(P)
    m = t - rho <= _GL_REACH
    rm, tm = rho[m][:, None], t[m][:, None]
    u_lo = np.sqrt(np.clip(1.0 - hi[m][:, None] / rm, 0.0, 1.0))
    u_hi = np.sqrt(np.clip(1.0 - lo[m][:, None] / rm, 0.0, 1.0))
    hu = 0.5 * np.maximum(u_hi - u_lo, 0.0)
    uq = (u_lo + hu) + hu * x
    su = rm * (1.0 - uq * uq)
    f = su * uq * np.sqrt(2.0 - uq * uq) * np.exp(-0.5 * (su - tm) ** 2) * i0e(su * tm)
    D[m] = (wq * f * 2.0 * rm * uq).sum(-1) * hu[:, 0]
    # the paraboloid z^2 = 1 - s^2 / rho^2 (polynomial: the plain rule on [lo, hi])
    Q = np.zeros_like(P)
    m = t - rho <= _GL_REACH
    half = 0.5 * np.maximum(hi[m] - lo[m], 0.0)
    sq = (lo[m] + half)[:, None] + half[:, None] * x
    tm, rm = t[m][:, None], rho[m][:, None]
    Q[m] = (wq * sq * (1.0 - (sq / rm) ** 2) * np.exp(-0.5 * (sq - tm) ** 2) * i0e(sq * tm)).sum(-1) * half
    rho = rho[:, :1]
    dP, dD, dQ = (np.gradient(T, _LOG_RHO, axis=0) / rho - np.gradient(T, _V, axis=1) for T in (P, D, Q))
    return P, dP, D, dD, Q, dQ


def _coeffs(X: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Bilinear coefficients of the cells of a (rho, v) grid, written into ``out`` (4, rho, v):
    ``f = c0 + c1 wv + c2 wr + c3 wr wv`` inside a cell (the last row and column, never
    indexed, are 0)."""
    a, b, c, d = X[:-1, :-1], X[:-1, 1:], X[1:, :-1], X[1:, 1:]
    out[:, -1], out[:, :, -1] = 0.0, 0.0
    out[0, :-1, :-1] = a
    np.subtract(b, a, out=out[1, :-1, :-1])
    np.subtract(c, a, out=out[2, :-1, :-1])
    out[3, :-1, :-1] = a - b - c + d
    return out


def _table(X: np.ndarray, dX: np.ndarray) -> np.ndarray:
    """The (8, rho x v) cell table of a shape ``X`` (rows 0-3) and its radius derivative
    ``dX`` (rows 4-7), one row per coefficient (:func:`_coeffs`): a look-up gathers each
    from one contiguous row (:func:`_lookup`), and the shape's rows alone are a view."""
    tab = np.empty((8,) + X.shape)
    _coeffs(X, tab[:4])
    _coeffs(np.broadcast_to(dX, X.shape), tab[4:])
    return tab.reshape(8, -1)


@lru_cache(maxsize=1)
def _base_cells() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell tables (:func:`_table`) of the disc ``(P, dP)``, the dome ``(D, dD)`` and the
    paraboloid ``(Q, dQ)`` (:func:`_disc_tables`)."""
    P, dP, D, dD, Q, dQ = _disc_tables()
    return tuple(_frozen(_table(X, dX)) for X, dX in ((P, dP), (D, dD), (Q, dQ)))


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a``, read-only (a cached table shared by every call and thread)."""
    a.flags.writeable = False
    return a


def _limb_mix(disc, dome, para, limb_amp: float, curv_amp: float = 0.0):
    """The shaded shape ``(1 + limb_amp + curv_amp) disc - limb_amp dome - curv_amp para``: on
    the disc ``1 + limb_amp (1 - z) + curv_amp (1 - z^2)`` (centre 1, rim ``1 + limb_amp +
    curv_amp``)."""
    if limb_amp == 0.0 and curv_amp == 0.0:
        return disc
    out = (1.0 + limb_amp + curv_amp) * disc
    out -= limb_amp * dome  # in place: on the cell tables, one table less at a time
    if curv_amp != 0.0:
        out -= curv_amp * para
    return out


def _halo(rho: np.ndarray, v: np.ndarray, o: EdgeOptics) -> tuple[np.ndarray, np.ndarray]:
    """The halo term and sigma times its radius derivative at ``v = (r - R) / sigma`` for
    ``rho = R / sigma`` (broadcast).

    ``H``: the exponential ring ``exp(-(s - R) / w)`` (``s > R``) blurred across a straight
    edge, ``exp(k^2 / 2 - k v) Phi(v - k)`` with ``k = sigma / w``; the ring's perimeter grows
    with ``r``: to first order the blurred ring is ``H + (sigma^2 / 2 r) dH/dr`` (``r`` kept
    at least ``R / 2 + 1/2`` px).
    """
    from scipy.special import erfcx, ndtr

    s = o.sigma_px
    k = s / o.halo_w_px
    phi = np.exp(-0.5 * v * v)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):  # each branch where it is finite
        H = np.where(v < k, 0.5 * erfcx((k - v) / np.sqrt(2.0)) * phi,  # exp(k^2/2 - k v) Phi(v - k)
                     np.exp(0.5 * k * k - k * v) * ndtr(v - k))
    dH = k * H - phi / np.sqrt(2.0 * np.pi)  # sigma dH/dR (straight edge)
    B = H - 0.5 * dH / np.maximum(rho + v, 0.5 * rho + 0.5 / s)
    return o.halo_amp * B, o.halo_amp * dH


@lru_cache(maxsize=1)
def _disc_dome_cells() -> np.ndarray:
    """The disc's, the dome's and the paraboloid's cells stacked (24, rho x v)."""
    return _frozen(np.concatenate(_base_cells(), 0))


@lru_cache(maxsize=4)
def _shape_cells(o: EdgeOptics) -> np.ndarray:
    """The shape's rows of :func:`_cells` alone (a view: a look-up of the shape without its derivative)."""
    return _cells(o)[:4]


@lru_cache(maxsize=4)
def _cells(o: EdgeOptics) -> np.ndarray:
    """Cell coefficients of the whole model shape ``(1 + limb_amp) P - limb_amp D + halo_amp H``
    (:func:`_halo`) and of its radius derivative (the bilinear form is linear in the table):
    (8, rho x v), as :func:`_base_cells`."""
    c = _limb_mix(*_base_cells(), o.limb_amp, o.curv_amp)
    if o.halo_amp != 0.0:
        h = _table(*_halo(np.exp(_LOG_RHO)[:, None], _V[None, :], o))
        c = np.add(c, h, out=h)
    return _frozen(c)


def _lookup(rho: np.ndarray, v: np.ndarray, tab: np.ndarray) -> list:
    """Bilinear look-up in the cell table ``tab`` (:func:`_base_cells`, :func:`_cells`) at
    ``rho = R / sigma`` (clipped to 0.3-1000) and ``v = (r - R) / sigma`` (clipped to +-24):
    the values of its k functions (a shape, sigma times its radius derivative, ...).

    ``rho`` may be (n, 1) (one radius per row of ``v``): its index is then computed per row.
    """
    fi = (np.clip(np.log(rho), _LOG_RHO[0], _LOG_RHO[-1]) - _LOG_RHO[0]) * (1.0 / (_LOG_RHO[1] - _LOG_RHO[0]))
    i0 = np.minimum(fi.astype(np.int64), _LOG_RHO.size - 2)
    wi = fi - i0
    fv = np.clip((v - _V[0]) * (1.0 / (_V[1] - _V[0])), 0.0, _V.size - 1.000001)
    j0 = fv.astype(np.int64)
    wj = fv - j0
    cell = i0 * _V.size + j0
    wij = wi * wj
    # tab (4 k, cells): k tabulated functions, 4 coefficients each, gathered one row at a time
    # (a gather of whole (cells, 4 k) rows held a (..., 4 k) copy: 9 MB a block of 1024
    # profiles, twice with two threads; these are 1.1 MB each, and fit_radii on the crowded
    # memory test's 5590 profiles took 0.27 s instead of 0.42 s, the same bits)
    return [tab[q].take(cell) + tab[q + 1].take(cell) * wj + tab[q + 2].take(cell) * wi + tab[q + 3].take(cell) * wij
            for q in range(0, tab.shape[0], 4)]


def _basis(r: np.ndarray, R: np.ndarray, o: EdgeOptics, tabulated: bool = False,
           deriv: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Model shape ``B`` and ``dB/dR`` at bin radii ``r`` (n, bins) for radii ``R`` (n,)
    (``deriv=False``: ``dB/dR`` is None, and a tabulated look-up fetches the shape only).

    ``tabulated``: from one table of the whole model (:func:`_cells`, built once per optics:
    for many profiles); else the disc and dome tables and the halo evaluated at the bins (for
    a few profiles under many trial optics). The two agree to the tables' interpolation (2e-4
    of the contrast in the shape; in ``R``, 2e-6 px median and 1.2e-5 px at most on 4096
    profiles with a halo).
    """
    s = o.sigma_px
    rho, v = (R / s)[:, None], (r - R[:, None]) / s
    if tabulated:
        if not deriv:
            return _lookup(rho, v, _shape_cells(o))[0], None
        B, dB = _lookup(rho, v, _cells(o))
        return B, dB / s
    if o.limb_amp != 0.0 or o.curv_amp != 0.0:
        P, dP, D, dD, Q, dQ = _lookup(rho, v, _disc_dome_cells())
        B, dB = _limb_mix(P, D, Q, o.limb_amp, o.curv_amp), _limb_mix(dP, dD, dQ, o.limb_amp, o.curv_amp)
    else:
        B, dB = _lookup(rho, v, _base_cells()[0])
    if o.halo_amp != 0.0:
        Bh, dBh = _halo(rho, v, o)
        B, dB = B + Bh, dB + dBh
    return B, dB / s


def _lsq(w, g, cols):
    """Weighted least squares ``g = sum_i c_i cols[i]`` per row: (sse, c (n, k))."""
    k = len(cols)
    n = g.shape[0]
    A = np.empty((n, k, k))
    y = np.empty((n, k))
    for i in range(k):
        wi = w * cols[i]
        y[:, i] = (wi * g).sum(1)
        for j in range(i, k):
            A[:, i, j] = A[:, j, i] = (wi * cols[j]).sum(1)
    scale = np.sqrt(np.einsum("nii->ni", A))
    scale = np.where(scale > 0, scale, 1.0)
    An = A / scale[:, :, None] / scale[:, None, :]
    good = np.abs(np.linalg.det(An)) > 1e-12
    An[~good] = np.eye(k)
    c = np.linalg.solve(An, (y / scale)[..., None])[..., 0] / scale
    c[~good] = np.nan
    sse = (w * g * g).sum(1) - (c * y).sum(1)
    return sse, c


def _fit_block(w, g, r, r0, o: EdgeOptics, span: float, R_start=None, iters: int = 6, tabulated: bool = False,
               tol_px: float = 1e-4, resid: bool = False):
    """Radius by a coarse grid and Gauss-Newton steps (the linear contrast and background
    solved with it at each step); ``at_edge`` where it leaves ``r0 +- span``.

    The steps stop once every radius moves by less than ``tol_px`` (0: always ``iters``
    steps, which makes the result a smooth function of the optics). ``resid``: the
    (n, bins) residuals ``g - b - a B(R)`` are returned as a sixth item.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (w * g).sum(1) / w.sum(1)
    mean = np.where(np.isfinite(mean), mean, 0.0)
    g = g - mean[:, None]  # residuals as small differences, not of squared grey values
    n = r0.size
    one = np.ones_like(g)
    if R_start is None:
        offs = np.linspace(-span, span, 7)
        best = np.full(n, np.inf)
        R = r0.copy()
        for off in offs:
            Rt = np.maximum(r0 + off, 0.3)
            e, _ = _lsq(w, g, [one, _basis(r, Rt, o, tabulated, deriv=False)[0]])
            e = np.where(np.isfinite(e), e, np.inf)
            take = e < best
            best[take], R[take] = e[take], Rt[take]
    else:
        R = R_start.copy()
    step_max = 0.5 * max(o.sigma_px, 0.5)
    for _ in range(iters):
        B, dB = _basis(r, R, o, tabulated)
        _, c = _lsq(w, g, [one, B, dB])  # g = b + a B + c dB, c = a dR
        with np.errstate(invalid="ignore", divide="ignore"):
            d = np.where(np.isfinite(c[:, 2]) & (c[:, 1] != 0), c[:, 2] / c[:, 1], 0.0)
        d = np.clip(np.nan_to_num(d), -step_max, step_max)
        R = np.maximum(R + d, 0.3)
        if np.max(np.abs(d)) < tol_px:
            break
    B = _basis(r, R, o, tabulated, deriv=False)[0]
    e, c = _lsq(w, g, [one, B])
    at_edge = np.abs(R - r0) > span
    if resid:
        return R, c[:, 1], c[:, 0] + mean, e, at_edge, g - c[:, :1] - c[:, 1:2] * B
    return R, c[:, 1], c[:, 0] + mean, e, at_edge


def fit_radii(n_px: np.ndarray, grey: np.ndarray, r_px: np.ndarray, r0_px: np.ndarray, optics: EdgeOptics,
              span_px: float, rho_min: float = RHO_MIN, threads: int | None = None) -> dict:
    """Edge radius of every particle from its radial profile (module notes).

    Parameters
    ----------
    n_px, grey, r_px : (n, bins) ndarray
        Pixels, mean grey and mean distance from the centre [px] of each profile bin.
    r0_px : (n,) ndarray
        Centre of the radius search [px] (the bins are laid around it).
    optics : EdgeOptics
        The image's blur, halo and limb shading (:func:`fit_optics`).
    span_px : float
        The search covers ``r0 +- span_px``.
    rho_min : float, optional
        Least ``R / sigma`` for ``ok``.
    threads : int, optional
        Threads fitting blocks of profiles in parallel (default :func:`katimage._threads.n_threads`);
        the result does not depend on it.

    Returns
    -------
    dict
        ``radius_px``, ``contrast``, ``bg``, ``rel_resid`` (residual rms / |contrast|),
        ``ok`` (n,) arrays.
    """
    n = r0_px.size
    out = {k: np.full(n, np.nan) for k in ("radius_px", "contrast", "bg", "rel_resid")}
    edge = np.ones(n, bool)
    w = np.asarray(n_px, np.float64)
    threads = n_threads() if threads is None else int(threads)
    # fixed blocks of _CHUNK profiles, whatever the thread count: a block's Gauss-Newton
    # stops when all its profiles have converged, and its sums run over its own bins, so a
    # profile's last bits depend on its block; the blocks, not the threads, fix the result
    blocks = [slice(i0, min(i0 + _CHUNK, n)) for i0 in range(0, n, _CHUNK)]

    def fit(sl):
        used = np.flatnonzero((w[sl] > 0).any(0))  # bins empty in every profile of the block: left out (exact)
        cols = slice(used[0], used[-1] + 1) if used.size else slice(0, 0)
        wb = w[sl, cols]  # the block's grey and radii zeroed where empty: block by block (peak memory)
        return _fit_block(wb, np.where(wb > 0, grey[sl, cols], 0.0), np.where(wb > 0, r_px[sl, cols], 0.0),
                          np.asarray(r0_px[sl], np.float64), optics, span_px, tabulated=True)

    if threads > 1 and len(blocks) > 1:
        from concurrent.futures import ThreadPoolExecutor

        _cells(optics)  # the tables, built once here: each thread missing the cache would build its own
        with ThreadPoolExecutor(max_workers=min(threads, len(blocks))) as pool:
            fits = list(pool.map(fit, blocks))
    else:
        fits = [fit(sl) for sl in blocks]
    for sl, (R, a, b, e, at_edge) in zip(blocks, fits):
        out["radius_px"][sl], out["contrast"][sl], out["bg"][sl] = R, a, b
        with np.errstate(invalid="ignore", divide="ignore"):
            out["rel_resid"][sl] = np.sqrt(np.maximum(e, 0) / np.maximum(w[sl].sum(1), 1)) / np.abs(a)
        edge[sl] = at_edge
    a = out["contrast"]
    fin = np.isfinite(out["radius_px"]) & np.isfinite(a) & (a != 0)
    sign = np.sign(np.median(a[fin])) if fin.any() else 0.0
    out["ok"] = (fin & ~edge & (np.sign(a) == sign) & (out["radius_px"] >= rho_min * optics.sigma_px)
                 & (optics.sigma_px >= SIGMA_MIN_PX))
    return out


def fit_optics(n_px: np.ndarray, grey: np.ndarray, r_px: np.ndarray, r0_px: np.ndarray, sigma0_px: float,
               sample: np.ndarray, span_px: float) -> EdgeOptics:
    """The image's blur, halo and limb shading from the profiles of the particles ``sample``
    (module notes: the blur always, the halo and the limb by forward selection with F tests).

    Parameters
    ----------
    n_px, grey, r_px, r0_px :
        As in :func:`fit_radii` (all particles).
    sigma0_px : float
        First guess of the blur [px] (:func:`katimage.segment.measure_kernel.blur_sigma_px`).
    sample : (k,) int ndarray
        Rows to estimate the optics on (median-sized, isolated particles).
    span_px : float
        Radius search span [px].

    Returns
    -------
    EdgeOptics
        ``sigma_px`` within ``[0.5, 3] x sigma0_px``; ``halo_w_px`` within ``[0.5, 3] x
        sigma_px`` (a narrower ring is, once blurred, an edge shift: fitted, it would move
        every edge); a halo or a limb only where its F test passes at ``TERM_ALPHA`` (a nominal level: the residuals are
        weighted by each profile's own spread, not by the noise), a limb
        only where the sample's ``R / sigma >= RHO_LIMB``, within ``[LIMB_MIN, LIMB_MAX]``; a halo only
        where its fitted amplitude is inside ``[-HALO_MAX, HALO_SAME_MAX]`` of the contrast (at a
        bound, the ring stands for something else, e.g. a highlight, a rim brighter than the
        interior or a fringe the ring cannot follow: that model is not selected, the selection
        goes on without it, and ``misfit`` says what it would have removed). Where the selected
        model's blur is under ``SIGMA_MIN_PX``, :func:`fit_radii` flags every particle (hard or
        point-sampled steps). The blur is tested after the selection: on pixel-box renderings
        with a limb of +0.3 the blur alone came out under 0.3 px, the full model at 0.33-0.34 px.
        Only where the blur alone runs to its lower bound ``0.5 sigma0_px`` under ``SIGMA_MIN_PX``
        is the selection skipped: no term is fitted to step edges (the ISO TR 19672 A.2 10 px
        stack: the blur alone 0.2 px; the 100 frames in 34.5 s instead of 43.2 s, the same
        diameters to the last digit).
    """
    s0 = float(sigma0_px) if np.isfinite(sigma0_px) and sigma0_px > 0 else 1.0
    if not len(sample) or 3.0 * s0 < SIGMA_MIN_PX:  # the fit's bound is under SIGMA_MIN_PX: fit_radii flags them
        return EdgeOptics(s0)
    w = np.asarray(n_px[sample], np.float64)
    used = (w > 0).any(0)  # bins empty in every profile weigh nothing: left out (exact)
    w = w[:, used]
    g = np.where(w > 0, grey[sample][:, used], 0.0)
    r = np.where(w > 0, r_px[sample][:, used], 0.0)
    r0 = np.asarray(r0_px[sample], np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (w * g).sum(1) / w.sum(1)
        sst = (w * (g - mean[:, None]) ** 2).sum(1)  # each profile's own spread: model-independent
        root_w = np.sqrt(w / sst[:, None])  # a flat profile (sst 0) gives inf: its residuals are dropped below
    R_warm = _fit_block(w, g, r, r0, EdgeOptics(s0), span_px)[0]

    def residuals(o: EdgeOptics) -> np.ndarray:
        """Each profile's residuals, weighted by its pixels over its own spread: the cost is
        their sum of squares. The radii take ``_OPTICS_STEPS`` Gauss-Newton steps from
        ``R_warm`` (a fixed number: the residuals are a smooth function of the optics)."""
        res = _fit_block(w, g, r, r0, o, span_px, R_start=R_warm, iters=_OPTICS_STEPS, tol_px=0.0, resid=True)[5]
        with np.errstate(invalid="ignore"):
            res = root_w * res
        return np.where(np.isfinite(res), res, 0.0).ravel()  # a singular or flat profile weighs nothing

    lo, hi = 0.5 * s0, 3.0 * s0
    x_start = {"sigma": np.log(s0), "halo_amp": 0.0, "halo_w": np.log(0.7 * s0), "limb": 0.0, "curv": 0.0}

    def fit(terms: frozenset, start: dict) -> tuple[EdgeOptics, float, dict]:
        """Optics with the terms ``terms`` (Levenberg-Marquardt from ``start``): (optics, cost, parameters)."""
        names = ["sigma"] + [k for k in ("halo_amp", "halo_w") if "halo" in terms] + \
            [k for k in ("limb", "curv") if k in terms]

        def box(x) -> np.ndarray:
            """``x`` within the bounds (log sigma in [lo, hi]; a halo narrower than half the
            blur is an edge shift, not a halo: log w in [log 0.5 sigma, log 3 sigma])."""
            p = dict(zip(names, x))
            p["sigma"] = float(np.clip(p["sigma"], np.log(lo), np.log(hi)))
            if "halo" in terms:
                p["halo_amp"] = float(np.clip(p["halo_amp"], -HALO_MAX, HALO_SAME_MAX))
                p["halo_w"] = float(np.clip(p["halo_w"], p["sigma"] + np.log(0.5), p["sigma"] + np.log(3.0)))
            if "limb" in terms:
                p["limb"] = float(np.clip(p["limb"], LIMB_MIN, LIMB_MAX))
            if "curv" in terms:  # concave and rising with z (module notes): 0 <= curv <= -limb / 2
                p["curv"] = float(np.clip(p["curv"], 0.0, _curv_bound(p["limb"])))
            return np.array([p[k] for k in names])

        def optics(x) -> EdgeOptics:
            p = dict(x_start, **dict(zip(names, x)))
            return EdgeOptics(float(np.exp(p["sigma"])), float(p["halo_amp"]) if "halo" in terms else 0.0,
                              float(np.exp(p["halo_w"])), float(p["limb"]) if "limb" in terms else 0.0,
                              float(p["curv"]) if "curv" in terms else 0.0)

        x, f = _levenberg_marquardt(lambda x: residuals(optics(x)), box(np.array([start[k] for k in names])), box)
        return optics(x), f, dict(start, **dict(zip(names, x)))

    # forward selection: from the blur alone, add the term (halo or limb) whose F test against
    # the current model has the smallest p-value, while that p-value is under TERM_ALPHA
    # (F(k, dof) with dof in the thousands: its chi-square limit, k F ~ chi2(k)); each larger
    # model starts from the current one's optics
    from scipy.special import gammaincc

    n_s = w.shape[0]
    k_of = {"halo": 2, "limb": 1, "curv": 1}
    cur = frozenset()
    fits = {cur: fit(cur, x_start)}
    refused: list[float] = []  # costs of the models refused at a bound
    # the limb is told from the blur only where the sample's particles have an unblurred
    # interior (R / sigma >= RHO_LIMB); below, it trades against the blur and the neighbours' light
    o0 = fits[cur][0]
    if o0.sigma_px <= lo * (1.0 + 1e-6) and o0.sigma_px < SIGMA_MIN_PX:
        return o0  # the blur alone runs to its lower bound, under the pixel box's: step edges (docstring)
    rho = float(np.median(_fit_block(w, g, r, r0, o0, span_px, R_start=R_warm, iters=_OPTICS_STEPS, tol_px=0.0)[0])) \
        / o0.sigma_px
    cand = set(k_of) if rho >= RHO_LIMB else {"halo"}
    while cand:
        dof = max(int((w > 0).sum()) - 3 * n_s - 1 - sum(k_of[t] for t in cur), 1)  # bins - (b, a, R) - sigma - terms
        pv = {}
        # the curvature refines a limb, and only one whose contrast rises with the thickness (limb < 0)
        no_curv = "limb" not in cur or _curv_bound(fits[cur][0].limb_amp) <= 0.0
        for t in sorted(cand - ({"curv"} if no_curv else set())):
            nxt = cur | {t}
            fits[nxt] = fit(nxt, fits[cur][2])
            with np.errstate(invalid="ignore", divide="ignore"):
                chi = (fits[cur][1] - fits[nxt][1]) / (fits[nxt][1] / (dof - k_of[t]))
            pv[t] = float(gammaincc(0.5 * k_of[t], 0.5 * max(chi, 0.0))) if np.isfinite(chi) else 1.0
            o = fits[nxt][0]
            if not -HALO_MAX + 1e-3 < o.halo_amp < HALO_SAME_MAX - 1e-3 or \
                    (t == "curv" and o.curv_amp > CURV_SHARE_MAX * _curv_bound(o.limb_amp)):
                # at the halo's bound (a highlight, a bright rim, a fringe the ring cannot follow), or a bulge
                # rather than a thickness profile: not taken, its cost kept for the misfit
                pv[t] = 1.0
                refused.append(fits[nxt][1])
        t = min(pv, key=pv.get) if pv else None
        if t is None or pv[t] >= TERM_ALPHA:
            break
        cur = cur | {t}
        cand.discard(t)
    final, cost = fits[cur][0], fits[cur][1]
    best = min(refused, default=np.inf)
    return replace(final, misfit=float(max(0.0, (cost - best) / cost))) if best < cost and cost > 0 else final


def _levenberg_marquardt(resid, x0: np.ndarray, box, *, h: float = 1e-4, xtol: float = 1e-3, ftol: float = 1e-7,
                         max_iter: int = _LM_ITER) -> tuple[np.ndarray, float]:
    """Least squares ``min |resid(x)|^2`` by Levenberg-Marquardt steps (Marquardt 1963;
    Nocedal & Wright 2006, ch. 10) within the bounds that ``box`` projects onto.

    The Jacobian is taken by forward differences of step ``h``, pointed away from an upper
    bound; a parameter on its bound that the step would push outward is held there for that
    step (the step is solved for the others). The damping scales the normal matrix's
    diagonal. Stops when an accepted step moves every parameter by less than ``xtol``, or
    lowers the cost by less than ``ftol`` of it, or after ``max_iter`` steps (each costs
    ``len(x) + 1`` evaluations of ``resid``, and one more per rejected trial step).

    Returns
    -------
    x : ndarray
        The best parameters found.
    cost : float
        ``|resid(x)|^2``.
    """
    x = np.asarray(x0, np.float64)
    r = resid(x)
    f = float(r @ r)
    lam = 1e-3
    for _ in range(max_iter):
        J = np.empty((r.size, x.size))
        for k in range(x.size):
            xk = x.copy()
            xk[k] += h
            if box(xk)[k] != xk[k]:  # at the upper bound: step down
                xk[k] -= 2.0 * h
            J[:, k] = (resid(xk) - r) / (xk[k] - x[k])
        A = J.T @ J
        gr = J.T @ r
        while True:
            free = np.ones(x.size, bool)
            for _ in range(2):  # a parameter on its bound that the step pushes outward is held there
                step = np.zeros_like(x)
                Af = A[np.ix_(free, free)]
                try:
                    step[free] = np.linalg.solve(Af + lam * np.diag(np.maximum(np.diag(Af), 1e-12)), -gr[free])
                except np.linalg.LinAlgError:
                    pass
                x_new = box(x + step)
                held = (x_new != x + step) & (x_new == x)
                if not (held & free).any():
                    break
                free &= ~held
            r_new = resid(x_new)
            f_new = float(r_new @ r_new)
            if f_new < f:
                lam = max(lam / 3.0, 1e-9)
                break
            lam *= 4.0
            if lam > 1e8:  # no downhill step: at the minimum to the Jacobian's accuracy
                return x, f
        moved = np.max(np.abs(x_new - x))
        gain = f - f_new
        x, r, f = x_new, r_new, f_new
        if moved < xtol or gain < ftol * f:
            break
    return x, f
