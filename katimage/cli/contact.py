"""``katimage contact``: RICM contact radii a0 per contact -> Gamma by Eq. 14 -> CSV.

Optical defaults (recorded in every CSV row): wavelength 546 nm, illumination NA 0.5,
substrate index 1.52 (glass), medium 1.0 (air), sphere 1.51 (glass bead; 316L about
2.7+3.7j). Rows that are not resolvable keep finite numbers: a0, Gamma and their
errors are 0 and the status says why.
"""

from __future__ import annotations

import argparse
import sys

from katimage.cli._common import add_material_args, materials_from_args, nonnegative_float, one_line, physical_float, print_json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "contact",
        help="RICM contact radii a0 and Gamma by Eq. 14 -> contact CSV",
        description=(
            "Detect every sphere contact in RICM images, measure its contact radius a0 (default: forward-model "
            "fit of the radial profile, JKR gap, Airy fringes with finite aperture) and compute Gamma = a0^3 K / "
            "(6 pi R^2) per contact, with propagated uncertainty. a0/r1 < 0.5 is reported as not resolvable."
        ),
        epilog="example: katimage contact c1.tif --px-um 0.1 --diameter-um 46 --particle 316L --substrate UPVC "
               "--n-sphere 316L --n-substrate 1.54 --csv contacts.csv",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="RICM image(s)")
    p.add_argument("--px-um", type=physical_float("px_um"), metavar="UM", help="pixel size [um/px] (default: the file's calibration)")
    r = p.add_mutually_exclusive_group()
    r.add_argument("--diameter-um", type=physical_float("d_um"), metavar="UM", help="particle diameter [um] (R = d/2)")
    r.add_argument("--focus-image", metavar="F", help="focused image of the same field: R of each contact from the sizing chain")
    p.add_argument("--fit-R", action="store_true",
                   help="fit R from the ring spacing (with --diameter-um: around it, and a contact whose fitted R "
                        "disagrees with it beyond --sigma-diameter-um is flagged)")
    p.add_argument("--sigma-diameter-um", type=physical_float("d_um", allow_zero=True), default=0.0, metavar="UM", help="uncertainty of the diameter [um]")
    p.add_argument("--wavelength-nm", type=physical_float("wavelength_nm"), default=546.0, help="wavelength [nm] (default 546)")
    p.add_argument("--ina", type=float, default=0.5, help="illumination numerical aperture (default 0.5)")
    p.add_argument("--n-substrate", default="1.52", help="substrate index (default 1.52; UPVC 1.54)")
    p.add_argument("--n-medium", default="1.0", help="gap medium index (default 1.0, air)")
    p.add_argument("--n-sphere", default="1.51", help="sphere index or name (default 1.51; 316L = 2.7+3.7j)")
    p.add_argument("--method", default="jkr_fit", help="edge method: jkr_fit (default), first_ring, threshold_area")
    psf = p.add_mutually_exclusive_group()
    psf.add_argument("--psf-sigma-um", type=nonnegative_float, default=None, metavar="UM",
                     help="PSF sigma of the optics for jkr_fit [um] (default: estimated from each contact)")
    psf.add_argument("--psf-from", metavar="IMAGE",
                     help="calibrate the PSF once from the contacts of this reference RICM image, then use it for all")
    p.add_argument("--psf-err-um", type=nonnegative_float, default=0.0, metavar="UM",
                   help="standard uncertainty of --psf-sigma-um, propagated to a0 [um]")
    p.add_argument("--a0-max-um", type=physical_float("a0_um"), default=8.0, help="largest a0 searched [um] (default 8)")
    add_material_args(p, required=False)
    p.add_argument("--csv", required=True, metavar="OUT", help="contact table to write")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from katimage.errors import ConfigError
    from katimage.batch.contacts import MIN_CONTACT_SIDE_PX
    from katimage.errors import KatimageError, OutputError
    from katimage.imageio import atomic_path, check_measurable, check_writable, read_micrographs
    from katimage.ricm.measure import calibrate_psf, measure_contacts, summarize, summary_line
    from katimage.ricm.optics import Optics
    from katimage.table import Table

    optics = Optics(wavelength_um=args.wavelength_nm / 1000.0, n_substrate=args.n_substrate, n_medium=args.n_medium,
                    n_sphere=args.n_sphere, ina=args.ina)
    pair = materials_from_args(args) if (args.particle or args.particle_rho or args.substrate) else None
    method: dict = {"use": args.method}
    if args.method != "jkr_fit" and (args.fit_R or args.psf_sigma_um is not None or args.psf_from):
        raise ConfigError(f"--fit-R, --psf-sigma-um and --psf-from need --method jkr_fit (got {args.method})")
    if args.psf_sigma_um is not None and args.psf_sigma_um < 0:
        raise ConfigError(f"--psf-sigma-um {args.psf_sigma_um}: must be >= 0 (or leave it out to estimate the PSF)")
    if args.diameter_um is None and args.focus_image is None and not args.fit_R:
        raise ConfigError("no particle radius: give --diameter-um D, --focus-image F or --fit-R")
    check_writable(args.csv)  # before any work
    R_um = None if args.diameter_um is None else args.diameter_um / 2
    R_err_um = args.sigma_diameter_um / 2
    if args.method == "jkr_fit":
        method.update(fit_R=bool(args.fit_R), psf_err_um=args.psf_err_um)
        if args.psf_sigma_um is not None:
            method["psf_sigma_um"] = args.psf_sigma_um
    if args.psf_from:
        if R_um is None:
            raise ConfigError("--psf-from needs --diameter-um (the reference contacts' sphere radius)")
        ref = Table.concat([measure_contacts(m.data, m.px_um, R_um=R_um, R_err_um=R_err_um, optics=optics,
                                             method={**method}, image_name=m.name, a0_max_um=args.a0_max_um)
                            for m in read_micrographs(args.psf_from, args.px_um)])
        sigma, err, n = calibrate_psf(ref, where=f"--psf-from {args.psf_from}")
        method.update(psf_sigma_um=sigma, psf_err_um=err)
        print(f"PSF from {args.psf_from}: sigma = {sigma:.3f} +/- {err:.3f} um ({n} ok contacts)")
    focus = None
    if args.focus_image:
        from katimage.segment.pipeline import measure_micrograph

        focus = Table.concat([measure_micrograph(m) for m in read_micrographs(args.focus_image, args.px_um)])
    tables, failed = [], []
    for path in args.images:
        try:
            frames = [check_measurable(mg, min_side_px=MIN_CONTACT_SIDE_PX, what="RICM contact image")
                      for mg in read_micrographs(path, args.px_um)]
        except OutputError:
            raise
        except KatimageError as exc:  # a bad file is reported; the others are measured
            failed.append(str(path))
            print(one_line(f"katimage contact: {path}: failed: {exc}"), file=sys.stderr)
            continue
        for mg in frames:
            tables.append(measure_contacts(
                mg.data, mg.px_um, R_um=R_um, R_err_um=R_err_um, focus=focus, pair=pair, optics=optics,
                method=method, image_name=mg.name, a0_max_um=args.a0_max_um))
    if not tables:
        print(f"katimage contact: no image could be measured ({len(failed)} failed); {args.csv} not written",
              file=sys.stderr)
        return 1
    table = Table.concat(tables)
    with atomic_path(args.csv) as tmp:
        table.to_csv(tmp)
    summary = summarize(table)
    summary["a0_um"] = summarize(table, column="a0_um")
    if args.json:
        print_json({**summary, "failed": failed})
        return 1 if failed else 0
    print(f"{len(table)} contacts: {summary['n_ok']} ok, {summary['n_flagged']} flagged, "
          f"{summary['n_not_resolvable']} not resolvable -> {args.csv}")
    for f in summary["findings"]:
        print(f"  {f['severity']} [{f['code']}]: {f['message']}" + (f"; fix: {f['fix']}" if f["fix"] else ""))
    if summary["n"] and pair is not None:
        n = summary["n"]
        print(f"Eq. 14 over {n} ok contact{'' if n == 1 else 's'}: {summary_line(summary)}")
    elif summary["status"] == "refused":
        print("Gamma: refused (no accepted contact)")
    if failed:
        print(f"{len(failed)} file(s) failed: {', '.join(failed)}")
    return 1 if failed else 0
