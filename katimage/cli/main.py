"""Entry point of the ``katimage`` console script.

``katimage FOLDER [options]`` runs a whole Kinetic Adhesion Test (the batch); the
subcommands run single steps::

    katimage gamma     Gamma from d_C and v (Eq. 12) or from a0 and d (Eq. 14)
    katimage measure   size particles in images -> particle CSV + PSD summary
    katimage dc        critical diameter from two particle CSVs -> Gamma
    katimage contact   RICM contact radii a0 -> Gamma (Eq. 14)
    katimage synth     render synthetic scenes with exact truth
    katimage simulate  JKR impact of single particles (DEM-grade check of Eq. 12)
    katimage plugins   list the registered plugins and their parameters
    katimage export    DEM material card (LAMMPS pair_style granular jkr, or JSON)

Exit codes: 0 success, 1 some inputs failed (their reasons are reported), 2 usage or
configuration error (one line, no traceback).
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import os
import sys

from katimage import __version__
from katimage.errors import KatimageError

#: subcommand -> module under katimage.cli (imported only when needed).
SUBCOMMANDS = {
    "run": "katimage.cli.run",
    "gamma": "katimage.cli.gamma",
    "measure": "katimage.cli.measure",
    "dc": "katimage.cli.dc",
    "contact": "katimage.cli.contact",
    "synth": "katimage.cli.synth",
    "simulate": "katimage.cli.simulate",
    "plugins": "katimage.cli.plugins",
    "bench": "katimage.cli.bench",
    "export": "katimage.cli.export",
    "mosaic": "katimage.cli.mosaic",
}


class _Parser(argparse.ArgumentParser):
    """argparse with exit code 2 and a one-line message naming the fix."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _available_modules() -> dict[str, object]:
    mods = {}
    for name, modname in SUBCOMMANDS.items():
        try:
            mods[name] = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:  # a real import error inside the module
                raise
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="katimage",
        description="Kinetic Adhesion Test image analysis. 'katimage FOLDER' runs a whole experiment.",
    )
    parser.add_argument("--version", action="version", version=f"katimage {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, mod in _available_modules().items():
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    _printable_streams()
    # `katimage FOLDER ...` is `katimage run FOLDER ...`
    if argv and not argv[0].startswith("-") and argv[0] not in SUBCOMMANDS:
        if not os.path.exists(argv[0]):
            close = difflib.get_close_matches(argv[0], list(SUBCOMMANDS), n=1, cutoff=0.75)
            if close:
                print(f"katimage: error: no command or folder {argv[0]!r}; did you mean 'katimage {close[0]}'?",
                      file=sys.stderr)
                return 2
        argv.insert(0, "run")
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KatimageError as exc:
        print(f"katimage {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("katimage: interrupted", file=sys.stderr)
        return 130


def _printable_streams() -> None:
    """File names that are not valid UTF-8 (surrogate escapes) print as escapes, never raise."""
    for stream in (sys.stdout, sys.stderr):
        if hasattr(stream, "reconfigure") and getattr(stream, "errors", "strict") == "strict":
            try:
                stream.reconfigure(errors="backslashreplace")
            except (ValueError, OSError):  # a closed or detached stream
                pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
