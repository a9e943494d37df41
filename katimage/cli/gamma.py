"""``katimage gamma``: adhesive energy from d_C and v (Eq. 12, 15, 17) or from a0 (Eq. 14)."""

from __future__ import annotations

import argparse

from katimage.cli._budget import add_budget_args, gamma_budgets, print_gamma_budgets
from katimage.cli._common import add_material_args, materials_from_args, positive_float, print_json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "gamma",
        help="Gamma from d_C and v (Eq. 12) or from a0 and the particle diameter (Eq. 14)",
        description=(
            "Adhesive energy from the critical diameter and the impact velocity (Eq. 12, with "
            "the Hertz contact time Eq. 15 and Gamma_td Eq. 17), and/or from a RICM contact "
            "radius a0 and the particle diameter (Eq. 14)."
        ),
        epilog="example: katimage gamma --velocity 1.8 --dc-um 66.4 --particle borosilicate --substrate borosilicate",
    )
    v = p.add_mutually_exclusive_group()
    v.add_argument("--velocity", "--velocity-m-s", dest="v_m_s", type=positive_float, metavar="M_S", help="impact velocity [m/s]")
    v.add_argument("--drop-height-m", type=positive_float, metavar="M", help="drop height from rest [m]: v = sqrt(2 g h)")
    p.add_argument("--dc-um", type=positive_float, metavar="UM", help="critical diameter d_C [um]")
    p.add_argument("--sigma-velocity", type=float, default=0.0, metavar="M_S", help="standard uncertainty of v [m/s]")
    p.add_argument("--sigma-dc-um", type=float, default=0.0, metavar="UM", help="standard uncertainty of d_C [um]")
    p.add_argument("--a0-um", type=positive_float, metavar="UM", help="RICM contact radius a0 [um] (Eq. 14)")
    p.add_argument("--diameter-um", type=positive_float, metavar="UM", help="diameter of that particle [um] (Eq. 14)")
    p.add_argument("--sigma-a0-um", type=float, default=0.0, metavar="UM", help="standard uncertainty of a0 [um]")
    p.add_argument("--sigma-diameter-um", type=float, default=0.0, metavar="UM", help="standard uncertainty of the diameter [um]")
    add_material_args(p)
    add_budget_args(p, standalone=True)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def compute(args: argparse.Namespace) -> dict:
    """The numbers ``katimage gamma`` prints, as a dict (SI, with um for diameters)."""
    from katimage.errors import ConfigError
    from katimage.physics import (
        gamma_a0_rel_uncertainty,
        gamma_dc_rel_uncertainty,
        velocity_from_drop_height,
    )

    pair = materials_from_args(args)
    have_dc = args.dc_um is not None
    have_a0 = args.a0_um is not None or args.diameter_um is not None
    if not have_dc and not have_a0:
        raise ConfigError("nothing to compute: give --dc-um with --velocity (Eq. 12), or --a0-um with --diameter-um (Eq. 14)")
    for name in ("sigma_velocity", "sigma_dc_um", "sigma_a0_um", "sigma_diameter_um"):
        value = getattr(args, name)
        if not (value >= 0 and value < float("inf")):
            raise ConfigError(f"--{name.replace('_', '-')} = {value!r} must be a finite number >= 0")
    out: dict = {"particle": pair.particle.name, "substrate": pair.substrate.name, "K_Pa": pair.K_Pa, "E_star_Pa": pair.E_star_Pa}
    if have_dc:
        if args.v_m_s is None and args.drop_height_m is None:
            raise ConfigError("--dc-um needs the impact velocity: give --velocity M_S or --drop-height-m M")
        v = args.v_m_s if args.v_m_s is not None else velocity_from_drop_height(args.drop_height_m)
        d_m = args.dc_um * 1e-6
        gamma = pair.gamma_from_dc(d_m, v)
        rel = gamma_dc_rel_uncertainty(v, args.sigma_velocity, d_m, args.sigma_dc_um * 1e-6)
        t_c = pair.contact_time_s(d_m, v)
        out.update(
            v_m_s=v,
            d_c_um=args.dc_um,
            gamma_J_m2=gamma,
            gamma_err_J_m2=rel * gamma,
            t_c_s=t_c,
            t_d_s=t_c / 2,
            gamma_td_J_m2=pair.gamma_td(d_m, v),
        )
        if args.drop_height_m is not None:
            out["drop_height_m"] = args.drop_height_m
    if have_a0:
        if args.a0_um is None or args.diameter_um is None:
            raise ConfigError("Eq. 14 needs both --a0-um and --diameter-um (the same particle's diameter)")
        a0_m, R_m = args.a0_um * 1e-6, args.diameter_um * 0.5e-6
        g_a0 = pair.gamma_from_a0(a0_m, R_m)
        rel = gamma_a0_rel_uncertainty(a0_m, args.sigma_a0_um * 1e-6, R_m, args.sigma_diameter_um * 0.5e-6)
        out.update(a0_um=args.a0_um, diameter_um=args.diameter_um, gamma_a0_J_m2=g_a0, gamma_a0_err_J_m2=rel * g_a0)
    gamma_budgets(args, pair, out)
    return out


def run(args: argparse.Namespace) -> int:
    out = compute(args)
    if args.json:
        print_json(out)
        return 0
    print(f"{out['particle']} on {out['substrate']}: K = {out['K_Pa']:.4g} Pa (Eq. 4), E* = {out['E_star_Pa']:.4g} Pa")
    if "gamma_J_m2" in out:
        err = f" +/- {out['gamma_err_J_m2']:.3g}" if out["gamma_err_J_m2"] > 0 else ""
        print(f"v_i = {out['v_m_s']:.4g} m/s, d_C = {out['d_c_um']:.4g} um")
        print(f"Gamma (Eq. 12)     = {out['gamma_J_m2']:.4g}{err} J/m2")
        print(f"t_c (Eq. 15)       = {out['t_c_s'] * 1e9:.4g} ns   (t_d = t_c / 2 = {out['t_d_s'] * 1e9:.4g} ns)")
        print(f"Gamma_td (Eq. 17)  = {out['gamma_td_J_m2']:.4g} J/m2")
    if "gamma_a0_J_m2" in out:
        err = f" +/- {out['gamma_a0_err_J_m2']:.3g}" if out["gamma_a0_err_J_m2"] > 0 else ""
        print(f"a0 = {out['a0_um']:.4g} um, d = {out['diameter_um']:.4g} um")
        print(f"Gamma (Eq. 14)     = {out['gamma_a0_J_m2']:.4g}{err} J/m2")
    print_gamma_budgets(out)
    return 0
