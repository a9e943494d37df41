"""``katimage dc``: critical diameter and Gamma from particle CSVs before and after impacts."""

from __future__ import annotations

import argparse
from dataclasses import replace

from katimage.cli._budget import add_budget_args, attach_dc_budgets, combined_of, print_combined
from katimage.cli._common import add_material_args, materials_from_args, physical_float, print_json, whole_number


def add_parser(sub) -> None:
    p = sub.add_parser(
        "dc",
        help="critical diameter d_C from particle CSVs before and after -> Gamma (Eq. 12)",
        description=(
            "Compare the particles before and after one or more impacts (CSVs as 'katimage measure' "
            "writes them) in number density per mm2 and size class; find the critical diameter d_C "
            "with a confidence interval, or say why there is none (no truncation, everything "
            "detached, too few particles above the cut); Gamma by Eq. 12 with its interval."
        ),
        epilog="example: katimage dc before.csv after.csv --velocity 1.4 --particle 316L --substrate UPVC --json",
    )
    p.add_argument("before", metavar="BEFORE.csv", help="particles before the impact")
    p.add_argument("after", metavar="AFTER.csv", nargs="+", help="particles after the impact (one CSV per impact)")
    p.add_argument("--velocity", "--velocity-m-s", dest="v_m_s", type=physical_float("v_m_s"), nargs="+", required=True,
                   metavar="M_S", help="impact velocity [m/s] (one for all, or one per AFTER.csv)")
    p.add_argument("--sigma-velocity", type=float, default=0.0, metavar="M_S", help="standard uncertainty of v [m/s]")
    p.add_argument("--estimator", default="survival_fit", metavar="NAME",
                   help="survival_fit (default), removal_50, largest_attached, or a plugin ('katimage plugins')")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="estimator parameter (repeatable), e.g. --param k=3")
    p.add_argument("--area-before-mm2", type=physical_float("area_mm2"), metavar="MM2",
                   help="imaged area before [mm2] (default: from BEFORE.images.csv beside the CSV, which "
                        "'katimage measure' writes, else from the CSV's image-size columns)")
    p.add_argument("--area-after-mm2", type=physical_float("area_mm2"), nargs="+", metavar="MM2",
                   help="imaged area after [mm2] (one for all, or one per AFTER.csv)")
    p.add_argument("--match", action="store_true", help="the after fields are the before fields: match particles by position")
    p.add_argument("--match-tol-um", type=physical_float("d_um"), metavar="UM", help="matching distance [um] (default 0.25 d)")
    p.add_argument("--confidence", type=float, default=0.9, help="coverage of the intervals (default 0.9)")
    p.add_argument("--min-above", type=whole_number(1), default=10, metavar="N",
                   help="fewest particles above d_C for a located cut (default 10)")
    p.add_argument("--seed", type=whole_number(0), default=0, help="bootstrap seed (default 0)")
    add_material_args(p)
    add_budget_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object (a list under 'impacts' for several)")
    p.add_argument("--plot", metavar="OUT.png", help="write the Q0/Q3 + retention figure (several impacts: OUT_1.png, ...)")
    p.set_defaults(func=run)


def _parse_params(items: list[str]) -> dict:
    from katimage.errors import ConfigError, KatimageError
    from katimage.tomlio import loads_toml

    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--param {item!r}: expected KEY=VALUE, e.g. --param k=3")
        key, value = item.split("=", 1)
        try:
            out[key.strip()] = loads_toml(f"v = {value.strip()}", where=f"--param {item}")["v"]
        except KatimageError:  # a bare word: a string value
            out[key.strip()] = value.strip()
    return out


def _per_impact(values, n: int, flag: str) -> list:
    from katimage.errors import ConfigError

    if values is None:
        return [None] * n
    if len(values) == 1:
        return list(values) * n
    if len(values) != n:
        raise ConfigError(f"{flag}: {len(values)} values for {n} AFTER.csv files (give one, or one per file)")
    return list(values)


def _sample(path: str, table, area_mm2, name: str):
    """A Sample with its area: given, else the images sidecar, else the particle rows (with a warning)."""
    from katimage.dc.sample import area_from_images_csv, sample_from_table
    from katimage.table import images_sidecar_path

    if area_mm2 is not None:
        return sample_from_table(table, area_mm2=area_mm2, name=name)
    side = images_sidecar_path(path)
    if side.is_file():
        area, counts = area_from_images_csv(side)
        s = sample_from_table(table, area_mm2=area, name=name, area_source=f"{side.name}")
        if counts["failed"]:
            s = replace(s, notes=(*s.notes, f"{name}: {counts['failed']} image(s) in {side.name} failed and are not "
                                            "counted in the area"))
        return s
    s = sample_from_table(table, name=name)
    flag = "--area-before-mm2" if name == "before" else "--area-after-mm2"
    return replace(s, notes=(*s.notes, f"{name}: no {side.name} beside {path}: the area comes from the images that "
                                       f"have particle rows; images without particles cannot be counted (density "
                                       f"too high if there were any); give {flag}"))


def compute(args: argparse.Namespace) -> tuple:
    """(list of DcResult, one per impact; the before Sample; the after Samples)."""
    from katimage.dc import detect_impacts
    from katimage.errors import ConfigError
    from katimage.table import check_column, read_csv

    from katimage._validate import PHYSICAL_RANGES

    v_max = PHYSICAL_RANGES["v_m_s"][1]
    if not (0 <= args.sigma_velocity <= v_max):
        raise ConfigError(f"--sigma-velocity = {args.sigma_velocity!r} must be a number in [0, {v_max:g}] m/s")
    if not 0 < args.confidence < 1:
        raise ConfigError(f"--confidence = {args.confidence!r} must lie in (0, 1), e.g. 0.9")
    pair = materials_from_args(args)
    n = len(args.after)
    velocities = _per_impact(args.v_m_s, n, "--velocity")
    areas = _per_impact(args.area_after_mm2, n, "--area-after-mm2")
    estimator = {"use": args.estimator, **_parse_params(args.param)}
    before = read_csv(args.before, required=("d_um",))
    afters = [read_csv(path, required=("d_um",)) for path in args.after]
    for path, t in zip([args.before, *args.after], [before, *afters]):
        check_column(t, path, "d_um")
        check_column(t, path, "ml_weight", low_open=False)
    labels = [str(p) for p in args.after] if n > 1 else [""]
    s_before = _sample(args.before, before, args.area_before_mm2, "before")
    s_afters = [_sample(path, t, ar, lab or "after") for path, t, ar, lab in zip(args.after, afters, areas, labels)]
    results = detect_impacts(s_before, s_afters, pair=pair, velocities_m_s=velocities, sigma_v_m_s=args.sigma_velocity,
                             labels=labels, estimator=estimator, match=args.match, match_tol_um=args.match_tol_um,
                             confidence=args.confidence, min_above=args.min_above, seed=args.seed)
    attach_dc_budgets(args, results, before, pair)
    return results, s_before, s_afters


def _fmt_iv(iv, unit: str) -> str:
    if not iv:
        return ""
    lo, hi = ("-inf" if iv[0] is None else f"{iv[0]:.4g}"), ("inf" if iv[1] is None else f"{iv[1]:.4g}")
    return f" [{lo}, {hi}] {unit}"


def run(args: argparse.Namespace) -> int:
    if args.plot:
        from katimage.imageio import check_writable

        check_writable(args.plot)  # before any work
    results, before, afters = compute(args)
    if args.plot:
        from pathlib import Path

        from katimage.dc import plot_dc

        out = Path(args.plot)
        for i, (res, after) in enumerate(zip(results, afters)):
            path = out if len(results) == 1 else out.with_name(f"{out.stem}_{i + 1}{out.suffix}")
            plot_dc(res, before, after, path)
    combined = combined_of(results) if args.budget else None
    if args.json:
        dicts = [r.to_dict() for r in results]
        print_json(dicts[0] if len(dicts) == 1 else {"impacts": dicts, **({"combined": combined} if combined else {})})
        return 0
    for r in results:
        head = f"{r.label}: " if r.label else ""
        print(f"{head}{r.estimator}: {r.status} - {r.reason}")
        print(f"  particles: {r.n_before} before ({r.area_before_mm2:.4g} mm2), {r.n_after} after ({r.area_after_mm2:.4g} mm2)")
        if r.ok:
            pc = f"{100 * r.confidence:.0f} %"
            sides = f"; one-sided: open on the {' and '.join(r.interval_open)} side" if r.interval_open else ""
            print(f"  d_C   = {r.d_c_um:.4g} um{_fmt_iv(r.d_c_interval_um, 'um')} ({pc}{sides})")
            what = " (expanded, budget below)" if r.budget else ""
            print(f"  Gamma = {r.gamma_J_m2:.4g} J/m2{_fmt_iv(r.gamma_interval_J_m2, 'J/m2')}{what} at v = {r.v_m_s:.4g} m/s (Eq. 12)")
            if r.budget:
                from katimage.physics.uncertainty import format_budget

                print(f"  d_C statistics only: Gamma{_fmt_iv(r.gamma_interval_stat_J_m2, 'J/m2')}")
                print(format_budget({**r.uncertainty, "budget": r.budget}))
            if r.gamma_cv is not None:
                print(f"  Gamma across particles: CV = {r.gamma_cv:.3g}{_fmt_iv(r.gamma_cv_interval, '')}, "
                      f"mean = {r.gamma_mean_J_m2:.4g} J/m2, sd = {r.gamma_sd_J_m2:.3g} J/m2")
        if r.uncertainty and not r.budget:
            for n in r.uncertainty.get("notes", []):
                print(f"  budget: {n}")
        for key in ("d_c_lower_bound_um", "d_c_upper_bound_um"):
            if key in r.diagnostics:
                side = "above" if "lower" in key else "below"
                g = r.diagnostics[key.replace("d_c", "gamma").replace("_um", "_J_m2")]
                print(f"  d_C is {side} {r.diagnostics[key]:.4g} um (Gamma {side} {g:.4g} J/m2)")
        for w in r.warnings:
            print(f"  warning: {w}")
        for f in r.findings:
            print(f"  {f.line()}")
    if combined:
        print_combined(combined)
    return 0
