"""``katimage bench``: run ``benchmarks/accuracy_vs_time.py`` of a source checkout."""

from __future__ import annotations

import argparse
from pathlib import Path


def _script() -> Path:
    import katimage

    return Path(katimage.__file__).resolve().parents[1] / "benchmarks" / "accuracy_vs_time.py"


def add_parser(sub) -> None:
    p = sub.add_parser(
        "bench",
        help="accuracy versus time of the measurement choices (writes accuracy_vs_time.md, pareto.png)",
        description="Run the accuracy-vs-time benchmark on synthetic scenes with exact truth "
        "(needs a source checkout: benchmarks/accuracy_vs_time.py). Writes accuracy_vs_time.md and pareto.png "
        "into --out (default: the current folder); --update-docs regenerates docs/ of the checkout instead.",
    )
    p.add_argument("--quick", action="store_true", help="small fields, one seed, few repeats (< 2 min)")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--out", metavar="DIR", default=".", help="output folder (default: the current folder)")
    out.add_argument("--update-docs", action="store_true", help="write into docs/ of the checkout (the published tables)")
    p.add_argument("--no-imagej", action="store_true", help="skip the ImageJ rows")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import runpy

    from katimage.errors import ConfigError

    script = _script()
    if not script.is_file():
        raise ConfigError(f"{script} not found: 'katimage bench' runs the benchmark of a source checkout "
                          "(git clone, then pip install -e .)")
    out_dir = script.parents[1] / "docs" if args.update_docs else Path(args.out)
    argv = (["--quick"] if args.quick else []) + ["--out", str(out_dir)] + (["--no-imagej"] if args.no_imagej else [])
    return int(runpy.run_path(str(script))["main"](argv) or 0)
