"""Built-in RICM edge methods (plugins of kind ``edge_method``).

- ``first_ring``: the paper's rule -- the contact is delimited by the first Newton
  ring; a0 is the steepest point of the first dark-to-bright (or bright-to-dark) edge
  of the radial profile. Biased where a0 / r1 < 2 (see ``benchmarks/bench_ricm.py``).
- ``threshold_area``: a0 = sqrt(A / pi) of the contact patch thresholded at the
  mid-level between the contact level and the first ring; reports the circularity
  (for irregular contacts). Biased likewise.
- ``jkr_fit`` (default): forward model of the radial profile (JKR gap, Airy or
  two-beam reflectance with finite aperture, free fringe amplitude and phase, PSF blur,
  pixel binning exactly like the data), global grid search then bounded least squares
  (:mod:`katimage.ricm.fit`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.ricm.edge import ContactData, EdgeMethod
from katimage.ricm.fit import PSF_GRID_UM, ForwardModel, fit_profile
from katimage.ricm.optics import FRESNEL, GAPS, first_ring_radius_um, gap_um, n_harmonics
from katimage.ricm.profile import refine_centre

__all__ = ["FirstRing", "ThresholdArea", "JkrFit", "profile_levels"]


def profile_levels(data: ContactData, smooth_um: float):
    """Contact level, first-ring extremum and the edge sign of a radial profile.

    Returns
    -------
    r, p : ndarray
        Profile radii [um] and the smoothed profile.
    c0 : float
        Contact (centre) level.
    i_ext : int or None
        Index of the first extremum of opposite sign to the centre (None: none found).
    sign : float
        +1 when the first ring is brighter than the centre, -1 when darker.
    noise : float
        Pixel noise estimate of the profile (median scatter within bins).
    """
    prof = data.profile
    r, m = prof.r_um, prof.mean
    step = np.median(np.diff(r)) if len(r) > 2 else 1.0
    p = ndimage.gaussian_filter1d(m, max(smooth_um / step, 0.5), mode="nearest")
    noise = float(np.median(prof.std[prof.count > 2])) if np.any(prof.count > 2) else float(np.std(np.diff(m)))
    r_in = 0.25 * (data.r1_um or 2 * data.px_um)
    inner = r <= max(r_in, r[min(1, len(r) - 1)])
    c0 = float(np.average(m[inner], weights=prof.count[inner]))
    dev = p - c0
    big = np.flatnonzero(np.abs(dev) > max(4 * noise / math.sqrt(max(prof.count.mean(), 1)), 0.05 * np.ptp(p)))
    if len(big) == 0:
        return r, p, c0, None, 1.0, noise
    sign = float(np.sign(dev[big[0]]))
    s = sign * dev
    i = big[0]
    while i + 1 < len(s) and s[i + 1] >= s[i]:
        i += 1
    return r, p, c0, int(i), sign, noise


@register
@dataclass(frozen=True)
class FirstRing(EdgeMethod):
    """The paper's rule: a0 at the steepest point of the first edge of the radial profile."""

    kind = "edge_method"
    name = "first_ring"

    smooth_um: float = param(0.1, unit="um", min=0.0, help="Gaussian smoothing of the radial profile")

    def estimate(self, data):
        r, p, c0, i_ext, sign, noise = profile_levels(data, max(self.smooth_um, data.px_um / 2))
        if i_ext is None or i_ext < 2:
            return 0.0, 0.0, [], ["no first ring found (fringe contrast too low)"], {}
        g = np.gradient(sign * p, r)[: i_ext + 1]
        k = int(np.argmax(g))
        a0 = r[k]
        if 0 < k < len(g) - 1:
            den = g[k - 1] - 2 * g[k] + g[k + 1]
            if den < 0:
                shift = 0.5 * (g[k - 1] - g[k + 1]) / den
                a0 = r[k] + shift * (r[k + 1] - r[k - 1]) / 2
        sem = noise / math.sqrt(max(data.profile.count[k], 1))
        err = math.hypot(sem / max(g[k], 1e-12), data.profile.bin_um / math.sqrt(12))
        return float(a0), float(err), [], [], {"contact_level": c0, "ring_level": float(p[i_ext])}


@register
@dataclass(frozen=True)
class ThresholdArea(EdgeMethod):
    """a0 = sqrt(A / pi) of the contact patch at the mid-level between contact and first ring."""

    kind = "edge_method"
    name = "threshold_area"

    smooth_um: float = param(0.1, unit="um", min=0.0, help="Gaussian smoothing of the radial profile (levels)")

    def estimate(self, data):
        r, p, c0, i_ext, sign, noise = profile_levels(data, max(self.smooth_um, data.px_um / 2))
        if i_ext is None or i_ext < 2:
            return 0.0, 0.0, [], ["no first ring found (fringe contrast too low)"], {}
        mid = 0.5 * (c0 + p[i_ext])
        patch = (sign * (data.image - mid) < 0) & data.mask
        lab, _ = ndimage.label(patch)
        cy, cx = (int(round(v)) for v in data.centre_px)
        if not (0 <= cy < lab.shape[0] and 0 <= cx < lab.shape[1]) or lab[cy, cx] == 0:
            return 0.0, 0.0, [], ["contact patch not found at the centre"], {}
        region = lab == lab[cy, cx]
        from skimage.measure import perimeter

        n = float(region.sum())
        per_px = float(perimeter(region))
        a0 = data.px_um * math.sqrt(n / math.pi)
        circ = float(min(1.0, 4 * math.pi * n / per_px**2)) if per_px > 0 else 0.0
        # pixel-count error: boundary pixels are in or out, about sqrt(perimeter) x 0.3 px^2
        err = data.px_um * 0.3 * math.sqrt(max(per_px, 1.0)) / (2 * math.pi * math.sqrt(n / math.pi))
        flags = []
        touches = region[0].any() or region[-1].any() or region[:, 0].any() or region[:, -1].any()
        if touches:
            return 0.0, 0.0, [], ["contact patch leaks to the window border"], {}
        if circ < 0.8:
            flags.append(f"irregular contact (circularity {circ:.2f})")
        return a0, float(err), flags, [], {"circularity": circ, "mid_level": float(mid)}


def outer_fringe_evidence(model: ForwardModel, f) -> float:
    """Delta chi^2 of the fitted fringes beyond the first order, against a smooth profile.

    An RICM contact has concentric fringes of higher order around its first ring; an
    isolated particle, a blob or texture has none (its radial profile is flat or smooth
    outside the first edge). On the radial bins where the fitted gap exceeds 0.75 of a
    fringe period, the bins are fitted by a quadratic in r alone, then with the fitted
    model's fringe pattern added (one free scale); the drop of chi^2 (in units of the
    noise of a bin mean) is returned (0 when the fringe scale comes out negative or too few bins).
    """
    r_b = model.P_bins @ model.r_um
    h = gap_um(r_b, f.a0_um, f.R_um, model.gap)
    out = h > 0.75 * model.optics.wavelength_um / (2 * model.optics.n_medium)
    if out.sum() < 8:
        return 0.0
    A = model.design(f.a0_um, f.R_um, model.op_bins)[0]
    fringe = A[:, 1:] @ f.coef[1:]
    y, w = model.y_bins[out], model.counts_bins[out]
    rr = (r_b[out] - r_b[out].mean()) / max(np.ptp(r_b[out]), 1e-12)
    X0 = np.column_stack([np.ones(out.sum()), rr, rr * rr])
    X1 = np.column_stack([X0, fringe[out]])
    sw = np.sqrt(w)
    chi = []
    for X in (X0, X1):
        c, *_ = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)
        chi.append((float(((y - X @ c) ** 2 * w).sum()), c))
    if chi[1][1][-1] <= 0:
        return 0.0
    e = model.values - model.y_group[model.group]
    dof = len(e) - len(model.counts)
    var = float((e * e).sum() / dof) if dof > 10 else float(np.var(model.values))
    return (chi[0][0] - chi[1][0]) / max(var, 1e-300)


def err_sector_excess(err_sec: float, err_cov: float, n_sectors: int, alpha: float = 0.05) -> float:
    """The sector bootstrap's a0 error where it shows more scatter than the fit's covariance, else 0.

    The sectors' spread (``err_sec``, the sd of the sector a0 over sqrt(n)) and the
    covariance (``err_cov``) estimate the same noise when the contact is round and the
    model right; the spread exceeds it when the contact is anisotropic or the centre off.
    Taking the larger of two noisy estimates of one quantity biases the uncertainty up
    (on 98 independent contacts the a0 interval covered the truth more often than its
    level). The spread is used only where it is significantly larger: its variance ratio
    ``(err_sec / err_cov)^2`` above the ``1 - alpha`` quantile of F(n - 1, inf) =
    chi^2(n - 1) / (n - 1) (2.01 for 8 sectors).
    """
    from scipy.special import chdtri

    if n_sectors < 3 or err_cov <= 0:
        return err_sec
    f_crit = float(chdtri(n_sectors - 1, alpha)) / (n_sectors - 1)
    return err_sec if err_sec * err_sec > f_crit * err_cov * err_cov else 0.0


@register
@dataclass(frozen=True)
class JkrFit(EdgeMethod):
    """Forward-model fit of the radial profile (JKR gap, fringes with aperture, PSF, pixels)."""

    kind = "edge_method"
    name = "jkr_fit"
    model_based = True

    reflectance: str = param("airy", choices=("airy", "two_beam"),
                             help="fringe series: airy (3 harmonics, dielectric or metal) or two_beam")
    gap: str = param("jkr", choices=GAPS, help="gap model: jkr (zero load, with neck), hertz, rigid")
    fresnel: str = param("oblique", choices=FRESNEL,
                         help="Fresnel coefficients over the illumination cone: oblique (s/p of each angle) or normal")
    psf_sigma_um: float | None = param(None, unit="um", min=0.0, max=5.0, allow_none=True,
                                       help="Gaussian PSF sigma of the optics; unset: estimated from the contact")
    psf_err_um: float = param(0.0, unit="um", min=0.0, help="standard uncertainty of a given psf_sigma_um (propagated)")
    psf_max_um: float = param(0.72, unit="um", min=0.05, max=1.0, help="largest PSF sigma searched when estimated")
    psf_flag_um: float = param(0.55, unit="um", min=0.0, help="flag an estimated PSF sigma above this (defocus)")
    fit_R: bool = param(False, help="fit the sphere radius from the ring spacing as well")
    grid_step_r1: float = param(0.02, min=0.002, max=0.2, help="a0 grid step as a fraction of r1")
    a0_min_r1: float = param(0.3, min=0.05, max=1.0, help="smallest a0 searched, as a fraction of r1")
    bin_um: float = param(0.05, unit="um", min=0.005, help="radial bin width (at least a quarter pixel)")
    dr_um: float = param(0.005, unit="um", min=0.0005, max=0.05, help="fine radial grid step of the model")
    sub_um: float = param(0.04, unit="um", min=0.002, help="pixel sub-sample pitch of the model")
    n_sectors: int = param(8, min=1, max=36, help="sectors of the sector bootstrap (1 = off)")
    refine_centre: bool = param(True, help="refine the centre sub-pixel (most radially symmetric pattern) before the fit")
    chi2_flag: float = param(4.0, min=1.0, help="flag fits with reduced chi^2 above this")
    min_delta_chi2: float = param(25.0, min=0.0, help="verdict when another fringe fits within this chi^2")
    min_outer_delta_chi2: float = param(9.0, min=0.0, help="flag 'no fringes' below this evidence of the outer fringes")
    min_fringe_snr: float = param(1.0, min=0.0, help="verdict below this fringe amplitude / pixel noise")
    R_min_um: float = param(5.0, unit="um", min=0.1, help="smallest R searched when R is fitted and unknown")
    R_max_um: float = param(100.0, unit="um", min=0.1, help="largest R searched when R is fitted and unknown")
    R_flag_z: float = param(3.0, min=0.5, help="flag a fitted R this many standard errors from the given R")

    def forward_model(self, data: ContactData) -> ForwardModel:
        """The precomputed forward model of a contact window."""
        psf = 0.0 if self.psf_sigma_um is None else self.psf_sigma_um
        return ForwardModel(data, harmonics=n_harmonics(self.reflectance), gap=self.gap, psf_sigma_um=psf,
                            dr_um=self.dr_um, sub_um=self.sub_um, bin_um=max(self.bin_um, data.px_um / 4),
                            n_sectors=self.n_sectors, psf_max_um=self.psf_max_um if self.psf_sigma_um is None else None,
                            fresnel=self.fresnel)

    def _fit_once(self, data: ContactData, psf_grid=None, psf_sigma_um=None, psf_err_um=0.0):
        R_ref = data.R_um if data.R_um is not None else math.sqrt(self.R_min_um * self.R_max_um)
        r1 = float(first_ring_radius_um(R_ref, data.optics))
        hi = min(data.a0_max_um, 0.9 * data.r_max_um)
        model = self.forward_model(data)
        if psf_sigma_um is not None:
            model.set_psf(psf_sigma_um)
        return fit_profile(model, R_um=data.R_um, fit_R=self.fit_R, a0_lo_um=self.a0_min_r1 * r1, a0_hi_um=hi,
                           step_um=self.grid_step_r1 * r1, R_range_um=(self.R_min_um, self.R_max_um),
                           psf_grid_um=psf_grid, psf_err_um=psf_err_um), model

    def fit(self, data: ContactData):
        """The full :class:`katimage.ricm.fit.FitResult` (PSF estimated when not given) and its model.

        With ``refine_centre``, the centre is first moved to where the pattern is most
        radially symmetric (:func:`katimage.ricm.profile.refine_centre`, sub-pixel,
        model-free); the shift is reported.
        """
        shift = (0.0, 0.0)
        if self.refine_centre:
            # the detector can be several pixels off at fine pixels (measured: up to 4 px =
            # 0.4 um on large 316L contacts at 0.1 um/px): allow 0.4 r1, at least 3 px
            R_ref = data.R_um if data.R_um is not None else math.sqrt(self.R_min_um * self.R_max_um)
            reach = max(3.0, 0.4 * float(first_ring_radius_um(R_ref, data.optics)) / data.px_um)
            c = refine_centre(data.image, data.centre_px, data.px_um, data.r_max_um, data.mask, max_shift_px=reach)
            shift = (c[0] - data.centre_px[0], c[1] - data.centre_px[1])
            data = dataclasses.replace(data, centre_px=c)
        grid = None if self.psf_sigma_um is not None else [g for g in PSF_GRID_UM if g <= self.psf_max_um + 1e-12]
        f, model = self._fit_once(data, grid, None, self.psf_err_um)
        return dataclasses.replace(f, centre_shift_px=shift), model

    def a0_slope_in_R(self, model: ForwardModel, f) -> float:
        """da0/dR of the fit: a0 refitted (same fringe, same PSF, same window) at R + 2 %."""
        from katimage.ricm.fit import _local_fit

        R2 = 1.02 * f.R_um
        model._R_fixed = R2
        r1 = float(first_ring_radius_um(R2, model.optics))
        g = _local_fit(model, f.a0_um, R2, False, self.grid_step_r1 * r1, 0.1 * r1, (1e-3, 1e9))
        model._R_fixed = f.R_um
        return float((g.x[0] - f.a0_um) / (R2 - f.R_um))

    def estimate(self, data):
        if data.R_um is None and not self.fit_R:
            return 0.0, 0.0, [], ["no sphere radius: give R (or the focus image) or set fit_R = true"], {}
        f, model = self.fit(data)
        err_cov = float(math.sqrt(max(f.cov[0, 0], 0.0)))
        ns = len(f.a0_sectors_um)
        err_sec = float(np.std(f.a0_sectors_um, ddof=1) / math.sqrt(ns)) if ns >= 3 else 0.0
        err_psf = f.a0_err_psf_um
        err = math.sqrt(max(err_cov, err_sector_excess(err_sec, err_cov, ns)) ** 2 + err_psf**2 + f.a0_zone_err_um**2)
        extras = {"chi2_red": f.chi2_red, "a0_err_cov_um": err_cov, "a0_err_sector_um": err_sec,
                  "a0_err_psf_um": err_psf, "da0_dpsf": f.da0_dpsf, "a0_err_model_um": f.a0_zone_err_um, "psf_sigma_um": f.psf_sigma_um, "psf_err_um": f.psf_err_um,
                  "psf_estimated": f.psf_estimated, "delta_chi2_other_fringe": min(f.delta_chi2_other_fringe, 1e9),
                  "fringe_snr": f.fringe_snr, "centre_shift_px": float(np.hypot(*f.centre_shift_px)),
                  "R_um": f.R_um}
        flags, verdicts = [], []
        if self.fit_R:
            extras["R_err_um"] = float(math.sqrt(max(f.cov[1, 1], 0.0)))
            extras["a0_R_cov_um2"] = float(f.cov[0, 1])
            if data.R_um is not None and data.R_err_um > 0:
                z = abs(f.R_um - data.R_um) / math.hypot(extras["R_err_um"], data.R_err_um)
                extras["R_z"] = float(z)
                if z > self.R_flag_z:
                    flags.append(f"fitted R = {f.R_um:.3g} um disagrees with the given {data.R_um:.3g} +/- "
                                 f"{data.R_err_um:.2g} um ({z:.1f} sd)")
        elif f.a0_um > 0 and not (f.fringe_snr < self.min_fringe_snr):
            extras["da0_dR"] = self.a0_slope_in_R(model, f)
        outer = outer_fringe_evidence(model, f)
        extras["outer_fringe_delta_chi2"] = float(min(outer, 1e9))
        if f.fringe_snr < self.min_fringe_snr:
            verdicts.append(f"fringe contrast too low (amplitude/noise = {f.fringe_snr:.2f})")
        if outer < self.min_outer_delta_chi2 and not verdicts:
            flags.append(f"no fringes beyond the first ring (delta chi2 = {outer:.1f}): cannot be told from a particle")
        elif f.delta_chi2_other_fringe < self.min_delta_chi2:
            verdicts.append(f"ambiguous fringe order (another fringe within delta chi2 = {f.delta_chi2_other_fringe:.1f})")
        elif f.a0_um <= f.grid_a0_um[0] + 1e-9 or f.a0_um >= f.grid_a0_um[-1] - 1e-9:
            verdicts.append(f"a0 at the end of the searched range [{f.grid_a0_um[0]:.3g}, {f.grid_a0_um[-1]:.3g}] um")
        if f.chi2_red > self.chi2_flag:
            flags.append(f"poor fit (reduced chi2 = {f.chi2_red:.1f}: defocus, wrong optics or irregular contact)")
        if f.psf_estimated and f.psf_sigma_um > self.psf_flag_um:
            flags.append(f"wide PSF (sigma {f.psf_sigma_um:.2f} um > {self.psf_flag_um:g} um): defocus?")
        elif f.psf_estimated and (f.psf_at_bound and f.psf_sigma_um > 0.05 or f.psf_err_um > 0.2 * max(f.psf_sigma_um, 0.05)):
            # the profile is flat or has no minimum inside the nodes: the contact does not fix the PSF
            flags.append(f"PSF not identified by this contact (sigma {f.psf_sigma_um:.2f} +/- {f.psf_err_um:.2f} um): "
                         "give --psf-sigma-um or --psf-from")
        if ns >= 3 and np.std(f.a0_sectors_um) > 0.05 * f.a0_um:
            flags.append(f"anisotropic contact (sector sd {np.std(f.a0_sectors_um) / f.a0_um:.0%} of a0)")
        if err > 0.05 * f.a0_um:
            flags.append(f"uncertain a0 ({err / f.a0_um:.0%})")
        return f.a0_um, err, flags, verdicts, extras
