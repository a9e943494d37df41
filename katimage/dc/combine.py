"""Consistency of several Gamma values of one pair: impacts with each other, RICM with KAT.

Each value carries its uncertainty budget (:mod:`katimage.physics.uncertainty`). Inputs
with the same ``correlation_key`` in two budgets are the same quantity (a material
constant, one calibration, the sizing pipeline): their contributions are fully correlated
between the two values. :func:`combine` forms the covariance matrix from the budgets and
computes

- the generalised least-squares (weighted) mean and its standard uncertainty,
- the heterogeneity test: ``chi2 = r^T V^-1 r`` with ``n - 1`` degrees of freedom, its
  p value and the Birge ratio ``sqrt(chi2 / (n - 1))``,
- a named verdict (:class:`katimage.verdict.Finding` ``gamma_inconsistent``) when the
  values disagree beyond their uncertainties (p < ``alpha``). The combined interval is
  then widened by the Birge ratio (the Particle Data Group's scale factor) and says so.

Correlated contributions are relative (Gamma is a power law of every input), so they are
scaled with the fitted mean rather than with each value (iterated), which avoids the
bias of a GLS mean under multiplicative correlated errors (Peelle's pertinent puzzle).

:func:`compare_routes` tests the RICM value (Eq. 14) against the combined KAT value
(Eq. 12) the same way: z of their difference with the full covariance. The two routes
are not averaged: their shared material inputs enter with different exponents (K^(2/5)
in Eq. 12, K in Eq. 14), and a GLS mean of the two can fall outside both values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from katimage.errors import InputError
from katimage.verdict import Finding, as_dict

__all__ = ["Measurement", "Combined", "combine", "compare_routes", "measurement_from_row"]


@dataclass(frozen=True)
class Measurement:
    """One Gamma with its budget.

    Parameters
    ----------
    label : str
        Impact name, or "RICM".
    route : str
        ``"KAT"`` (Eq. 12) or ``"RICM"`` (Eq. 14).
    gamma_J_m2 : float
    budget : sequence of dict
        Budget rows with ``contribution_J_m2`` and ``correlation_key``.
    v_m_s : float or None
        Impact velocity (KAT).
    """

    label: str
    route: str
    gamma_J_m2: float
    budget: tuple
    v_m_s: float | None = None

    @property
    def u_J_m2(self) -> float:
        return math.sqrt(sum(float(e["contribution_J_m2"]) ** 2 for e in self.budget))


def measurement_from_row(row: dict, route: str = "KAT") -> Measurement | None:
    """A Measurement from a report row (``gamma_J_m2`` and ``budget``), or None without a budget."""
    if row.get("gamma_J_m2") is None or not row.get("budget"):
        return None
    return Measurement(str(row.get("name") or row.get("label") or route), route, float(row["gamma_J_m2"]),
                       tuple(row["budget"]), row.get("velocity_m_s", row.get("v_m_s")))


@dataclass
class Combined:
    """The combined Gamma and the verdict of the heterogeneity test."""

    gamma_J_m2: float
    u_J_m2: float
    interval_J_m2: tuple
    confidence: float
    n: int
    chi2: float
    dof: int
    p_value: float
    birge_ratio: float
    scaled: bool
    weights: list
    labels: list
    findings: list = field(default_factory=list)

    @property
    def status(self) -> str:
        from katimage.verdict import worst_status

        return worst_status(self.findings)

    def to_dict(self) -> dict:
        return {"gamma_J_m2": self.gamma_J_m2, "u_J_m2": self.u_J_m2, "interval_J_m2": list(self.interval_J_m2),
                "confidence": self.confidence, "n": self.n, "chi2": self.chi2, "dof": self.dof, "p_value": self.p_value,
                "birge_ratio": self.birge_ratio, "interval_scaled_by_birge_ratio": self.scaled,
                "weights": dict(zip(self.labels, self.weights)), "status": self.status,
                "findings": [as_dict(f) for f in self.findings]}


def _split(ms: Sequence[Measurement]):
    """Per measurement: own variance, and the relative shared contribution per key."""
    keys_count: dict = {}
    for m in ms:
        for k in {e.get("correlation_key") for e in m.budget if e.get("correlation_key")}:
            keys_count[k] = keys_count.get(k, 0) + 1
    own, shared = [], []
    for m in ms:
        o, s = 0.0, {}
        for e in m.budget:
            c = float(e["contribution_J_m2"])
            k = e.get("correlation_key")
            if k and keys_count.get(k, 0) > 1:
                s[k] = s.get(k, 0.0) + c / m.gamma_J_m2
            else:
                o += c * c
        own.append(o)
        shared.append(s)
    return np.array(own), shared


def _covariance(own, shared, scale) -> np.ndarray:
    n = len(own)
    V = np.diag(own.astype(float))
    for i in range(n):
        for j in range(n):
            common = set(shared[i]) & set(shared[j])
            V[i, j] += sum(shared[i][k] * shared[j][k] for k in common) * scale[i] * scale[j]
    return V


def _gls(y, own, shared, n_iter: int = 10):
    mean = float(np.mean(y))
    for _ in range(n_iter):
        V = _covariance(own, shared, np.full(len(y), mean))
        Vi = np.linalg.inv(V)
        one = np.ones(len(y))
        var = 1.0 / float(one @ Vi @ one)
        w = var * (Vi @ one)
        new = float(w @ y)
        if abs(new - mean) <= 1e-12 * abs(mean):
            mean = new
            break
        mean = new
    V = _covariance(own, shared, np.full(len(y), mean))
    Vi = np.linalg.inv(V)
    one = np.ones(len(y))
    var = 1.0 / float(one @ Vi @ one)
    w = var * (Vi @ one)
    return float(w @ y), var, w, V, Vi


def combine(measurements: Sequence[Measurement], *, confidence: float = 0.9, alpha: float = 0.01,
            what: str = "impacts") -> Combined:
    """Weighted (GLS) mean of several Gamma values with a chi2 / Birge-ratio test.

    Parameters
    ----------
    measurements : sequence of Measurement
        At least one; every one with a positive combined uncertainty.
    confidence : float
        Coverage of the combined interval (normal coverage factor).
    alpha : float
        Level of the heterogeneity test: p < alpha is the ``gamma_inconsistent`` verdict.
    what : str
        Word for the values in messages ("impacts", "routes").

    Returns
    -------
    Combined
    """
    from scipy.special import chdtrc, ndtri

    ms = list(measurements)
    if not ms:
        raise InputError("combine: no Gamma value to combine")
    if not 0 < confidence < 1:
        raise InputError(f"confidence = {confidence!r} must lie in (0, 1)")
    for m in ms:
        if not (m.gamma_J_m2 > 0 and m.u_J_m2 > 0):
            raise InputError(f"combine: {m.label} has Gamma {m.gamma_J_m2!r} and u {m.u_J_m2!r}; both must be > 0")
    y = np.array([m.gamma_J_m2 for m in ms])
    own, shared = _split(ms)
    mean, var, w, V, Vi = _gls(y, own, shared)
    r = y - mean
    n = len(ms)
    dof = n - 1
    chi2 = float(r @ Vi @ r) if n > 1 else 0.0
    p = float(chdtrc(dof, chi2)) if dof > 0 else 1.0
    birge = math.sqrt(chi2 / dof) if dof > 0 else float("nan")
    k = float(ndtri(0.5 + confidence / 2.0))
    u = math.sqrt(var)
    findings, scaled = [], False
    labels = [m.label for m in ms]
    if dof > 0 and p < alpha:
        scaled = birge > 1
        detail = ", ".join(f"{m.label} {m.gamma_J_m2:.4g} +/- {m.u_J_m2:.2g}" for m in ms)
        findings.append(Finding(
            "warning", "gamma_inconsistent",
            f"the {what} disagree beyond their uncertainties ({detail} J/m2): chi2 = {chi2:.3g} for {dof} "
            f"degree(s) of freedom, p = {p:.2g}, Birge ratio {birge:.3g}; the combined interval is widened by it",
            "a real velocity dependence of Gamma (the paper's Fig. 11 trend), a d_C that is not a cut, or a "
            "calibration/material error affecting one value: report the values separately until it is explained"))
    u_int = u * (birge if scaled else 1.0)
    return Combined(mean, u, (max(mean - k * u_int, 0.0), mean + k * u_int), confidence, n, chi2, dof, p, birge,
                    scaled, [float(x) for x in w], labels, findings)


def compare_routes(kat: Sequence[Measurement], ricm: Measurement, *, confidence: float = 0.9,
                   alpha: float = 0.01) -> dict:
    """RICM (Eq. 14) against the combined KAT value (Eq. 12), with the full covariance.

    Returns
    -------
    dict
        ``kat_J_m2``, ``ricm_J_m2``, ``difference_J_m2``, ``u_difference_J_m2``, ``z``,
        ``p_value`` and ``findings`` (``routes_inconsistent`` when p < alpha).
    """
    from scipy.special import ndtr

    ms = [*kat, ricm]
    y = np.array([m.gamma_J_m2 for m in ms])
    own, shared = _split(ms)
    _, _, w_kat, _, _ = _gls(y[:-1], own[:-1], shared[:-1]) if len(kat) > 1 else (None, None, np.ones(1), None, None)
    g_kat = float(w_kat @ y[:-1])
    V = _covariance(own, shared, np.array([g_kat] * len(kat) + [ricm.gamma_J_m2]))
    a = np.append(w_kat, -1.0)  # D = sum w_i G_i - G_ricm
    var_d = float(a @ V @ a)
    d = g_kat - ricm.gamma_J_m2
    z = d / math.sqrt(var_d)
    p = float(2.0 * ndtr(-abs(z)))
    findings = []
    if p < alpha:
        findings.append(Finding(
            "warning", "routes_inconsistent",
            f"RICM (Eq. 14) gives {ricm.gamma_J_m2:.4g} J/m2 and KAT (Eq. 12) {g_kat:.4g} J/m2: the difference "
            f"{d:+.3g} J/m2 is {abs(z):.2f} standard uncertainties (p = {p:.2g})",
            "check the RICM contact radii (a0 is cubed in Eq. 14) and the d_C cut; the routes measure the same Gamma "
            "only for the same surfaces and contact history"))
    return {"kat_J_m2": g_kat, "ricm_J_m2": ricm.gamma_J_m2, "difference_J_m2": d, "u_difference_J_m2": math.sqrt(var_d),
            "z": z, "p_value": p, "status": "warning" if findings else "ok", "findings": [as_dict(f) for f in findings]}
