"""The result of one d_C detection (one impact): d_C, Gamma, intervals, verdict."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


from katimage.jsonio import json_safe

__all__ = ["DcResult", "STATUSES", "gamma_distribution", "json_safe"]

#: status -> meaning
STATUSES = {
    "ok": "d_C determined",
    "warning": "d_C determined, but the data contradict the model in a way that limits it (see findings)",
    "no_truncation": "no truncation in the measured range (retention never falls)",
    "all_detached": "everything detached (d_C below the measured range)",
    "too_few_above": "too few particles above the cut to locate it",
    "no_particles": "no usable particle before the impact",
}


@dataclass
class DcResult:
    """d_C and Gamma of one impact, or a verdict saying why there is none.

    Attributes
    ----------
    status : str
        One of :data:`STATUSES`; numbers are None unless ``status == "ok"``.
    reason : str
        Human-readable explanation of the status.
    estimator : str
        Estimator name; ``estimator_params`` its parameters.
    d_c_um : float or None
        Critical diameter [um] (survival_fit: d50, the diameter of the median Gamma).
    d_c_interval_um : (lo, hi) or None
        Confidence interval of d_C [um] at ``confidence``; a side may be None (unbounded).
    gamma_J_m2 : float or None
        Gamma by Eq. 12 [J/m2].
    gamma_interval_J_m2 : (lo, hi) or None
        From the d_C interval and the velocity uncertainty.
    gamma_cv, gamma_mean_J_m2, gamma_sd_J_m2, gamma_quantiles_J_m2, gamma_cv_interval
        The distribution of Gamma across particles (survival_fit only).
    gamma_interval_stat_J_m2 : (lo, hi) or None
        The d_C-statistics-only interval, kept when an uncertainty budget replaced
        ``gamma_interval_J_m2`` by the expanded interval (:func:`katimage.dc.budget.attach_budget`).
    budget : list of dict or None
        The budget rows (``input``, ``value``, ``u``, ``sensitivity``, ``contribution_J_m2``, ...).
    uncertainty : dict or None
        The rest of the budget: ``u_c_J_m2``, ``k``, ``dominant``, ``monte_carlo``, ``notes``.
    n_before, n_after : int
        Particles used (resolved, not on the image edge); after = kept ones when matched.
    area_before_mm2, area_after_mm2 : float
    v_m_s, sigma_v_m_s : float
    diagnostics : dict
    warnings : list of str
    findings : list of katimage.verdict.Finding
        Named verdicts on the data behind d_C (:func:`katimage.dc.detect` notes); any one
        makes the status ``"warning"`` (the numbers stay).
    interval_open : list of str
        The sides of ``d_c_interval_um`` that are open (None): ``[]``, ``["lower"]``,
        ``["upper"]`` or both.
    curve : callable or None
        Fitted r(d_um), for plots (not serialised).
    """

    status: str
    reason: str
    estimator: str
    estimator_params: dict
    d_c_um: float | None
    d_c_interval_um: tuple | None
    gamma_J_m2: float | None
    gamma_interval_J_m2: tuple | None
    n_before: int
    n_after: int
    area_before_mm2: float
    area_after_mm2: float
    v_m_s: float
    sigma_v_m_s: float = 0.0
    confidence: float = 0.9
    label: str = ""
    gamma_cv: float | None = None
    gamma_cv_interval: tuple | None = None
    gamma_mean_J_m2: float | None = None
    gamma_sd_J_m2: float | None = None
    gamma_quantiles_J_m2: dict | None = None
    gamma_interval_stat_J_m2: tuple | None = None
    budget: list | None = None
    uncertainty: dict | None = None
    diagnostics: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    findings: list = field(default_factory=list)
    interval_open: list = field(default_factory=list)
    curve: Any = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        """A d_C is reported (status ``"ok"``, or ``"warning"`` with its findings)."""
        return self.status in ("ok", "warning") and self.d_c_um is not None

    def to_dict(self) -> dict:
        """JSON-ready dict (no NaN: undefined numbers are None; findings as dicts)."""
        from katimage.verdict import as_dict

        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k not in ("curve", "findings")}
        out["findings"] = [as_dict(f) for f in self.findings]
        return json_safe(out)


def gamma_distribution(gamma50_J_m2: float, s: float, link: str = "probit",
                       quantiles=(0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95)) -> dict:
    """Distribution of Gamma across particles with median ``gamma50`` and log-spread ``s``.

    Parameters
    ----------
    gamma50_J_m2 : float
        Median Gamma [J/m2] (Eq. 12 at d50).
    s : float
        Log-scale of d_C across particles (= of Gamma, Eq. 12 being linear in d_C).
    link : {"probit", "logit"}
        probit: lognormal Gamma; logit: log-logistic Gamma.

    Returns
    -------
    dict
        ``cv``, ``mean_J_m2``, ``sd_J_m2`` (None when undefined: log-logistic with
        s >= 1 or 0.5) and ``quantiles_J_m2`` {"q05": ...}.
    """
    from scipy.special import ndtri

    q = {f"q{round(p * 100):02d}": (gamma50_J_m2 * math.exp(s * float(ndtri(p))) if link == "probit"
                                     else gamma50_J_m2 * (p / (1 - p)) ** s) for p in quantiles}
    if link == "probit":
        cv = math.sqrt(math.expm1(s * s))
        mean = gamma50_J_m2 * math.exp(s * s / 2)
        return {"cv": cv, "mean_J_m2": mean, "sd_J_m2": mean * cv, "quantiles_J_m2": q}
    mean = sd = cv = None
    if 0 < s < 1:
        mean = gamma50_J_m2 * math.pi * s / math.sin(math.pi * s)
        if s < 0.5:
            m2 = gamma50_J_m2 ** 2 * 2 * math.pi * s / math.sin(2 * math.pi * s)
            sd = math.sqrt(max(m2 - mean * mean, 0.0))
            cv = sd / mean
    elif s == 0:
        mean, sd, cv = gamma50_J_m2, 0.0, 0.0
    return {"cv": cv, "mean_J_m2": mean, "sd_J_m2": sd, "quantiles_J_m2": q}
