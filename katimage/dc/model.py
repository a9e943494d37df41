"""Maximum-likelihood retention curves r(d) from particles before and after an impact.

Model
-----
A particle of diameter d stays attached when its own critical diameter d_C,i exceeds d.
By Eq. 12, d_C,i is proportional to the particle's own Gamma_i at a fixed velocity, so a
lognormal scatter of Gamma (log-sd s) makes the retention a probit in ln d:

    r(d) = r0 * (f + (1 - f) * S((ln d - mu) / s)),   S = 1 - Phi,

with d50 = exp(mu) the diameter whose critical energy is the median Gamma, ``r0`` the
plateau (1 for the same fields; it absorbs a different deposit density when the after
fields are other places) and ``f`` a small floor (particles that do not detach whatever
their size, dust specks counted as particles). ``link="logit"`` uses the logistic S.

Likelihoods
-----------
*Matched fields* (each before particle labelled kept / lost): Bernoulli with p = r(d).

*Different fields*: both sets are Poisson processes on their areas, intensity
A_b n(d) before and A_a r(d) n(d) after, with the unknown size density n(d). Conditional
on the pooled particles, each one belongs to the after set with probability

    p(d) = A_a r(d) / (A_b + A_a r(d)),

which eliminates n(d) exactly (no size classes needed). Counting weights multiply the
log-likelihood terms (a pseudo-likelihood), rescaled to sum to the effective sample
size (Kish), so that likelihood intervals are not too narrow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, special

from katimage.dc.sample import DcData

__all__ = ["RetentionCurve", "RetentionModel", "fit_retention", "profile_interval"]

_LN_R0 = (-12.0, 5.0)


@dataclass(frozen=True)
class RetentionCurve:
    """A fitted retention curve r(d) (see the module notes)."""

    mu: float
    s: float
    r0: float
    floor: float
    link: str = "probit"

    @property
    def d50_um(self) -> float:
        return math.exp(self.mu)

    def __call__(self, d_um) -> np.ndarray:
        z = (np.log(np.asarray(d_um, dtype=np.float64)) - self.mu) / self.s
        surv = special.ndtr(-z) if self.link == "probit" else special.expit(-z)
        return self.r0 * (self.floor + (1.0 - self.floor) * surv)


class RetentionModel:
    """Negative log-likelihood of a retention curve for one :class:`DcData`.

    Parameter vector: ``[mu, ln s, ln r0, f]`` (``f`` omitted when ``floor_max == 0``).
    """

    def __init__(self, data: DcData, *, link: str = "probit", s_min: float = 0.01,
                 s_max: float = 2.0, floor_max: float = 0.2) -> None:
        self.link = link
        self.matched = data.matched
        self.floor_max = float(floor_max)
        b = data.before
        if data.matched:
            self.x = np.log(b.d_um)
            self.w = b.weight
            self.y = data.retained.astype(np.float64)
            self.la = self.lb = 0.0
        else:
            a = data.after
            self.x = np.log(np.concatenate([b.d_um, a.d_um]))
            self.w = np.concatenate([b.weight, a.weight])
            self.y = np.concatenate([np.zeros(b.n), np.ones(a.n)])
            self.la, self.lb = math.log(a.area_mm2), math.log(b.area_mm2)
        if len(self.w):  # Kish scaling: the pseudo-likelihood carries the effective sample size
            self.w = self.w * (self.w.sum() / np.sum(self.w * self.w))
        lo, hi = (float(self.x.min()), float(self.x.max())) if len(self.x) else (0.0, 1.0)
        self.x_range = (lo, hi)
        ln_r0 = (_LN_R0[0], 0.0) if self.matched else _LN_R0
        self.bounds = [(lo - 1.0, hi + 1.0), (math.log(s_min), math.log(s_max)), ln_r0]
        if self.floor_max > 0:
            self.bounds.append((1e-9, self.floor_max))

    # --- likelihood ---
    def _log_surv(self, z):
        return special.log_ndtr(-z) if self.link == "probit" else -np.logaddexp(0.0, z)

    def log_r(self, theta) -> np.ndarray:
        mu, ln_s, ln_r0 = theta[:3]
        z = (self.x - mu) / math.exp(ln_s)
        ls = self._log_surv(z)
        if self.floor_max > 0:
            f = float(theta[3])
            ls = np.logaddexp(math.log(f), math.log1p(-f) + ls)
        return ln_r0 + ls

    def nll(self, theta) -> float:
        lr = self.log_r(theta)
        if self.matched:
            lr = np.minimum(lr, -1e-12)
            ll = self.y * lr + (1.0 - self.y) * np.log(-np.expm1(lr))
        else:
            u = self.la + lr
            den = np.logaddexp(self.lb, u)
            ll = self.y * (u - den) + (1.0 - self.y) * (self.lb - den)
        return float(-np.sum(self.w * ll))

    def nll_constant(self) -> tuple[float, float]:
        """Best size-independent retention: (nll, r0)."""
        wy, wt = float(np.sum(self.w * self.y)), float(np.sum(self.w))
        if self.matched:
            p = min(max(wy / wt, 1e-12), 1 - 1e-12)
            return -(wy * math.log(p) + (wt - wy) * math.log1p(-p)), p
        p = min(max(wy / wt, 1e-12), 1 - 1e-12)
        r0 = p / (1 - p) * math.exp(self.lb - self.la)
        return -(wy * math.log(p) + (wt - wy) * math.log1p(-p)), r0

    def curve(self, theta) -> RetentionCurve:
        f = float(theta[3]) if self.floor_max > 0 else 0.0
        return RetentionCurve(float(theta[0]), math.exp(theta[1]), math.exp(theta[2]), f, self.link)

    # --- optimisation ---
    def _minimize(self, fun, x0, bounds):
        x0 = np.clip(x0, [b[0] for b in bounds], [b[1] for b in bounds])
        res = optimize.minimize(fun, x0, method="L-BFGS-B", bounds=bounds)
        return res.x, float(res.fun)

    def fit(self) -> tuple[np.ndarray, float]:
        """Maximum-likelihood parameters and the minimum nll (grid start, then L-BFGS-B)."""
        lo, hi = self.x_range
        _, r0c = self.nll_constant()
        best = None
        for mu in np.linspace(lo, hi, 41):
            for s in (2 * math.exp(self.bounds[1][0]), 0.05, 0.15, 0.4):
                th = [mu, math.log(s), min(max(math.log(max(r0c, 1e-9)), self.bounds[2][0]), self.bounds[2][1])]
                if self.floor_max > 0:
                    th.append(min(0.01, self.floor_max))
                v = self.nll(np.asarray(th))
                if best is None or v < best[1]:
                    best = (np.asarray(th), v)
        return self._minimize(self.nll, best[0], self.bounds)

    def nuisance_at_limit(self, theta, index: int) -> str | None:
        """Name of a free parameter sitting on an arbitrary box limit (not a physical one), or None.

        Physical limits: ``s`` at ``s_min`` (size resolution), ``r0 = 1`` on matched fields,
        the floor at 0 or ``floor_max``.
        """
        checks = [(0, "ln d50", True, True), (1, "ln s", False, True),
                  (2, "ln r0", True, not self.matched)]
        for i, name, at_lo, at_hi in checks:
            if i == index:
                continue
            lo, hi = self.bounds[i]
            tol = 1e-6 * max(hi - lo, 1.0)
            if (at_lo and theta[i] <= lo + tol) or (at_hi and theta[i] >= hi - tol):
                return name
        return None

    def profile(self, index: int, value: float, start: np.ndarray) -> tuple[float, np.ndarray]:
        """Minimum nll with parameter ``index`` fixed at ``value``."""
        free = [i for i in range(len(start)) if i != index]

        def fun(sub):
            th = np.array(start, dtype=np.float64)
            th[free] = sub
            th[index] = value
            return self.nll(th)

        sub, v = self._minimize(fun, np.asarray(start)[free], [self.bounds[i] for i in free])
        th = np.array(start, dtype=np.float64)
        th[free] = sub
        th[index] = value
        return v, th


def fit_retention(data: DcData, **kwargs) -> tuple[RetentionModel, np.ndarray, float]:
    """Fit the retention model to ``data``; returns (model, theta, nll_min)."""
    model = RetentionModel(data, **kwargs)
    theta, val = model.fit()
    return model, theta, val


def profile_interval(model: RetentionModel, theta: np.ndarray, nll_min: float, index: int,
                     confidence: float, *, xtol: float = 1e-4) -> tuple[tuple[float | None, float | None], list[str]]:
    """Profile-likelihood interval of one parameter, with an open side when the data do not bound it.

    The interval is where 2 (profile nll - nll_min) <= chi2_1(confidence).

    Parameters
    ----------
    model : RetentionModel
    theta : (p,) ndarray
        Maximum-likelihood parameters; ``nll_min`` the minimum.
    index : int
        Parameter of the interval (0: mu = ln d50, 1: ln s).
    confidence : float
    xtol : float
        Tolerance of the bound (in the parameter).

    Returns
    -------
    (lo, hi) : tuple of float or None
        None for an open side: the profile does not rise above the critical level
        before the parameter's bound, or it does so only because a nuisance parameter
        sits on its (arbitrary) box limit.
    notes : list of str
        Why a side is open.

    Notes
    -----
    Each side is scanned outwards with growing steps until the profile exceeds the
    critical level, then bisected between the last point below and the first above.
    The signs of the bracket are the recorded ones (each profile is a local
    minimisation warm-started from its neighbour, so re-evaluating an end point may
    differ slightly; the bisection never relies on re-evaluation and cannot lose
    its bracket).
    """
    crit = 0.5 * float(special.ndtri(0.5 + confidence / 2)) ** 2  # chi2_1 quantile / 2
    lo_b, hi_b = model.bounds[index]
    step0 = max(math.exp(theta[1]), 0.005) if index == 0 else 0.05
    names = {0: "ln d50", 1: "ln s"}
    out, notes = [], []
    for sign, bound, side in ((-1, lo_b, "lower"), (1, hi_b, "upper")):
        below = (float(theta[index]), np.asarray(theta, dtype=np.float64))  # (value, profile theta) inside
        above = None
        step = step0
        for _ in range(40):
            v = below[0] + sign * step
            if (v - bound) * sign >= 0:
                v = bound
            val, th = model.profile(index, v, below[1])
            if val - nll_min > crit:
                above = (v, th)
                break
            below = (v, th)
            if v == bound:
                break
            step *= 1.6
        if above is None:
            out.append(None)
            notes.append(f"{side} side of {names.get(index, index)} open: the profile likelihood stays within the "
                         f"{100 * confidence:g} % level up to the parameter limit {bound:.4g} (the data do not bound it)")
            continue
        while abs(above[0] - below[0]) > xtol:
            m = 0.5 * (above[0] + below[0])
            val, th = model.profile(index, m, below[1])
            if val - nll_min > crit:
                above = (m, th)
            else:
                below = (m, th)
        stuck = model.nuisance_at_limit(below[1], index)
        if stuck:
            out.append(None)
            notes.append(f"{side} side of {names.get(index, index)} open: the profile likelihood rises only where "
                         f"{stuck} reaches its limit (the data do not bound it)")
            continue
        out.append(0.5 * (above[0] + below[0]))
    return (out[0], out[1]), notes
