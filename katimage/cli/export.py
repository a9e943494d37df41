"""``katimage export``: the DEM material card of an experiment (LAMMPS snippet or JSON)."""

from __future__ import annotations

import argparse


def add_parser(sub) -> None:
    p = sub.add_parser(
        "export",
        help="DEM material card from a report: Gamma, E, nu, rho, PSD as LAMMPS input or JSON",
        description=(
            "Read the report.json of 'katimage FOLDER' and write the pair's Gamma (combined value, interval, "
            "spread between particles), the elastic constants, densities and the PSD: as a commented LAMMPS "
            "'pair_style granular' jkr snippet (cohesion gamma = Gamma / 2, the surface energy LAMMPS' jkr "
            "model takes) or as JSON."
        ),
        epilog="example: katimage export sample_images/kat --format lammps > pair.in",
    )
    p.add_argument("source", metavar="FOLDER_OR_REPORT", help="experiment folder, its katimage-results folder, or a report.json")
    p.add_argument("--format", choices=("lammps", "json"), default="lammps", help="lammps (default) or json")
    p.add_argument("--out", metavar="FILE", help="write to FILE instead of standard output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from katimage.export import card_json, lammps_snippet, load_report, material_card

    report, _ = load_report(args.source)
    card = material_card(report)
    text = lammps_snippet(card) if args.format == "lammps" else card_json(card)
    if args.out:
        from katimage.imageio import atomic_write

        with atomic_write(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    else:
        print(text, end="")
    return 0
