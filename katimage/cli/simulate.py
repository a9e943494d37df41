"""``katimage simulate``: JKR impact of single particles, a DEM-grade check of Eq. 12."""

from __future__ import annotations

import argparse

from katimage.cli._common import add_material_args, materials_from_args, positive_float, print_json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the test: which particles detach, residual velocity, simulated d_C vs Eq. 12",
        description=(
            "One normal degree of freedom per particle with the JKR force (stable branch), "
            "Hertz-Mindlin damping tied to a restitution coefficient, and a configurable "
            "contact-breaking point. The substrate stops as a step; particles detach or stay. "
            "Prints the simulated critical diameter next to Eq. 12."
        ),
        epilog="example: katimage simulate --particle 316L --substrate UPVC --gamma-J-m2 17.53 --velocity 1.4 --plot fig14.png",
    )
    p.add_argument("--gamma-J-m2", dest="gamma_J_m2", type=positive_float, required=True, metavar="J_M2",
                   help="adhesive energy Gamma (work of adhesion) [J/m2]")
    p.add_argument("--velocity", "--velocity-m-s", dest="v_m_s", type=positive_float, required=True, metavar="M_S",
                   help="impact velocity [m/s]")
    p.add_argument("--break-at", choices=("D", "E", "O"), default="D",
                   help="contact-breaking point: D minimum overlap (JKR, EDEM V2; default), E maximum tensile force (LAMMPS), O zero overlap")
    p.add_argument("--restitution", type=positive_float, default=1.0, metavar="E",
                   help="Hertz coefficient of restitution e in (0, 1] of the damping (default 1: undamped)")
    p.add_argument("--d-um-range", nargs=2, type=positive_float, default=(30.0, 72.0), metavar=("MIN", "MAX"),
                   help="diameter range of the simulated particles [um] (default 30 72, the paper's)")
    p.add_argument("--n-particles", type=int, default=43, metavar="N", help="number of diameters, evenly spaced (default 43)")
    p.add_argument("--method", choices=("verlet", "adaptive"), default="verlet",
                   help="velocity Verlet with dt = min(T_C, t_Hertz)/N (default) or the adaptive DOP853 reference")
    p.add_argument("--steps-per-period", type=int, default=200, metavar="N", help="Verlet steps per contact time (>= 200)")
    p.add_argument("--gravity-m-s2", type=float, default=0.0, metavar="G", help="outward gravity [m/s2] (default 0)")
    add_material_args(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="OUT.png", help="write the residual velocity vs diameter figure (Fig. 14)")
    p.set_defaults(func=run)


def compute(args: argparse.Namespace):
    """The :class:`~katimage.simulate.ImpactResult` that ``katimage simulate`` reports."""
    import numpy as np

    from katimage.errors import ConfigError
    from katimage.simulate import ImpactModel

    pair = materials_from_args(args)
    lo, hi = args.d_um_range
    if not lo < hi:
        raise ConfigError(f"--d-um-range {lo:g} {hi:g}: MIN must be smaller than MAX")
    if args.n_particles < 1:
        raise ConfigError(f"--n-particles = {args.n_particles}: give at least 1")
    if args.steps_per_period < 200:
        raise ConfigError(f"--steps-per-period = {args.steps_per_period}: give at least 200")
    if not (0.0 < args.restitution <= 1.0):
        raise ConfigError(f"--restitution = {args.restitution:g} must be in (0, 1] (1 = undamped)")
    if not (args.gravity_m_s2 >= 0.0 and args.gravity_m_s2 < float("inf")):
        raise ConfigError(f"--gravity-m-s2 = {args.gravity_m_s2!r} must be a finite number >= 0")
    model = ImpactModel(
        pair,
        gamma_J_m2=args.gamma_J_m2,
        v_m_s=args.v_m_s,
        break_at=args.break_at,
        restitution=args.restitution,
        gravity_m_s2=args.gravity_m_s2,
        method=args.method,
        steps_per_period=args.steps_per_period,
    )
    return model.run(np.linspace(lo, hi, args.n_particles) * 1e-6)


def run(args: argparse.Namespace) -> int:
    result = compute(args)
    if args.plot:
        from katimage.simulate.figure import residual_velocity_figure, save_figure

        save_figure(residual_velocity_figure(result), args.plot)
    if args.json:
        out = result.to_dict()
        if args.plot:
            out["plot"] = str(args.plot)
        print_json(out)
        return 0
    s, t = result.settings, result.table
    print(f"{s['particle']} on {s['substrate']}: K = {s['K_Pa']:.4g} Pa, Gamma = {s['gamma_J_m2']:g} J/m2, v = {s['v_m_s']:g} m/s")
    print(f"break at {s['break_at']}, e = {s['restitution']:g} (alpha = {s['damping_alpha']:.6g}), {s['method']}")
    print(f"d_C simulated       = {result.d_c_um:.4f} um")
    print(f"d_C Eq. 12          = {result.d_c_eq12_um:.4f} um   (ratio {result.d_c_um / result.d_c_eq12_um:.6f})")
    print(f"d_C energy balance  = {result.d_c_energy_um:.4f} um   (Eq. 12 with the barrier of {s['break_at']})")
    print(f"DEM input: Gamma = {s['gamma_J_m2']:g} J/m2 as work of adhesion, "
          f"{s['gamma_dem_surface_energy_per_surface_J_m2']:g} J/m2 as surface energy per surface")
    print(f"{'d_um':>9} {'detached':>8} {'v_res_m_s':>10}")
    for d, det, vr in zip(t["d_um"], t["detached"], t["v_res_m_s"]):
        print(f"{d:9.3f} {'yes' if det else 'no':>8} {vr:10.4f}")
    if args.plot:
        print(f"figure: {args.plot}")
    return 0
