"""The ``--budget`` options of ``katimage dc`` and ``katimage gamma`` (uncertainty budgets of Gamma)."""

from __future__ import annotations

import argparse
import math


def _fraction(text: str) -> float:
    """argparse type: a relative uncertainty, finite, in [0, 1)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(v) and 0 <= v < 1):
        raise argparse.ArgumentTypeError(f"{text!r} must be a relative uncertainty in [0, 1), e.g. 0.007 for 0.7 %")
    return v


def add_budget_args(p: argparse.ArgumentParser, *, standalone: bool = False) -> None:
    """The budget options; ``standalone`` (katimage gamma) adds --confidence, --px-um and --seed."""
    g = p.add_argument_group("uncertainty budget (GUM first order + Monte Carlo check)")
    g.add_argument("--budget", action="store_true",
                   help="propagate every declared uncertainty (d_C statistics, pixel size, sizing bias, velocity, "
                        "materials) into Gamma: print the table; the interval becomes the expanded one")
    g.add_argument("--u-px-rel", type=_fraction, metavar="REL",
                   help="relative standard uncertainty of the pixel size (a stage micrometer: 0.005-0.01)")
    g.add_argument("--u-sizing-rel", type=_fraction, metavar="REL",
                   help="relative uncertainty of the diameters from sizing bias (default: the project's accuracy "
                        "table at the particles' px/d, docs/accuracy_vs_time.md)")
    g.add_argument("--mc-draws", type=int, default=20000, metavar="N", help="Monte Carlo draws of the check (default 20000)")
    if standalone:
        g.add_argument("--px-um", type=float, metavar="UM", help="pixel size of the images [um/px]: sets the px/d at "
                                                                   "which the sizing bias is read")
        g.add_argument("--confidence", type=float, default=0.9, help="coverage of the expanded interval (default 0.9)")
        g.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")


def gamma_budgets(args: argparse.Namespace, pair, out: dict) -> None:
    """``katimage gamma --budget``: add the Eq. 12 and/or Eq. 14 budgets to ``out``."""
    if not getattr(args, "budget", False):
        return
    from katimage.errors import ConfigError
    from katimage.physics.uncertainty import eq12_budget, eq14_single_budget, sizing_uncertainty_rel

    if not 0 < args.confidence < 1:
        raise ConfigError(f"--confidence = {args.confidence!r} must lie in (0, 1), e.g. 0.9")
    if args.px_um is not None and not (math.isfinite(args.px_um) and args.px_um > 0):
        raise ConfigError(f"--px-um = {args.px_um!r} must be a finite number > 0 (um per pixel)")
    n_mc = max(args.mc_draws, 0)
    if "gamma_J_m2" in out:
        u_s = args.u_sizing_rel
        if u_s is None and args.px_um is not None:
            u_s = sizing_uncertainty_rel(args.dc_um / args.px_um)
        b = eq12_budget(pair, d_c_um=args.dc_um, u_d_c_um=args.sigma_dc_um, v_m_s=out["v_m_s"],
                        u_v_m_s=args.sigma_velocity, u_px_rel=args.u_px_rel, u_sizing_rel=u_s,
                        d_c_source="--sigma-dc-um", confidence=args.confidence, n_mc=n_mc,
                        seed=args.seed).to_dict()
        k = b["k"]
        g, e = out["gamma_J_m2"], out["gamma_err_J_m2"]
        out.update(budget=b.pop("budget"), uncertainty=b, gamma_interval_J_m2=b["interval_J_m2"],
                   gamma_interval_stat_J_m2=[max(g - k * e, 0.0), g + k * e])
    if "gamma_a0_J_m2" in out:
        b = eq14_single_budget(pair, a0_um=args.a0_um, u_a0_um=args.sigma_a0_um, d_um=args.diameter_um,
                               u_d_um=args.sigma_diameter_um, u_px_rel=args.u_px_rel, confidence=args.confidence,
                               n_mc=n_mc, seed=args.seed).to_dict()
        k = b["k"]
        g, e = out["gamma_a0_J_m2"], out["gamma_a0_err_J_m2"]
        out.update(budget_a0=b.pop("budget"), uncertainty_a0=b, gamma_a0_interval_J_m2=b["interval_J_m2"],
                   gamma_a0_interval_stat_J_m2=[max(g - k * e, 0.0), g + k * e])


def print_gamma_budgets(out: dict) -> None:
    from katimage.physics.uncertainty import format_budget

    for key, unc in (("budget", "uncertainty"), ("budget_a0", "uncertainty_a0")):
        if out.get(key):
            print(format_budget({**out[unc], "budget": out[key]}, indent=""))


def attach_dc_budgets(args: argparse.Namespace, results, before_table, pair) -> None:
    """Attach the Eq. 12 budget to every ok result when ``--budget`` was given."""
    if not getattr(args, "budget", False):
        return
    from katimage.dc.budget import attach_budget, px_per_d_near

    d = before_table["d_um"] if "d_um" in before_table else None
    px = before_table["px_um"] if "px_um" in before_table else None
    for r in results:
        if r.ok:
            attach_budget(r, pair, u_px_rel=args.u_px_rel, u_sizing_rel=args.u_sizing_rel,
                          px_per_d=px_per_d_near(d, px, r.d_c_um), n_mc=max(args.mc_draws, 0), seed=args.seed)


def combined_of(results) -> dict | None:
    """The combined Gamma of several budgeted impacts (:func:`katimage.dc.combine.combine`), or None."""
    from katimage.dc.combine import combine, measurement_from_row

    ms = [m for m in (measurement_from_row({"name": r.label, "gamma_J_m2": r.gamma_J_m2, "budget": r.budget,
                                            "velocity_m_s": r.v_m_s}) for r in results if r.ok) if m is not None]
    if len(ms) < 2:
        return None
    return combine(ms, confidence=results[0].confidence).to_dict()


def print_combined(c: dict) -> None:
    print(f"combined Gamma of {c['n']} impacts = {c['gamma_J_m2']:.4g} J/m2 [{c['interval_J_m2'][0]:.4g}, "
          f"{c['interval_J_m2'][1]:.4g}] ({100 * c['confidence']:.0f} %), chi2 = {c['chi2']:.3g} for {c['dof']} dof, "
          f"p = {c['p_value']:.2g}, Birge ratio {c['birge_ratio']:.3g}: {c['status']}")
    for f in c["findings"]:
        print(f"  {f['severity']} [{f['code']}]: {f['message']}; fix: {f['fix']}")
