"""The batch's uncertainty budgets and consistency checks (issue 19).

- :func:`impact_budget`: the Eq. 12 budget of one impact's result, with the px/d of the
  reference set's particles near d_C and the experiment's ``[calibration] u_px_rel``.
- :func:`ricm_budget`: the Eq. 14 budget of the RICM mean (statistics of the contacts,
  pixel size, materials).
- :func:`consistency_section`: the combined Gamma of the impacts (weighted mean, chi2 /
  Birge ratio, verdict), RICM against KAT, and the figure of Gamma per velocity and route;
  the ``consistency`` part of report.json.
- :func:`html_section`: that part of report.html (budget tables, combined Gamma).
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

__all__ = ["impact_budget", "ricm_budget", "consistency_section", "html_section"]

#: Monte Carlo draws of the batch's budgets (a check of the first-order result)
N_MC = 20_000


def impact_budget(exp, res, reference_table, seed: int) -> None:
    """Attach the Eq. 12 budget to one impact's DcResult (in place)."""
    from katimage.dc.budget import attach_budget, px_per_d_near

    if not res.ok:
        return
    t = reference_table
    d = t["d_um"] if len(t) and "d_um" in t else None
    px = t["px_um"] if len(t) and "px_um" in t else None
    if d is not None and "flag" in t:
        keep = t["flag"] == "accepted"
        d, px = d[keep], (None if px is None else px[keep])
    attach_budget(res, exp.pair, u_px_rel=exp.u_px_rel, px_per_d=px_per_d_near(d, px, res.d_c_um),
                  n_mc=N_MC, seed=seed, calibration_key="kat")


def ricm_budget(exp, ricm: dict, R_um: float | None, seed: int, *, own_calibration: bool = False) -> None:
    """Add the Eq. 14 budget of the RICM mean to the ``ricm`` summary (in place).

    The statistics enter as the standard error of the mean of the per-contact Gamma
    (sd / sqrt(n)); pixel size and materials through Eq. 14 at the mean a0. Gamma is a
    power law of a0, R and K, so the relative sensitivities do not depend on the
    reference contact chosen. ``own_calibration``: the RICM images have their own pixel
    size (``[ricm] px_um``), so their calibration error is independent of the KAT images'.
    """
    from katimage.physics.uncertainty import eq14_budget

    if not ricm or ricm.get("gamma_mean_J_m2") is None or not ricm.get("gamma_sd_J_m2") or ricm.get("n", 0) < 2:
        return
    a0 = ricm.get("a0_mean_um")
    if not a0:
        return
    R = R_um if R_um else 10.0 * a0  # any R: the relative sensitivities do not depend on it
    b = eq14_budget(exp.pair, gamma_J_m2=ricm["gamma_mean_J_m2"], u_stat_J_m2=ricm["gamma_sd_J_m2"] / ricm["n"] ** 0.5,
                    a0_um=a0, R_um=R, u_px_rel=exp.u_px_rel, confidence=0.9, n_mc=N_MC, seed=seed,
                    calibration_key="ricm" if own_calibration else "kat").to_dict()
    ricm["budget"] = b.pop("budget")
    ricm["uncertainty"] = b
    ricm["gamma_expanded_interval_J_m2"] = b["interval_J_m2"]


def consistency_section(impacts: list[dict], ricm: dict | None, out_dir: Path, figures: dict,
                        truth_J_m2: float | None = None) -> dict[str, Any]:
    """Combined Gamma of the primary estimator's impacts, RICM vs KAT, and the figure.

    Returns
    -------
    dict
        ``combined`` (:meth:`katimage.dc.combine.Combined.to_dict`, or None with fewer
        than one budgeted impact), ``routes`` (:func:`katimage.dc.combine.compare_routes`
        or None), ``findings`` (all verdicts), ``note``.
    """
    from katimage.batch.figures import plot_gamma_routes
    from katimage.dc.combine import Measurement, combine, compare_routes, measurement_from_row

    kat = [m for m in (measurement_from_row(r) for r in impacts if r.get("primary")) if m is not None]
    out: dict[str, Any] = {"combined": None, "routes": None, "findings": [],
                           "note": "impacts of the primary estimator with a budget; material, pixel-size and "
                                   "sizing contributions are correlated between impacts"}
    comb = None
    if kat:
        comb = combine(kat, confidence=0.9, what="impacts")
        out["combined"] = comb.to_dict()
        out["findings"] += out["combined"]["findings"]
    r = None
    if ricm and ricm.get("budget") and kat:
        r = Measurement("RICM", "RICM", float(ricm["gamma_mean_J_m2"]), tuple(ricm["budget"]))
        out["routes"] = compare_routes(kat, r, confidence=0.9)
        out["findings"] += out["routes"]["findings"]
    if kat and plot_gamma_routes([r_ for r_ in impacts if r_.get("primary")], ricm, out["combined"],
                                 out_dir / "figures" / "gamma_routes.png", truth_J_m2=truth_J_m2):
        figures["gamma_routes"] = "figures/gamma_routes.png"
    return out


def _f(v, digits: int = 4) -> str:
    if v is None:
        return "&mdash;"
    if isinstance(v, float):
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def _iv(iv) -> str:
    return "&mdash;" if not iv else f"[{_f(iv[0])}, {_f(iv[1])}]"


def _budget_html(title: str, budget: list, unc: dict) -> str:
    from katimage.physics.uncertainty import budget_table

    rows = budget_table({**unc, "budget": budget})
    head = "".join(f"<th>{t}</th>" for t in ("input", "value", "u", "sensitivity", "u_i(Gamma) [J/m2]", "share", "source"))
    body = "".join(
        f"<tr><td>{html.escape(r['label'])}{(' [' + html.escape(r['unit']) + ']') if r['unit'] not in ('', '1') else ''}</td>"
        f"<td>{_f(r['value'])}</td><td>{_f(r['u'], 3)}</td><td>{_f(r['sensitivity'])}</td>"
        f"<td>{_f(r['contribution_J_m2'], 3)}</td><td>{r['share_percent']:.1f} %</td><td>{html.escape(r['source'])}</td></tr>"
        for r in rows)
    mc = unc.get("monte_carlo") or {}
    mc_line = (f" Monte Carlo (GUM-S1, {mc['n']} draws): u = {_f(mc['u_J_m2'])} J/m2, {100 * mc['rel_diff_u']:+.1f} % "
               f"against first order (tolerance {100 * mc['tolerance']:.0f} %), interval {_iv(mc['interval_J_m2'])} J/m2."
               if mc else "")
    notes = "".join(f"<li class='warn'>{html.escape(n)}</li>" for n in unc.get("notes", []))
    return (f"<h3>{html.escape(title)}</h3><table><tr>{head}</tr>{body}</table>"
            f"<p>Dominant term: <b>{html.escape(unc['dominant'])}</b>.{mc_line}</p>" + (f"<ul>{notes}</ul>" if notes else ""))


def html_section(report: dict[str, Any]) -> str:
    """The budgets and the consistency checks as HTML (empty when there is nothing)."""
    parts = []
    rows = [r for r in report.get("impacts", []) if r.get("primary") and r.get("budget")]
    ricm = report.get("ricm") or {}
    cons = report.get("consistency") or {}
    if not rows and not ricm.get("budget") and not cons.get("combined"):
        return ""
    parts.append("<h2>Uncertainty budget and consistency</h2>")
    for r in rows:
        parts.append(_budget_html(
            f"impact {r['name']} (v = {_f(r['velocity_m_s'])} m/s): Gamma = {_f(r['gamma_J_m2'])} J/m2, "
            f"90 % expanded interval {_iv(r['gamma_interval_J_m2'])} J/m2 (d_C statistics only: "
            f"{_iv(r.get('gamma_interval_stat_J_m2'))})", r["budget"], r["uncertainty"]))
    if ricm.get("budget"):
        parts.append(_budget_html(f"RICM (Eq. 14): mean Gamma = {_f(ricm['gamma_mean_J_m2'])} J/m2, 90 % expanded "
                                  f"interval {_iv(ricm['gamma_expanded_interval_J_m2'])} J/m2", ricm["budget"],
                                  ricm["uncertainty"]))
    c = cons.get("combined")
    if c:
        test = (f"chi2 = {_f(c['chi2'], 3)} for {c['dof']} degree(s) of freedom, p = {_f(c['p_value'], 2)}, "
                f"Birge ratio {_f(c['birge_ratio'], 3)}" if c["dof"] > 0 else "one impact: no heterogeneity test")
        parts.append(f"<h3>Combined Gamma of the impacts</h3><p><b>Gamma = {_f(c['gamma_J_m2'])} J/m2</b>, "
                     f"u = {_f(c['u_J_m2'], 3)} J/m2, {100 * c['confidence']:.0f} % interval {_iv(c['interval_J_m2'])} J/m2 "
                     f"(weighted mean of {c['n']} impact(s), correlated material/calibration terms included); {test}. "
                     f"Status: <b class='{'ok' if c['status'] == 'ok' else 'warn'}'>{c['status']}</b>.</p>")
    rt = cons.get("routes")
    if rt:
        parts.append(f"<h3>RICM against KAT</h3><p>RICM {_f(rt['ricm_J_m2'])} J/m2, KAT {_f(rt['kat_J_m2'])} J/m2: "
                     f"difference {_f(rt['difference_J_m2'], 3)} +/- {_f(rt['u_difference_J_m2'], 3)} J/m2, "
                     f"z = {_f(rt['z'], 3)}, p = {_f(rt['p_value'], 2)}. Status: "
                     f"<b class='{'ok' if rt['status'] == 'ok' else 'warn'}'>{rt['status']}</b>.</p>")
    for f in cons.get("findings", []):
        parts.append(f"<p class='warn'>{html.escape(f['severity'])} [{html.escape(f['code'])}]: "
                     f"{html.escape(f['message'])}; fix: {html.escape(f['fix'])}</p>")
    return "".join(parts)
