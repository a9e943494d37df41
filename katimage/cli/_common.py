"""Argument helpers shared by the subcommands (materials, positive numbers, JSON output)."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (NaN, inf, 0 and negatives are refused)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number > 0")
    return value


def nonnegative_float(text: str) -> float:
    """argparse type: a finite number >= 0 (an uncertainty, a width that may be zero)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be a finite number >= 0")
    return value


def add_material_args(parser: argparse.ArgumentParser, *, required: bool = True) -> None:
    """--particle/--substrate NAME, or --particle-rho/-E/-nu (and the substrate's)."""
    g = parser.add_argument_group("materials (built-in: 316L, borosilicate, UPVC)")
    for role in ("particle", "substrate"):
        g.add_argument(f"--{role}", metavar="NAME", help=f"{role} material name")
        g.add_argument(f"--{role}-rho", type=positive_float, metavar="KG_M3", help=f"{role} density [kg/m3]")
        g.add_argument(f"--{role}-E", type=positive_float, metavar="PA", help=f"{role} Young's modulus [Pa]")
        g.add_argument(f"--{role}-nu", type=float, metavar="NU", help=f"{role} Poisson ratio, in (-1, 0.5)")
    parser.set_defaults(_materials_required=required)


def materials_from_args(args: argparse.Namespace):
    """The ContactPair the material flags describe (ConfigError when incomplete)."""
    from katimage.errors import ConfigError
    from katimage.physics import ContactPair, material_from_table

    mats = []
    for role in ("particle", "substrate"):
        table: dict[str, Any] = {}
        name = getattr(args, role)
        if name:
            table["material"] = name
        for key, attr in (("rho_kg_m3", "rho"), ("E_Pa", "E"), ("nu", "nu")):
            v = getattr(args, f"{role}_{attr}")
            if v is not None:
                table[key] = v
        if not table:
            raise ConfigError(
                f"no {role} material: give --{role} NAME (316L, borosilicate, UPVC) "
                f"or --{role}-rho, --{role}-E and --{role}-nu"
            )
        table.setdefault("name", name or role)
        mats.append(material_from_table(table, where=f"--{role}"))
    return ContactPair(*mats)


def print_json(obj: Any) -> None:
    """Print one JSON object; refuses NaN/inf (they are not JSON)."""
    json.dump(obj, sys.stdout, indent=2, allow_nan=False)
    sys.stdout.write("\n")


def physical_float(quantity: str, *, allow_zero: bool = False):
    """argparse type: a number in the physical range of ``quantity`` (katimage._validate.PHYSICAL_RANGES).

    With ``allow_zero`` (an uncertainty) 0 is accepted too.
    """

    def parse(text: str) -> float:
        from katimage._validate import in_physical_range  # here, not at parser build: it imports numpy

        value = nonnegative_float(text) if allow_zero else positive_float(text)
        if value == 0:
            return value
        try:
            return in_physical_range("value", value, quantity)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = quantity  # argparse names the type in its messages
    return parse


def whole_number(minimum: int = 0, maximum: int | None = None):
    """argparse type: a whole number in [minimum, maximum]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < minimum or (maximum is not None and value > maximum):
            rng = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
            raise argparse.ArgumentTypeError(f"{text!r} must be a whole number {rng}")
        return value

    parse.__name__ = "whole number"
    return parse


def one_line(text: str) -> str:
    """``text`` on one line: control characters (a newline in a file name ...) shown as escapes."""
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in str(text))
