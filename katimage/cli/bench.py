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
        help="accuracy versus time of the measurement choices (writes docs/accuracy_vs_time.md, docs/pareto.png)",
        description="Run the accuracy-vs-time benchmark on synthetic scenes with exact truth "
        "(needs a source checkout: benchmarks/accuracy_vs_time.py).",
    )
    p.add_argument("--quick", action="store_true", help="small fields, one seed, few repeats (< 2 min)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: docs/ of the checkout)")
    p.add_argument("--no-imagej", action="store_true", help="skip the ImageJ rows")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import runpy

    from katimage.errors import ConfigError

    script = _script()
    if not script.is_file():
        raise ConfigError(f"{script} not found: 'katimage bench' runs the benchmark of a source checkout "
                          "(git clone, then pip install -e .)")
    argv = (["--quick"] if args.quick else []) + (["--out", args.out] if args.out else []) + (["--no-imagej"] if args.no_imagej else [])
    return int(runpy.run_path(str(script))["main"](argv) or 0)
