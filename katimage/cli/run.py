"""``katimage FOLDER`` (= ``katimage run FOLDER``): a whole Kinetic Adhesion Test end to end."""

from __future__ import annotations

import argparse

from katimage.cli._common import one_line


def _workers(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1 (1 runs serially)")
    return n


def add_parser(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run a whole experiment folder (kat.toml + images): d_C, Gamma, PSDs, figures, report",
        description=(
            "Measure every image of a Kinetic Adhesion Test folder (cached by content, in parallel), "
            "estimate d_C and Gamma (Eq. 12) per impact, the RICM Gamma (Eq. 14) when the folder has "
            "contact images, and write report.json, report.html, particles.csv, psd.csv, the "
            "effective config and the figures into FOLDER/katimage-results. Exit code 0: every image "
            "processed; 1: some images failed (listed in the report, the others' results complete); "
            "2: usage or configuration error."
        ),
        epilog="example: katimage sample_images/kat   (or: katimage run --template > kat.toml)",
    )
    p.add_argument("folder", nargs="?", metavar="FOLDER", help="experiment folder holding kat.toml")
    p.add_argument("--out", metavar="DIR", help="results folder (default FOLDER/katimage-results)")
    p.add_argument("--workers", type=_workers, metavar="N", help="processes measuring images (default: number of cores; 1: serial)")
    p.add_argument("--scheduler", metavar="S",
                   help="where images are measured: local (process pool, default), serial, local-dask (LocalCluster) or tcp://HOST:8786")
    p.add_argument("--config", metavar="FILE", help="a kat.toml elsewhere (image folders stay relative to FOLDER)")
    p.add_argument("--force", action="store_true", help="re-measure every image, ignoring the cache")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (they are off anyway when stderr is not a terminal)")
    p.add_argument("--template", action="store_true", help="print a ready-to-edit kat.toml (for FOLDER's sub-folders if given) and exit")
    p.set_defaults(func=run)


def _interval(iv) -> str:
    if not iv:
        return ""
    lo, hi = iv
    return f" [{'-inf' if lo is None else f'{lo:.4g}'}, {'inf' if hi is None else f'{hi:.4g}'}]"


def _print_consistency(rep: dict) -> None:
    """Dominant budget term per impact and the combined Gamma (issue 19)."""
    for row in rep["impacts"]:
        unc = row.get("uncertainty") or {}
        if row["primary"] and unc.get("dominant"):
            print(f"    budget: u(Gamma) = {unc['u_c_J_m2']:.3g} J/m2 ({100 * unc['u_rel']:.2g} %), dominant term: "
                  f"{unc['dominant']}; d_C statistics only{_interval(row.get('gamma_interval_stat_J_m2'))}")
    cons = rep.get("consistency") or {}
    c = cons.get("combined")
    if c:
        test = f", chi2 = {c['chi2']:.3g}/{c['dof']} (p = {c['p_value']:.2g})" if c["dof"] > 0 else ""
        print(f"combined Gamma (KAT, {c['n']} impact(s)) = {c['gamma_J_m2']:.4g} J/m2{_interval(c['interval_J_m2'])}"
              f"{test}: {c['status']}")
    if cons.get("routes"):
        rt = cons["routes"]
        print(f"RICM vs KAT: difference {rt['difference_J_m2']:+.3g} +/- {rt['u_difference_J_m2']:.3g} J/m2 "
              f"(z = {rt['z']:.2f}): {rt['status']}")
    for f in cons.get("findings", []):
        print(f"{f['severity']} [{f['code']}]: {f['message']}; fix: {f['fix']}")


def run(args: argparse.Namespace) -> int:
    from katimage.errors import ConfigError

    if args.template:
        from katimage.batch.experiment import template

        print(template(args.folder), end="")
        return 0
    if not args.folder:
        raise ConfigError("give the experiment FOLDER (it holds kat.toml); 'katimage run --template' prints one")
    from katimage.batch.runner import run_batch

    from katimage.verdict import from_dict

    import contextlib

    from katimage.batch.executors import make_executor, use

    with (use(make_executor(args.scheduler, args.workers)) if args.scheduler else contextlib.nullcontext()):
        res = run_batch(args.folder, out=args.out, config=args.config, workers=args.workers, force=args.force,
                        progress=False if args.no_progress else None)
    rep = res.report
    mats = rep["materials"]
    print(f"{rep['title'] or rep['folder']}: {mats['particle']['name']} on {mats['substrate']['name']}")
    c = rep["counts"]
    print(f"images: {c['ok']} ok, {c['empty']} without particles, {c['failed']} failed "
          f"(cache: {rep['run']['cache_hits']} reused, {rep['run']['images_measured']} measured)")
    for name, s in c["sets"].items():
        lim = (s.get("psd") or {}).get("lower_limit") or {}
        lo = lim.get("lower_limit_um")
        limit = f"; lower size limit {lim['min_px_per_d']:g} px/d = {lo[0]:.4g} um" if lo and lim.get("min_px_per_d") else ""
        print(f"  {name}: {s['frames']} fields, {s['area_mm2']:.4g} mm2, {s['accepted']} accepted particles "
              f"({s['unresolved']} unresolved, {s['edge']} on the edge excluded{limit})")
    truth = rep.get("synthetic_truth") or {}
    true_dc = {t.get("name"): t.get("d_c_um") for t in truth.get("impacts", [])}
    for row in rep["impacts"]:
        head = f"impact {row['name']} (v = {row['velocity_m_s']:.4g} m/s), {row['estimator']}{'' if row['primary'] else ' (compare)'}"
        if row.get("gamma_J_m2") is None:
            print(f"{head}: {row['status']}: {row.get('reason') or ''}")
            continue
        open_ = row.get("interval_open") or []
        one_sided = f" (interval open on the {' and '.join(open_)} side)" if open_ else ""
        print(f"{head}: d_C = {row['d_c_um']:.4g} um{_interval(row.get('d_c_interval_um'))}, "
              f"Gamma = {row['gamma_J_m2']:.4g} J/m2{_interval(row.get('gamma_interval_J_m2'))}{one_sided}"
              + (f" [{row['status']}]" if row.get("status") != "ok" else ""))
        if row["primary"]:
            for f in row.get("findings") or []:
                print(f"    {from_dict(f).line()}")
        if row["primary"] and "gamma_J_m2" in truth:
            dc = true_dc.get(row["name"])
            print(f"    synthetic truth (truth.json of the generated scene): Gamma = {truth['gamma_J_m2']:.4g} J/m2"
                  + (f", d_C = {dc:.4g} um" if isinstance(dc, float) else ""))
    _print_consistency(rep)
    if rep.get("ricm"):
        r = rep["ricm"]
        if r.get("gamma_mean_J_m2") is not None:
            sd = f" +/- {r['gamma_sd_J_m2']:.3g}" if r.get("gamma_sd_J_m2") is not None else ""
            iv = f", {r['level']:.0%} interval of the mean{_interval(r['gamma_interval_J_m2'])}" if r.get("gamma_interval_J_m2") else ""
            print(f"RICM (Eq. 14): Gamma = {r['gamma_mean_J_m2']:.4g}{sd} J/m2 (mean{' +/- sd' if sd else ''}, "
                  f"n = {r['n']} of {r['n_contacts']} contacts{iv})")
        else:
            print(f"RICM: {r.get('status')}: {r.get('reason') or ''}")
    for w in rep["warnings"]:
        if w.endswith("; skipped"):
            print(one_line(f"SKIPPED {w[: -len('; skipped')]}"))
    for im in rep["images"]:
        if im["status"] == "failed":
            print(one_line(f"FAILED {im['path']}: {im['error']}"))
        elif im.get("verdict", "ok") != "ok":
            print(f"{im['path']}: {im['verdict']}")
            for f in im.get("findings") or []:
                print(f"    {from_dict(f).line()}")
    print(f"results: {res.out_dir}/report.html")
    return res.exit_code
