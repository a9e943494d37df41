"""Built-in d_C estimators: ``largest_attached``, ``removal_50``, ``survival_fit``.

Each takes the particles before and after one impact (:class:`katimage.dc.DcData`)
and returns d_C with a confidence interval (:class:`katimage.dc.Estimate`). Select one
by name (``katimage dc --estimator NAME``, ``[dc] estimator = {use = "NAME", ...}``).

References
----------
.. [1] Pedrolli et al., Powder Technology (2024): d_C is the largest particle that
   stays attached (read off the PSD after the impact).
.. [2] Shimada et al.: d_C as the size of 50 % removal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import special
from scipy.optimize import isotonic_regression

from katimage.dc.base import Estimate, Estimator, NoCut
from katimage.dc.classes import class_edges_um, retention_classes
from katimage.dc.model import fit_retention, profile_interval
from katimage.dc.sample import DcData
from katimage.registry import param, register

__all__ = ["LargestAttached", "Removal50", "SurvivalFit"]


@register
@dataclass(frozen=True)
class LargestAttached(Estimator):
    """Largest particle still attached (the paper's rule), made robust by k or a quantile.

    ``k = 1`` is the paper's literal definition: one misdetection, dust speck or stuck
    particle above the cut sets d_C. The default uses the k-th largest particle after
    the impact; ``quantile`` uses an upper number quantile of the after PSD instead.
    Both are biased low (the k-th largest lies below the cut) and neither is robust to
    a fixed *fraction* of particles that never detach; prefer ``removal_50`` or
    ``survival_fit``.
    """

    name = "largest_attached"

    k: int = param(5, min=1, help="Use the k-th largest attached particle (1 = the paper's literal rule).")
    quantile: float | None = param(None, min=0.5, max=1.0, allow_none=True,
                                   help="If set, the number quantile of the after PSD instead of the k-th largest.")

    def point(self, data: DcData) -> tuple[float, dict]:
        d, w = data.after_sizes()
        if len(d) == 0:
            raise NoCut("all_detached", "no particle after the impact")
        if self.quantile is not None:
            order = np.argsort(d)
            cw = np.cumsum(w[order]) / w.sum()
            return float(d[order][np.searchsorted(cw, self.quantile)]), {"quantile": self.quantile}
        if len(d) < self.k:
            raise NoCut("all_detached", f"only {len(d)} particle(s) after the impact, fewer than k = {self.k}")
        return float(np.sort(d)[-self.k]), {"k": self.k, "largest_after_um": float(d.max())}


@register
@dataclass(frozen=True)
class Removal50(Estimator):
    """Size of 50 % removal from the retention ratio per size class (Shimada et al.).

    r_k = density after / density before in log-spaced classes, made monotone
    (non-increasing) by weighted isotonic regression; d_C is where it crosses half its
    plateau, interpolated linearly in ln d between the classes, each placed at the
    weighted mean ln d of its before particles (not at its centre: a PSD falling with
    size crowds the lower part of a class). The plateau (1 with ``normalize = false``)
    is the pooled ratio of the classes where retention has not yet started to fall:
    below the crossing by twice the width of the upper half of the step (measured on
    the curve itself), so that a gradual, scattered cut does not pull the plateau,
    hence the half level, down and the crossing up. Bootstrap percentile interval.
    """

    name = "removal_50"

    class_width_log: float | None = param(None, min=0.005, max=1.0, allow_none=True,
                                          help="Class width in ln d (default: half the Freedman-Diaconis width, >= 0.02).")
    normalize: bool = param(True, help="Relative to the small-size plateau (different fields, different deposit density).")

    def point(self, data: DcData) -> tuple[float, dict]:
        if data.before.n < 2:
            raise NoCut("no_truncation", "fewer than 2 particles before the impact")
        edges = class_edges_um(data.before.d_um, self.class_width_log, fd_fraction=0.5)
        rc = retention_classes(data, edges)
        ok = rc.n_before > 0
        nb, db, da = rc.n_before[ok], rc.density_before[ok], rc.density_after[ok]
        iso = isotonic_regression(rc.retention[ok], weights=nb, increasing=False).x
        x = rc.log_d_mean[ok]  # each class at its particles' mean ln d, not at its centre
        top = np.log(edges[1:][ok])
        width = float(np.log(edges[1] / edges[0]))
        # plateau: pooled ratio of the classes where retention has not started to fall, i.e.
        # whose upper edge lies 2 w below the crossing, w = x50 - x84 the width of the upper
        # half of the step (84 % -> 50 % of the plateau: one s for a probit); a quarter of the
        # particles to start with; iterated to a fixed point
        low = int(np.searchsorted(np.cumsum(nb) / nb.sum(), 0.25)) + 1
        converged, n_iter = not self.normalize, 0
        for n_iter in range(1, (self.MAX_PLATEAU_ITER if self.normalize else 1) + 1):
            plateau = float(da[:low].sum() / db[:low].sum()) if self.normalize else 1.0
            if plateau <= 0:
                raise NoCut("all_detached", "no retention in the smallest size classes")
            x50 = _crossing(iso, x, 0.5 * plateau)
            w = max(x50 - _crossing(iso, x, 0.84 * plateau, first=float(x[0])), width)
            new = max(int(np.sum(top <= x50 - 2.0 * w)), 1)
            if new == low:
                converged = True
                break
            low = new
        return math.exp(x50), {"plateau": plateau, "n_classes": int(ok.sum()), "class_width_log": width,
                               "n_classes_plateau": low, "plateau_converged": converged,
                               "plateau_iterations": n_iter}

    #: iterations of the plateau's fixed point before it is reported as not converged
    MAX_PLATEAU_ITER = 8

    def estimate(self, data: DcData, *, confidence: float = 0.9, rng=None):
        """As :meth:`Estimator.estimate`, with a warning when the plateau iteration did not converge."""
        est = super().estimate(data, confidence=confidence, rng=rng)
        if est.d_c_um is not None and est.diagnostics.get("plateau_converged") is False:
            est.warnings.append(
                f"removal_50: the plateau iteration did not reach a fixed point in {self.MAX_PLATEAU_ITER} steps "
                f"(it alternates between {est.diagnostics['n_classes_plateau']} and other class counts): the "
                "50 % level, hence d_C, depends on where it stopped; compare with survival_fit or set class_width_log")
        return est


def _crossing(iso: np.ndarray, x: np.ndarray, level: float, first: float | None = None) -> float:
    """Where a non-increasing class curve ``iso`` (at ln d ``x``) first falls below ``level``, linear in ln d.

    Raises :class:`NoCut` when it never does (no truncation) or does so in the first
    class (everything detached), unless ``first`` is given: the value returned then.
    """
    below = np.flatnonzero(iso < level)
    if len(below) == 0:
        raise NoCut("no_truncation", "retention never falls below half its plateau in the measured range")
    k = int(below[0])
    if k == 0:
        if first is not None:
            return first
        raise NoCut("all_detached", "retention is below half already in the smallest size class")
    t = (iso[k - 1] - level) / (iso[k - 1] - iso[k])
    return float(x[k - 1] + t * (x[k] - x[k - 1]))


@register
@dataclass(frozen=True)
class SurvivalFit(Estimator):
    """Maximum-likelihood probit (or logit) retention curve in ln d: d50 and the Gamma spread.

    Fits r(d) = r0 (f + (1 - f) S((ln d - ln d50) / s)) to every particle (Bernoulli on
    matched fields, Poisson thinning on different fields; see :mod:`katimage.dc.model`).
    With a lognormal Gamma across particles the probit is exact: d50 belongs to the
    median Gamma and s is the log-sd of Gamma (Eq. 12: d_C proportional to Gamma).
    ``s`` is bounded below by ``s_min`` (size-measurement resolution), so a sharp cut
    stays numerically stable. The floor f (stuck particles, dust) enters only when a
    likelihood-ratio test at ``floor_alpha`` asks for it (a free floor otherwise soaks
    up the upper tail of the curve and biases d50 and s low). The level is strict
    (0.01, as :func:`katimage.dc.detect`'s truncation test): without any stuck particle
    the test still keeps a floor in a fraction ``floor_alpha`` of experiments, each time
    pulling d50 down by about its own standard error (the lognormal tail is taken for a
    floor) while the interval, computed within the chosen model, ignores the choice;
    real floors (dust, stuck particles) are far more significant. Profile-likelihood
    interval (or bootstrap).
    """

    name = "survival_fit"

    n_boot: int = param(100, min=0, max=100000, help="Bootstrap replicates (only with interval = 'bootstrap').")
    link: str = param("probit", choices=("probit", "logit"), help="Shape of the retention curve in ln d.")
    s_min: float = param(0.01, min=1e-4, max=0.5, help="Lower bound of the log-spread s (~ relative size error).")
    floor_max: float = param(0.2, min=0.0, max=0.5,
                             help="Largest fraction of particles that never detach (dust, stuck); 0 disables the floor.")
    floor_alpha: float = param(0.01, min=0.0, max=0.5,
                               help="Keep the floor only when it improves the fit at this level (0.5: always).")
    meas_rel_sd: float = param(0.0, min=0.0, max=0.5,
                               help="Known relative sd of the diameter measurement, removed from s in quadrature.")
    interval: str = param("profile", choices=("profile", "bootstrap"), help="How the confidence interval is computed.")

    def _fit(self, data: DcData):
        if data.before.n < 2:
            raise NoCut("no_truncation", "fewer than 2 particles before the impact")
        model, theta, nll = fit_retention(data, link=self.link, s_min=self.s_min, floor_max=0.0)
        if self.floor_max > 0:
            m_f, t_f, n_f = fit_retention(data, link=self.link, s_min=self.s_min, floor_max=self.floor_max)
            # the floor sits on the boundary f = 0: half chi2_1 mixture, critical value chi2_1(1 - 2 alpha)
            crit = float(special.ndtri(1.0 - self.floor_alpha)) ** 2 if self.floor_alpha < 0.5 else 0.0
            if 2.0 * (nll - n_f) > crit:
                model, theta, nll = m_f, t_f, n_f
        lo, hi = model.x_range
        if theta[0] > hi:
            raise NoCut("no_truncation", f"fitted d50 = {math.exp(theta[0]):.4g} um lies above the measured range")
        if theta[0] < lo:
            raise NoCut("all_detached", f"fitted d50 = {math.exp(theta[0]):.4g} um lies below the measured range")
        return model, theta, nll

    def point(self, data: DcData) -> tuple[float, dict]:
        _, theta, _ = self._fit(data)
        return math.exp(theta[0]), {}

    def _spread(self, s: float | None) -> float | None:
        if s is None:
            return None
        return math.sqrt(max(s * s - self.meas_rel_sd ** 2, 0.0))

    def estimate(self, data: DcData, *, confidence: float = 0.9, rng=None) -> Estimate:
        try:
            model, theta, nll = self._fit(data)
        except NoCut as cut:
            return Estimate(None, status=cut.status, reason=cut.reason)
        curve = model.curve(theta)
        diag = {"link": self.link, "d50_um": curve.d50_um, "s_log": curve.s, "plateau": curve.r0,
                "floor": curve.floor, "nll": nll, "spread_at_lower_bound": bool(curve.s <= self.s_min * 1.0001)}
        est = Estimate(curve.d50_um, curve=curve, diagnostics=diag)
        if self.interval == "profile":
            (mu_lo, mu_hi), notes = profile_interval(model, theta, nll, 0, confidence)
            est.interval_um = (None if mu_lo is None else math.exp(mu_lo), None if mu_hi is None else math.exp(mu_hi))
            if notes:
                est.diagnostics["interval_open"] = notes
                est.warnings.append(f"the {100 * confidence:g} % interval of d_C is one-sided: " + "; ".join(notes))
            (ls_lo, ls_hi), s_notes = profile_interval(model, theta, nll, 1, confidence)
            if s_notes:
                est.diagnostics["spread_interval_open"] = s_notes
            s_lo = self.s_min if ls_lo is None else math.exp(ls_lo)
            s_hi = None if ls_hi is None else math.exp(ls_hi)
            est.spread_interval_log = (self._spread(s_lo), self._spread(s_hi))
        else:
            from katimage.dc.base import bootstrap_interval

            est.interval_um, failed = bootstrap_interval(self.point, data, self.n_boot, confidence, rng)
            if failed:
                est.diagnostics["bootstrap_failed"] = failed
        est.spread_log = self._spread(curve.s)
        return est
