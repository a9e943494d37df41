"""The truncation detector: verdicts, the chosen estimator, and Gamma by Eq. 12.

:func:`detect` runs one impact, :func:`detect_impacts` several (Gamma per impact, the
paper's Gamma vs v trend).

Verdicts are decided before any number is reported:

1. ``all_detached``: no particle after, or no more than false detections alone would give:
   the after fields of an impact that removed everything still show a few resolved
   "particles" (dust, debris, a speck of noise), at an expected ``false_share`` per before
   particle on the same area (the default 0.002: the default pipeline's false resolved
   detections on near-empty fields, an upper bound). A Poisson test of the after count
   ``n_a`` against that expectation ``mu_0 = false_share n_before A_after / A_before`` at
   level ``alpha``: when ``P(N >= n_a | mu_0) > alpha`` the survivors cannot be told from
   false detections and no d_C is read from them. This is a count test, not a fixed share:
   at ``alpha = 0.01`` the fewest after particles taken for survivors are 3 of 100 before
   particles, 7 of 1000 (0.7 %; 2 expected) and 32 of 10000 (0.32 %). ``min_retention``
   adds an explicit floor on the overall retention (off by default).
2. ``no_truncation``: a likelihood-ratio test of the probit retention model
   (:mod:`katimage.dc.model`) against a size-independent retention does not reject at
   level ``alpha``: retention does not fall with size in the measured range. Eq. 12
   removes by size, so a size-independent retention is 1 (nothing detached) or 0 in
   truth; below an overall retention of 0.5 the verdict is ``all_detached`` (the few
   left, of any size, are false detections or stuck particles).
3. the estimator's own verdict (no crossing, a fit outside the range).
4. ``too_few_above``: fewer than ``min_above`` before particles lie above the estimate.

Warnings flag an after PSD that is not a truncated version of the before PSD: below
the cut the retention must not depend on size; a significant, sizeable slope there
points to a calibration (pixel size) or segmentation mismatch between the image sets.

Findings (:class:`katimage.verdict.Finding`) when a d_C is found but the data contradict
the model; each makes the status ``"warning"`` and names a fix (:func:`_model_findings`):

- ``retention_above_one``: a size class holds more particles per area after the impact
  than before, by more than its counting noise (one-sided binomial test of the after
  share of the class count against the area share, Bonferroni over the classes at
  level 0.001, and a ratio above 1.2). Retention is a probability: more particles after
  are specks, dust or a different segmentation (the issue-14 run: 8 x more "particles"
  after, from a threshold inside the noise).
- ``before_short``: fewer than ``min_above`` before particles lie above
  ``d_C exp(2 s)`` (s: the fitted log-spread of the retention curve, at least 0.05),
  where the fitted retention has fallen to Phi(-2) = 2 % of its plateau; the top of the
  retention curve is then not observed but extrapolated.
- ``interval_open``: the confidence interval of d_C is open on both sides. A one-sided
  interval is reported as one-sided (``interval_open = ["upper"]``), not as a finding.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from katimage.dc.base import Estimate, Estimator
from katimage.dc.model import fit_retention
from katimage.dc.result import STATUSES, DcResult, gamma_distribution
from katimage.dc.sample import DcData, Sample, match_fields, sample_from_table
from katimage.errors import ConfigError
from katimage.table import Table

__all__ = ["detect", "detect_impacts", "make_data", "resolve_estimator"]


def resolve_estimator(estimator: str | Mapping[str, Any] | Estimator) -> Estimator:
    """An :class:`Estimator` from a name, a ``{"use": name, **params}`` table or an instance."""
    if isinstance(estimator, Estimator):
        return estimator
    from katimage.registry import create

    est = create("estimator", estimator)
    if not isinstance(est, Estimator):
        raise ConfigError(f"estimator {est.name!r} does not subclass katimage.dc.Estimator")
    return est


def make_data(
    before: Table | Sample,
    after: Table | Sample,
    *,
    area_before_mm2: float | None = None,
    area_after_mm2: float | None = None,
    match: bool = False,
    match_tol_um: float | None = None,
    image_pairs: dict | None = None,
    after_name: str = "after",
) -> DcData:
    """Samples (and optionally the one-to-one match) from particle tables."""
    b = before if isinstance(before, Sample) else sample_from_table(before, area_mm2=area_before_mm2, name="before")
    a = after if isinstance(after, Sample) else sample_from_table(after, area_mm2=area_after_mm2, name=after_name)
    if match:
        return match_fields(b, a, tol_um=match_tol_um, image_pairs=image_pairs)
    return DcData(b, a)


def _gamma_interval(pair, d_c_um, interval_um, v_m_s, sigma_v_m_s, confidence):
    """Eq. 12 interval: exact in d_C (Gamma is linear in it), first order in v."""
    from scipy.special import ndtri

    from katimage.physics import gamma_dc_rel_uncertainty

    if interval_um is None:
        return None
    g = pair.gamma_from_dc(d_c_um * 1e-6, v_m_s)
    z = float(ndtri(0.5 + confidence / 2))
    out = []
    for side, sign in zip(interval_um, (-1, 1)):
        if side is None:
            out.append(None)
            continue
        rel = gamma_dc_rel_uncertainty(v_m_s, z * sigma_v_m_s, d_c_um * 1e-6, abs(side - d_c_um) * 1e-6)
        out.append(max(g * (1 + sign * rel), 0.0))
    return tuple(out)


def _subcut_slope(data: DcData, d_cut_um: float) -> dict | str:
    """Weighted logistic regression of set membership (or retention) on ln d below the cut.

    Returns the slope, its z score and the implied change over the sub-cut size span,
    or a string saying why there is no test (too few particles, a single size).
    """
    from scipy.optimize import minimize

    b = data.before
    if data.matched:
        x, w, y = np.log(b.d_um), b.weight, data.retained.astype(float)
    else:
        x = np.log(np.concatenate([b.d_um, data.after.d_um]))
        w = np.concatenate([b.weight, data.after.weight])
        y = np.concatenate([np.zeros(b.n), np.ones(data.after.n)])
    sel = x < math.log(d_cut_um)
    n1, n0 = int(np.sum(y[sel] == 1)), int(np.sum(y[sel] == 0))
    if n1 < 30 or n0 < 30:
        return "not enough particles below the cut"
    x, w, y = x[sel], w[sel], y[sel]
    xc = x - np.average(x, weights=w)
    if np.average(xc * xc, weights=w) < 1e-12:  # one size below the cut: no slope to estimate
        return "every particle below the cut has the same size: no slope to test"

    def nll(t):
        eta = t[0] + t[1] * xc
        return float(np.sum(w * (np.logaddexp(0, eta) - y * eta)))

    t = minimize(nll, [0.0, 0.0], method="BFGS").x
    p = 1 / (1 + np.exp(-(t[0] + t[1] * xc)))
    info = np.array([[np.sum(w * p * (1 - p)), np.sum(w * p * (1 - p) * xc)],
                     [np.sum(w * p * (1 - p) * xc), np.sum(w * p * (1 - p) * xc * xc)]])
    det = float(info[0, 0] * info[1, 1] - info[0, 1] ** 2)
    if not det > 1e-12 * max(float(info[0, 0] * info[1, 1]), 1e-300):  # p(1 - p) ~ 0: the fit separates the sets
        return "the before and after sets separate completely below the cut: no slope to test"
    se = math.sqrt(info[0, 0] / det)  # [info^-1]_11 of the 2 x 2 Fisher information
    span = float(np.quantile(x, 0.95) - np.quantile(x, 0.05))
    return {"slope": float(t[1]), "z": float(t[1] / se), "span_log": span,
            "change": math.expm1(abs(t[1]) * span), "d_max_um": d_cut_um}


def _verdict(data: DcData, *, alpha: float, min_retention: float, false_share: float) -> tuple[str, str, dict]:
    """Global verdicts (before any estimator): status, reason, diagnostics."""
    from scipy.special import chdtrc, pdtrc

    diag: dict = {}
    if data.before.n == 0:
        return "no_particles", "no usable (resolved, non-edge) particle before the impact", diag
    d_a, w_a = data.after_sizes()
    ratio = data.retention_ratio()
    diag["retention_overall"] = ratio
    if len(d_a) == 0 or ratio < min_retention:
        return ("all_detached",
                f"{len(d_a)} particle(s) after the impact, {100 * ratio:.3g} % of the before density "
                f"(< {100 * min_retention:g} %): everything detached", diag)
    area_ratio = 1.0 if data.matched else data.after.area_mm2 / data.before.area_mm2
    mu0 = false_share * data.before.n * area_ratio
    p_false = float(pdtrc(len(d_a) - 1, mu0)) if mu0 > 0 else 0.0  # P(N >= n_a) for N ~ Poisson(mu0)
    diag.update(false_expected=mu0, false_p=p_false)
    if p_false > alpha:
        return ("all_detached",
                f"{len(d_a)} particle(s) after the impact ({100 * ratio:.3g} % of the before density): no more than "
                f"false detections alone give ({mu0:.3g} expected at false_share = {false_share:g}; Poisson "
                f"p = {p_false:.3g} > {alpha:g}); image more area before and after, or set [dc] false_share "
                f"from the after fields' own false rate", diag)
    model, theta, nll = fit_retention(data)
    nll0, _ = model.nll_constant()
    lr = max(2.0 * (nll0 - nll), 0.0)
    p = float(chdtrc(2, lr))
    curve = model.curve(theta)
    diag.update(lr_stat=lr, lr_p=p, fit_d50_um=curve.d50_um, fit_s_log=curve.s, fit_plateau=curve.r0,
                fit_floor=curve.floor)
    if p > alpha and ratio < 0.5:
        # Eq. 12 removes by size: a retention that does not depend on size is 0 or 1 in truth
        # (all detached, or none); the few, size-independent particles left are false detections
        return ("all_detached",
                f"{len(d_a)} particle(s) after the impact ({100 * ratio:.3g} % of the before density) whose "
                f"retention does not fall with size (likelihood-ratio p = {p:.3g} > {alpha:g}): dust, debris or "
                f"stuck particles of an impact that removed everything in the measured range", diag)
    if p > alpha:
        return ("no_truncation",
                f"retention does not fall with size in the measured range "
                f"({data.before.d_um.min():.4g}-{data.before.d_um.max():.4g} um; likelihood-ratio p = {p:.3g} > {alpha:g})",
                diag)
    return "ok", "", diag


def detect(
    before: Table | Sample | DcData,
    after: Table | Sample | None = None,
    *,
    pair,
    v_m_s: float,
    sigma_v_m_s: float = 0.0,
    estimator: str | Mapping[str, Any] | Estimator = "survival_fit",
    area_before_mm2: float | None = None,
    area_after_mm2: float | None = None,
    match: bool = False,
    match_tol_um: float | None = None,
    confidence: float = 0.9,
    min_above: int = 10,
    alpha: float = 0.01,
    min_retention: float = 0.0,
    false_share: float = 0.002,
    seed: int | None = 0,
    label: str = "",
) -> DcResult:
    """Critical diameter and Gamma (Eq. 12) of one impact from the particles before and after.

    Parameters
    ----------
    before, after : Table or Sample
        Particle tables (``katimage measure`` schema) of the fields before and after the
        impact; or ``before`` a prepared :class:`DcData` and ``after`` None.
    pair : katimage.physics.ContactPair
        Particle and substrate materials.
    v_m_s : float
        Impact velocity [m/s]; ``sigma_v_m_s`` its standard uncertainty.
    estimator : str, dict or Estimator
        ``"survival_fit"`` (default), ``"removal_50"``, ``"largest_attached"`` or any
        registered estimator, optionally with parameters ``{"use": ..., ...}``.
    area_before_mm2, area_after_mm2 : float, optional
        Imaged areas [mm2]; default from the tables' image sizes (error if unknown).
    match : bool
        The after fields are the before fields: match particles one to one by position.
    match_tol_um : float, optional
        Matching distance (default 0.25 d).
    confidence : float
        Coverage of the intervals.
    min_above : int
        Fewest before particles above d_C for a located cut (else ``too_few_above``).
    alpha : float
        Level of the test for a size-dependent retention (else ``no_truncation``).
    min_retention : float
        Below this overall retention everything counts as detached (0: no floor; the
        count test of ``false_share`` decides).
    false_share : float
        Expected false detections in the after fields per before particle on the same
        area; an after count not above it at level ``alpha`` (Poisson) is ``all_detached``.
    seed : int or None
        Seed of the bootstrap.
    label : str
        Impact label carried into the result.

    Returns
    -------
    DcResult

    Examples
    --------
    >>> from katimage.physics import ContactPair, material
    >>> from katimage.dc import Sample, detect
    >>> import numpy as np
    >>> rng = np.random.default_rng(1)
    >>> d = rng.lognormal(np.log(40), 0.3, 1000)
    >>> b = Sample(d, np.ones_like(d), 10.0, name="before")
    >>> a = Sample(d[d < 47], np.ones(int((d < 47).sum())), 10.0, name="after")
    >>> r = detect(b, a, pair=ContactPair(material("316L"), material("UPVC")), v_m_s=1.4)
    >>> r.status, round(r.d_c_um)
    ('ok', 47)
    """
    if not 0 < confidence < 1:
        raise ConfigError(f"confidence = {confidence!r} must lie in (0, 1)")
    if not (math.isfinite(sigma_v_m_s) and sigma_v_m_s >= 0):
        raise ConfigError(f"sigma_v_m_s = {sigma_v_m_s!r} must be a finite number >= 0")
    from katimage._validate import positive

    positive("v_m_s", v_m_s)
    est_plugin = resolve_estimator(estimator)
    if isinstance(before, DcData):
        data = before
    else:
        if after is None:
            raise ConfigError("detect(before, after): the after particles are missing")
        data = make_data(before, after, area_before_mm2=area_before_mm2, area_after_mm2=area_after_mm2,
                         match=match, match_tol_um=match_tol_um, after_name=label or "after")
    warnings = [*data.before.notes, *data.after.notes, *data.notes]
    d_a, _ = data.after_sizes()
    base = dict(estimator=est_plugin.name, estimator_params=est_plugin.to_dict(), n_before=data.before.n,
                n_after=len(d_a), area_before_mm2=data.before.area_mm2, area_after_mm2=data.after.area_mm2,
                v_m_s=float(v_m_s), sigma_v_m_s=float(sigma_v_m_s), confidence=confidence, label=label)
    if not (math.isfinite(false_share) and false_share >= 0):
        raise ConfigError(f"false_share = {false_share!r} must be a finite number >= 0 (0 = no false detections)")
    status, reason, diag = _verdict(data, alpha=alpha, min_retention=min_retention, false_share=false_share)
    diag["matched"] = data.matched
    if data.matched:
        diag["n_unmatched_after"] = data.n_unmatched_after
    if data.before.n:
        diag["d_range_um"] = [float(data.before.d_um.min()), float(data.before.d_um.max())]
    est = Estimate(None)
    if status == "ok":
        est = est_plugin.estimate(data, confidence=confidence, rng=np.random.default_rng(seed))
        diag.update(est.diagnostics)
        warnings += est.warnings
        status, reason = est.status, est.reason
    if status == "ok":
        n_above = int(np.sum(data.before.d_um > est.d_c_um))
        diag["n_before_above_cut"] = n_above
        diag["n_after_above_cut"] = int(np.sum(d_a > est.d_c_um))
        if n_above < min_above:
            status = "too_few_above"
            reason = (f"only {n_above} particle(s) before the impact lie above the estimated cut "
                      f"({est.d_c_um:.4g} um; at least {min_above} needed)")
            diag["d_c_estimate_um"] = est.d_c_um
    _bounds(diag, status, data, d_a, pair, v_m_s, min_above)
    if status != "ok":
        return DcResult(status=status, reason=reason or STATUSES[status], d_c_um=None, d_c_interval_um=None,
                        gamma_J_m2=None, gamma_interval_J_m2=None, diagnostics=diag, warnings=warnings, **base)
    _mismatch_warnings(data, est, diag, warnings)
    findings = _model_findings(data, est, diag, min_above)
    gamma = pair.gamma_from_dc(est.d_c_um * 1e-6, v_m_s)
    status = "warning" if findings else "ok"
    reason = STATUSES[status] + (f" ({', '.join(f.code for f in findings)})" if findings else "")
    res = DcResult(status=status, reason=reason, d_c_um=est.d_c_um, d_c_interval_um=est.interval_um,
                   gamma_J_m2=gamma,
                   gamma_interval_J_m2=_gamma_interval(pair, est.d_c_um, est.interval_um, v_m_s, sigma_v_m_s, confidence),
                   diagnostics=diag, warnings=warnings, findings=findings, interval_open=_open_sides(est.interval_um),
                   curve=est.curve, **base)
    if est.spread_log is not None:
        link = diag.get("link", "probit")
        dist = gamma_distribution(gamma, est.spread_log, link)
        res.gamma_cv, res.gamma_mean_J_m2, res.gamma_sd_J_m2 = dist["cv"], dist["mean_J_m2"], dist["sd_J_m2"]
        res.gamma_quantiles_J_m2 = dist["quantiles_J_m2"]
        if est.spread_interval_log is not None:
            res.gamma_cv_interval = tuple(None if s is None else gamma_distribution(gamma, s, link)["cv"]
                                          for s in est.spread_interval_log)
    return res


def _bounds(diag, status, data, d_a, pair, v_m_s, min_above):
    """What a verdict still says about d_C and Gamma: a one-sided bound."""
    if status == "all_detached" and data.before.n:
        d = float(data.before.d_um.min())
        diag["d_c_upper_bound_um"] = d
        diag["gamma_upper_bound_J_m2"] = pair.gamma_from_dc(d * 1e-6, v_m_s)
    elif status in ("no_truncation", "too_few_above") and len(d_a):
        d = float(np.sort(d_a)[-min(min_above, len(d_a))])
        diag["d_c_lower_bound_um"] = d
        diag["gamma_lower_bound_J_m2"] = pair.gamma_from_dc(d * 1e-6, v_m_s)


def _excess_classes(data: DcData) -> list[tuple[float, float, float, float]]:
    """Size classes where the after density exceeds the before density beyond noise.

    Returns ``(lo_um, hi_um, ratio, p)`` per class that fails (see the module notes).
    """
    from scipy.stats import binom

    from katimage.psd import geometric_edges

    if data.matched:
        return []
    d_b, w_b = data.before.d_um, data.before.weight
    d_a, w_a = data.after_sizes()
    if not len(d_a) or not len(d_b):
        return []
    a_b, a_a = data.before.area_mm2, data.after.area_mm2
    edges = geometric_edges(np.concatenate([d_b, d_a]), n_per_decade=10)
    nb = np.histogram(d_b, edges, weights=w_b)[0]
    na = np.histogram(d_a, edges, weights=w_a)[0]
    tested = (nb + na) >= 5
    k = max(int(tested.sum()), 1)
    p0 = a_a / (a_a + a_b)
    out = []
    for i in np.flatnonzero(tested):
        n = int(round(nb[i] + na[i]))
        x = int(round(na[i]))
        p = float(binom.sf(x - 1, n, p0))
        ratio = (na[i] / a_a) / (nb[i] / a_b) if nb[i] > 0 else float("inf")
        if p < 1e-3 / k and ratio > 1.2:
            out.append((float(edges[i]), float(edges[i + 1]), float(ratio), p))
    return out


def _model_findings(data: DcData, est: Estimate, diag: dict, min_above: int) -> list:
    """Named verdicts on a located cut (module notes)."""
    from katimage.verdict import Finding

    out = []
    excess = _excess_classes(data)
    if excess:
        lo, hi = excess[0][0], excess[-1][1]
        worst = max(excess, key=lambda e: e[2])
        diag["retention_above_one"] = [{"lo_um": a, "hi_um": b, "ratio": r, "p": q} for a, b, r, q in excess]
        out.append(Finding(
            "warning", "retention_above_one",
            f"{len(excess)} size class(es) between {lo:.3g} and {hi:.3g} um hold more particles per area after the "
            f"impact than before (up to {worst[2]:.2g} x, p = {worst[3]:.1g}); retention cannot exceed 1",
            "the after fields contain specks or dust: check the threshold of the after images "
            "(use the before fields' threshold) and their overlays"))
    s = max(float(diag.get("fit_s_log") or 0.0), 0.05)
    d_top = est.d_c_um * math.exp(2.0 * s)
    n_top = int(np.sum(data.before.d_um > d_top))
    diag["n_before_above_transition"] = n_top
    if n_top < min_above:
        out.append(Finding(
            "warning", "before_short",
            f"only {n_top} before particle(s) lie above {d_top:.4g} um (d_C x exp(2 s), where retention has fallen "
            f"to 2 %); the before PSD does not reach well above d_C, the top of the retention curve is extrapolated",
            "measure more before fields, or use a faster impact so that d_C moves into the bulk of the PSD"))
    iv = est.interval_um
    if iv is None or (iv[0] is None and iv[1] is None):
        out.append(Finding(
            "warning", "interval_open",
            "the confidence interval of d_C is open on both sides: the data do not bound d_C",
            "measure more fields (before and after) or use a velocity that puts d_C inside the PSD"))
    return out


def _open_sides(interval) -> list:
    if interval is None:
        return ["lower", "upper"]
    return [side for side, v in zip(("lower", "upper"), interval) if v is None]


def _mismatch_warnings(data: DcData, est: Estimate, diag: dict, warnings: list) -> None:
    s = max(diag.get("fit_s_log", 0.0), 0.02)
    sub = _subcut_slope(data, est.d_c_um * math.exp(-2.5 * s))
    if isinstance(sub, str):
        diag["subcut_test"] = sub
        return
    diag["subcut_test"] = sub
    if abs(sub["z"]) > 3.5 and sub["change"] > 0.15:
        trend = "rises" if sub["slope"] > 0 else "falls"
        warnings.append(
            f"the after PSD is not a truncated version of the before PSD: below the cut (d < {sub['d_max_um']:.3g} um) "
            f"retention {trend} with size by {100 * sub['change']:.0f} % (z = {sub['z']:.1f}); a calibration "
            "(pixel size) or segmentation mismatch between the before and after images?"
        )
    plateau = diag.get("fit_plateau")
    if plateau is not None and data.matched and plateau < 0.8:
        warnings.append(f"only {100 * plateau:.0f} % of the small particles were found again after the impact "
                        "(matching tolerance, drift, or particles lost regardless of size?)")


def detect_impacts(
    before: Table | Sample,
    afters: Sequence[Table | Sample],
    *,
    pair,
    velocities_m_s: Sequence[float] | float,
    sigma_v_m_s: float | Sequence[float] = 0.0,
    labels: Sequence[str] | None = None,
    areas_after_mm2: Sequence[float | None] | None = None,
    area_before_mm2: float | None = None,
    **kwargs,
) -> list[DcResult]:
    """:func:`detect` for several impacts on the same before fields: Gamma per impact.

    Parameters
    ----------
    before : Table or Sample
    afters : sequence of Table or Sample
        One particle set per impact.
    velocities_m_s : float or sequence of float
        One velocity per impact (or one for all).
    sigma_v_m_s : float or sequence of float
    labels : sequence of str, optional
        Default ``impact1``, ``impact2``, ...
    areas_after_mm2 : sequence, optional
        Imaged area of each after set (None entries: from the image sizes).
    **kwargs
        Passed to :func:`detect` (estimator, match, confidence, ...).

    Returns
    -------
    list of DcResult
    """
    n = len(afters)
    vs = list(velocities_m_s) if np.ndim(velocities_m_s) else [velocities_m_s] * n
    svs = list(sigma_v_m_s) if np.ndim(sigma_v_m_s) else [sigma_v_m_s] * n
    labels = list(labels) if labels is not None else [f"impact{i + 1}" for i in range(n)]
    areas = list(areas_after_mm2) if areas_after_mm2 is not None else [None] * n
    for name, seq in (("velocities_m_s", vs), ("sigma_v_m_s", svs), ("labels", labels), ("areas_after_mm2", areas)):
        if len(seq) != n:
            raise ConfigError(f"{name} has {len(seq)} entries for {n} after sets")
    b = before if isinstance(before, Sample) else sample_from_table(before, area_mm2=area_before_mm2, name="before")
    return [detect(b, a, pair=pair, v_m_s=v, sigma_v_m_s=sv, area_after_mm2=ar, label=lab, **kwargs)
            for a, v, sv, lab, ar in zip(afters, vs, svs, labels, areas)]
