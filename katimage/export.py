"""DEM material card: the numbers of a katimage report in the form a DEM code takes.

:func:`material_card` collects from a batch report (``report.json``): the pair's Gamma
(the combined value of the impacts with its interval, the per-impact values, and the
spread between particles from ``survival_fit``), E, nu and rho of both bodies with their
uncertainties, and the particle PSD (x10/x50/x90 of Q3 and Q0, before the impact).
:func:`lammps_snippet` writes it as commented LAMMPS input for ``pair_style granular``
with the ``jkr`` normal model.

What LAMMPS' ``jkr`` cohesion parameter is
-------------------------------------------
The LAMMPS documentation of ``pair_style granular`` (doc/src/pair_granular.rst, normal
model ``jkr``: ``E, eta_n0 (or e), nu, gamma``) calls ``gamma`` "a surface energy
density, in units of energy/length^2" and writes the force and overlap as::

    F_ne,jkr = 4 E a^3 / (3 R) - 2 pi a^2 sqrt(4 gamma E / (pi a))
    delta    = a^2 / R - 2 sqrt(pi gamma a / E)

with E the effective modulus (mixed as ``1/E_eff = (1-nu_i^2)/E_i + (1-nu_j^2)/E_j``)
and R the effective radius, and states a pull-off force of ``3 pi gamma R``. JKR theory
writes the same force as ``4 E a^3 / (3 R) - sqrt(8 pi w E a^3)`` with the work of
adhesion ``w`` and a pull-off force of ``3/2 pi w R``; the two agree for ``w = 2 gamma``.
The paper's Gamma is the work of adhesion (Eq. 13-14: ``a0^3 = 6 pi Gamma R^2 / K``, the
JKR zero-load radius with ``w = Gamma``; pull-off ``3/2 pi Gamma R`` in katimage.physics.jkr,
point E). So the card writes ``gamma_LAMMPS = Gamma / 2`` (:func:`lammps_gamma_J_m2`) and
the test suite checks that the LAMMPS force law with that value reproduces katimage's JKR
pull-off force.

LIGGGHTS' ``cohesion sjkr`` / ``sjkr2`` take ``cohesionEnergyDensity`` in J/m3 (force =
k * contact area): a different quantity, not derivable from Gamma alone. The card never
writes Gamma there (see docs/dem.md).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

from katimage.errors import InputError

__all__ = ["load_report", "material_card", "lammps_gamma_J_m2", "lammps_jkr_force_N", "lammps_snippet", "card_json"]


def load_report(path: str | os.PathLike) -> tuple[dict, Path]:
    """A batch report from an experiment folder, its results folder or a report.json path.

    Raises
    ------
    InputError
        No report there (the message says how to make one).
    """
    p = Path(path)
    for cand in (p, p / "report.json", p / "katimage-results" / "report.json"):
        if cand.is_file():
            try:
                rep = json.loads(cand.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise InputError(f"{cand}: not a readable report.json ({exc}); re-run 'katimage {p}'") from None
            if not isinstance(rep, dict) or "katimage_report" not in rep:
                raise InputError(f"{cand}: not a katimage report (no 'katimage_report' key); give a report.json "
                                 "that 'katimage FOLDER' wrote")
            return rep, cand
    raise InputError(f"{p}: no report.json (looked in {p}, {p / 'report.json'}, {p / 'katimage-results' / 'report.json'}); "
                     f"run 'katimage {p}' first")


def lammps_gamma_J_m2(gamma_J_m2: float) -> float:
    """LAMMPS ``jkr`` surface energy ``gamma`` for a work of adhesion Gamma: Gamma / 2."""
    if not (math.isfinite(gamma_J_m2) and gamma_J_m2 > 0):
        raise InputError(f"Gamma = {gamma_J_m2!r} J/m2 must be finite and > 0")
    return 0.5 * gamma_J_m2


def lammps_jkr_force_N(a_m, gamma_lammps_J_m2: float, E_eff_Pa: float, R_eff_m: float):
    """LAMMPS' documented JKR normal force at contact radius ``a_m`` [N] (tension negative).

    ``4 E a^3 / (3 R) - 2 pi a^2 sqrt(4 gamma E / (pi a))`` (pair_granular.rst, model jkr).
    """
    import numpy as np

    a = np.asarray(a_m, dtype=np.float64)
    return 4.0 * E_eff_Pa * a**3 / (3.0 * R_eff_m) - 2.0 * math.pi * a**2 * np.sqrt(
        4.0 * gamma_lammps_J_m2 * E_eff_Pa / (math.pi * a))


def _primary(report: dict) -> list[dict]:
    return [r for r in report.get("impacts", []) if r.get("primary") and r.get("gamma_J_m2") is not None]


def material_card(report: dict) -> dict[str, Any]:
    """The DEM material card of a batch report (JSON-ready).

    Raises
    ------
    InputError
        The report has no Gamma (every impact refused): there is nothing to export.
    """
    rows = _primary(report)
    if not rows:
        raise InputError("the report has no Gamma (no impact gave a d_C): nothing to export; see its verdicts")
    cons = (report.get("consistency") or {}).get("combined")
    if cons:
        gamma = {"value_J_m2": cons["gamma_J_m2"], "interval_J_m2": cons["interval_J_m2"], "u_J_m2": cons["u_J_m2"],
                 "confidence": cons["confidence"], "status": cons["status"],
                 "source": f"weighted mean of {cons['n']} impact(s) with the uncertainty budget (Eq. 12)"}
    else:
        r = rows[0]
        gamma = {"value_J_m2": r["gamma_J_m2"], "interval_J_m2": r.get("gamma_interval_J_m2"), "u_J_m2": None,
                 "confidence": r.get("confidence"), "status": r.get("status"),
                 "source": f"impact {r['name']} (Eq. 12), no budget"}
    gamma["definition"] = "work of adhesion w (JKR), the paper's Gamma; J/m2"
    gamma["per_impact"] = [{k: r.get(k) for k in ("name", "velocity_m_s", "estimator", "gamma_J_m2", "gamma_interval_J_m2",
                                                   "gamma_interval_stat_J_m2")} for r in rows]
    spread = [r for r in report.get("impacts", []) if r.get("estimator") == "survival_fit" and r.get("gamma_cv") is not None]
    gamma["spread_between_particles"] = [
        {"impact": r["name"], "cv": r["gamma_cv"], "cv_interval": r.get("gamma_cv_interval"),
         "mean_J_m2": r.get("gamma_mean_J_m2"), "sd_J_m2": r.get("gamma_sd_J_m2"),
         "quantiles_J_m2": r.get("gamma_quantiles_J_m2"), "source": "survival_fit (distribution of Gamma across particles)"}
        for r in spread]
    mats = report["materials"]
    psd = {}
    for name, s in report.get("counts", {}).get("sets", {}).items():
        st = (s.get("psd") or {}).get("stats") or {}
        if st:
            psd[name] = {k: st.get(k) for k in ("x10_3", "x50_3", "x90_3", "x10_0", "x50_0", "x90_0")}
    ricm = report.get("ricm") or {}
    return {
        "katimage_dem_card": 1,
        "title": report.get("title") or report.get("folder"),
        "gamma": gamma,
        "ricm": ({"gamma_mean_J_m2": ricm.get("gamma_mean_J_m2"), "gamma_sd_J_m2": ricm.get("gamma_sd_J_m2"),
                  "interval_J_m2": ricm.get("gamma_expanded_interval_J_m2") or ricm.get("gamma_interval_J_m2"),
                  "n": ricm.get("n")} if ricm.get("gamma_mean_J_m2") is not None else None),
        "particle": mats["particle"],
        "substrate": mats["substrate"],
        "K_Pa": mats["K_Pa"],
        "E_eff_Pa": _pair(mats).E_star_Pa,
        "psd_um": psd,
        "psd_note": "x10/x50/x90 of Q3 (_3, volume) and Q0 (_0, number) [um], per image set; 'before' is the powder",
        "lammps_jkr_gamma_J_m2": lammps_gamma_J_m2(gamma["value_J_m2"]),
        "liggghts_note": "LIGGGHTS cohesionEnergyDensity (sjkr/sjkr2, J/m3) is a different quantity: Gamma is not "
                         "written there",
    }


def _pair(mats: dict):
    from katimage.physics import ContactPair, material_from_table

    return ContactPair(material_from_table(mats["particle"], where="report particle"),
                       material_from_table(mats["substrate"], where="report substrate"))


def _p(x) -> str:
    """A number in a LAMMPS command, to 12 significant digits."""
    return f"{x:.12g}"


def _g(x) -> str:
    return "n/a" if x is None else f"{x:.6g}"


def lammps_snippet(card: dict) -> str:
    """Commented LAMMPS input (``units si``, ``pair_style granular``, ``jkr``) for the card's pair.

    Type 1 is the particle, type 2 the substrate (a wall or a frozen layer of atoms).
    The damping and friction coefficients are not measured by the KAT: they are LAMMPS
    variables the user must define (LAMMPS stops on an undefined variable).
    """
    g = card["gamma"]
    p, s = card["particle"], card["substrate"]
    gl = card["lammps_jkr_gamma_J_m2"]
    iv = g.get("interval_J_m2") or [None, None]
    x = card["psd_um"].get("before") or next(iter(card["psd_um"].values()), {})
    lines = [
        f"# katimage DEM material card: {card['title']}",
        f"# particle (type 1): {p['name']}, rho = {_g(p['rho_kg_m3'])} kg/m3, E = {_g(p['E_Pa'])} Pa, nu = {_g(p['nu'])}",
        f"# substrate (type 2): {s['name']}, E = {_g(s['E_Pa'])} Pa, nu = {_g(s['nu'])}",
        f"# Gamma (work of adhesion w, {g['source']}) = {_g(g['value_J_m2'])} J/m2, "
        f"{100 * (g.get('confidence') or 0.9):.0f} % interval [{_g(iv[0])}, {_g(iv[1])}] J/m2, status {g.get('status')}",
    ]
    for sp in g.get("spread_between_particles", []):
        lines.append(f"# spread between particles (survival_fit, impact {sp['impact']}): CV = {_g(sp['cv'])}, "
                     f"sd = {_g(sp['sd_J_m2'])} J/m2")
    if x:
        lines.append(f"# particle PSD (Q3): x10 = {_g(x.get('x10_3'))} um, x50 = {_g(x.get('x50_3'))} um, "
                     f"x90 = {_g(x.get('x90_3'))} um (radii for create_atoms/fix pour are half of these)")
    lines += [
        "# LAMMPS jkr takes the surface energy gamma (pull-off force 3 pi gamma R, pair_granular.rst);",
        f"# JKR's work of adhesion is w = 2 gamma, so gamma = Gamma / 2 = {_g(gl)} J/m2.",
        "# Mixing: E_eff = 1 / ((1-nu1^2)/E1 + (1-nu2^2)/E2) (the K of Eq. 4 is 4/3 E_eff), gamma_12 = sqrt(gamma_11 gamma_22).",
        "# The KAT measured the particle-substrate pair only: gamma_11 = gamma_22 = Gamma/2 makes gamma_12 = Gamma/2;",
        "# for your own particle-particle gamma_11, set gamma_22 = (Gamma/2)^2 / gamma_11.",
        "# Not measured by the KAT: define the restitution coefficient and friction before these lines:",
        "#   variable e_n equal <restitution>    variable mu_t equal <sliding friction>",
        "units si",
        "atom_style sphere",
        "comm_modify vel yes",
        "pair_style granular",
        f"pair_coeff 1 1 jkr {_p(p['E_Pa'])} ${{e_n}} {_p(p['nu'])} {_p(gl)} damping tsuji tangential mindlin NULL 1.0 ${{mu_t}}",
        f"pair_coeff 2 2 jkr {_p(s['E_Pa'])} ${{e_n}} {_p(s['nu'])} {_p(gl)} damping tsuji tangential mindlin NULL 1.0 ${{mu_t}}",
        "# Do not put Gamma into LIGGGHTS' cohesionEnergyDensity (sjkr, J/m3): a different quantity.",
    ]
    return "\n".join(lines) + "\n"


def card_json(card: dict) -> str:
    return json.dumps(card, indent=2, allow_nan=False) + "\n"
