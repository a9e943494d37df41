"""Uncertainty budgets of Gamma (GUM first order and GUM Supplement 1 Monte Carlo).

Eq. 12 (KAT route) and Eq. 14 (RICM route) are written as measurement models
``Gamma = f(x_1, ..., x_n)`` over declared inputs (:class:`Input`: value, standard
uncertainty, distribution). :func:`propagate` then computes

- the sensitivity coefficient ``c_i = df/dx_i`` of every input, by a central difference
  of the model itself (the model calls the functions of :mod:`katimage.physics`, so no
  exponent is typed in here);
- the contribution ``c_i u(x_i)`` of each input to u(Gamma) and the combined standard
  uncertainty ``u_c = sqrt(sum (c_i u_i)^2)`` (inputs uncorrelated, GUM Eq. 10);
- the expanded interval ``Gamma +/- k u_c`` at the requested coverage (normal ``k``);
- a Monte Carlo propagation (GUM-S1: inputs drawn from their distributions, the model
  evaluated on every draw) giving ``u_MC`` and the probabilistically symmetric interval,
  and the relative difference of ``u_MC`` from ``u_c`` (the first-order validation of S1
  Sec. 8 with a stated tolerance, :data:`MC_TOLERANCE`).

Inputs of the KAT route (:func:`eq12_inputs`): d_C with its statistics (the estimator's
interval, as before), the pixel scale (``u_px_rel``), the residual sizing bias at the
particles' px/d (:func:`sizing_uncertainty_rel`, from the project's accuracy table), the
impact velocity and the five material properties of Eq. 4 and 11.

References
----------
.. [1] JCGM 100:2008 (GUM), Evaluation of measurement data - Guide to the expression of
   uncertainty in measurement, Sec. 5.1 (law of propagation), 4.3.7 (rectangular), G.
.. [2] JCGM 101:2008 (GUM Supplement 1), Propagation of distributions using a Monte
   Carlo method, Sec. 7 (probabilistically symmetric interval), 8 (validation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Callable, Mapping, Sequence

import numpy as np

from katimage._validate import positive
from katimage.errors import InputError

__all__ = [
    "MC_TOLERANCE",
    "SIZING_ACCURACY",
    "Budget",
    "BudgetEntry",
    "Input",
    "budget_table",
    "eq12_budget",
    "eq12_inputs",
    "eq14_budget",
    "eq14_single_budget",
    "format_budget",
    "material_inputs",
    "propagate",
    "sizing_uncertainty_rel",
]

#: Largest accepted relative difference between the Monte Carlo and the first-order
#: combined standard uncertainty (the issue's acceptance, 5 %).
MC_TOLERANCE = 0.05

#: Sizing accuracy of the default pipeline on the realistic benchmark scenes, from
#: docs/accuracy_vs_time.md ("Particle sizing: every scene", rows "default pipeline |
#: realistic"): px per diameter -> (bias %, median |error| %). Scenes drawn by code that shares
#: nothing with katimage (tests/_truth_fields.py): highlight, limb shading, texture, halo,
#: gradient and vignetting, PSF 0.10-0.25 d, 35 % touching pairs, dust, shot and read noise.
#: On flat discs the same pipeline does better (-0.00 / 0.29 % at 10 px/d); the
#: realistic rows are used because the user's images are not flat discs. Regenerate both
#: together (``python benchmarks/accuracy_vs_time.py --quick``).
SIZING_ACCURACY = {
    5.0: (1.09, 1.97),
    7.0: (-0.12, 2.20),
    10.0: (0.49, 1.12),
    15.0: (0.62, 1.67),
    20.0: (-0.65, 1.27),
    40.0: (-0.79, 1.84),
}


def sizing_uncertainty_rel(px_per_d: float) -> float:
    """Relative standard uncertainty of the diameters from the residual sizing bias.

    Parameters
    ----------
    px_per_d : float
        Pixels per diameter of the particles near d_C.

    Returns
    -------
    float
        ``sqrt(b^2 + m^2)`` with ``b`` the measured bias and ``m`` the median per-particle
        error of :data:`SIZING_ACCURACY`, interpolated linearly in log(px/d) and held
        constant beyond the table's ends.

    Notes
    -----
    The bias is not subtracted: it was measured on the benchmark's scenes, not on the
    user's images. It is counted as an uncertainty, and the median per-particle error
    enters beside it as the scale by which the bias of other images may differ from the
    benchmark's (at 10 px/d the bias of single effects on flat discs ranges from -3.9 %,
    a bright halo, to +13.5 %, a PSF of 0.25 d, in the same page). Below 5 px/d the table's 5 px/d value is used and is an
    underestimate (particles are flagged unresolved there anyway).
    """
    p = positive("px_per_d", px_per_d)
    keys = np.array(sorted(SIZING_ACCURACY))
    vals = np.array([math.hypot(*SIZING_ACCURACY[k]) for k in keys]) / 100.0
    return float(np.interp(math.log(p), np.log(keys), vals))


@dataclass(frozen=True)
class Input:
    """One input quantity of a measurement model.

    Parameters
    ----------
    name : str
        Key of the input in the model's argument dict (e.g. ``"v_m_s"``).
    value : float
        Best estimate.
    u : float
        Standard uncertainty (>= 0).
    unit : str
    label : str
        Human-readable name for tables.
    distribution : {"normal", "rectangular"}
        For the Monte Carlo draws (rectangular: half-width ``sqrt(3) u``).
    source : str
        Where the value and its uncertainty come from.
    correlation_key : str or None
        Inputs of different budgets with the same key are the same quantity (a material
        constant, one calibration): their contributions are fully correlated when
        budgets are combined (:mod:`katimage.dc.combine`). None: independent.
    declared : bool
        False when no uncertainty was declared (u = 0 is then a gap, not a claim).
    domain : (lo, hi)
        Open interval of physically possible values (a diameter, a modulus: ``(0, inf)``;
        a Poisson ratio: ``(-1, 0.5)``). Monte Carlo draws outside it are discarded, and
        the share discarded is reported.
    """

    name: str
    value: float
    u: float
    unit: str = ""
    label: str = ""
    distribution: str = "normal"
    source: str = ""
    correlation_key: str | None = None
    declared: bool = True
    domain: tuple = (0.0, math.inf)

    def __post_init__(self):
        if not (math.isfinite(self.value) and math.isfinite(self.u) and self.u >= 0):
            raise InputError(f"uncertainty input {self.name}: value {self.value!r}, u {self.u!r} must be finite, u >= 0")
        if self.distribution not in ("normal", "rectangular"):
            raise InputError(f"uncertainty input {self.name}: distribution {self.distribution!r}")

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.u == 0:
            return np.full(n, self.value)
        if self.distribution == "rectangular":
            a = math.sqrt(3.0) * self.u
            return rng.uniform(self.value - a, self.value + a, n)
        return rng.normal(self.value, self.u, n)


@dataclass(frozen=True)
class BudgetEntry:
    """One row of a budget: an input, its sensitivity and its contribution to u(Gamma)."""

    input: str
    label: str
    value: float
    u: float
    unit: str
    sensitivity: float
    contribution_J_m2: float
    share: float
    distribution: str
    source: str
    correlation_key: str | None
    declared: bool

    def to_dict(self) -> dict:
        return {"input": self.input, "label": self.label, "value": self.value, "u": self.u, "unit": self.unit,
                "sensitivity": self.sensitivity, "contribution_J_m2": self.contribution_J_m2, "share": self.share,
                "distribution": self.distribution, "source": self.source, "correlation_key": self.correlation_key,
                "declared": self.declared}


@dataclass
class Budget:
    """A propagated budget: Gamma, u_c, expanded interval, entries, Monte Carlo check.

    Attributes
    ----------
    equation : str
        ``"Eq. 12"`` or ``"Eq. 14"``.
    gamma_J_m2, u_c_J_m2 : float
    confidence, k : float
        Coverage of the expanded interval and its coverage factor.
    interval_J_m2 : (lo, hi)
        ``gamma +/- k u_c`` (lower side clipped at 0).
    entries : list of BudgetEntry
    dominant : str
        Label of the input with the largest contribution.
    mc : dict
        ``n``, ``u_J_m2``, ``mean_J_m2``, ``interval_J_m2`` (probabilistically
        symmetric), ``rel_diff_u`` = u_MC / u_c - 1, ``agrees`` (within
        :data:`MC_TOLERANCE`), ``seed``.
    notes : list of str
        Inputs whose uncertainty was not declared, and other caveats.
    """

    equation: str
    gamma_J_m2: float
    u_c_J_m2: float
    confidence: float
    k: float
    interval_J_m2: tuple
    entries: list
    dominant: str
    mc: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    @property
    def u_rel(self) -> float:
        return self.u_c_J_m2 / self.gamma_J_m2

    def to_dict(self) -> dict:
        return {"equation": self.equation, "gamma_J_m2": self.gamma_J_m2, "u_c_J_m2": self.u_c_J_m2,
                "u_rel": self.u_rel, "confidence": self.confidence, "k": self.k,
                "interval_J_m2": list(self.interval_J_m2), "dominant": self.dominant,
                "budget": [e.to_dict() for e in self.entries], "monte_carlo": dict(self.mc), "notes": list(self.notes)}


def _coverage_factor(confidence: float) -> float:
    from scipy.special import ndtri

    if not 0 < confidence < 1:
        raise InputError(f"confidence = {confidence!r} must lie in (0, 1)")
    return float(ndtri(0.5 + confidence / 2.0))


def propagate(
    model: Callable[[Mapping[str, np.ndarray]], np.ndarray],
    inputs: Sequence[Input],
    *,
    equation: str = "",
    confidence: float = 0.9,
    n_mc: int = 100_000,
    seed: int = 0,
    rel_step: float = 1e-4,
) -> Budget:
    """First-order (GUM) and Monte Carlo (GUM-S1) propagation through ``model``.

    Parameters
    ----------
    model : callable
        ``model({name: value or ndarray}) -> Gamma`` [J/m2], vectorised over arrays.
    inputs : sequence of Input
    equation : str
        Label carried into the budget.
    confidence : float
        Coverage of the expanded and the Monte Carlo intervals.
    n_mc : int
        Monte Carlo draws (0: skip the Monte Carlo check).
    seed : int
        Seed of the draws.
    rel_step : float
        Central-difference step, as a fraction of u (or of |value| when u = 0).

    Returns
    -------
    Budget
    """
    k = _coverage_factor(confidence)
    names = [i.name for i in inputs]
    if len(set(names)) != len(names):
        raise InputError(f"uncertainty inputs must have distinct names: {names}")
    x0 = {i.name: float(i.value) for i in inputs}
    g0 = float(model(x0))
    entries = []
    for inp in inputs:
        h = rel_step * (inp.u if inp.u > 0 else max(abs(inp.value), 1e-300))
        xp, xm = dict(x0), dict(x0)
        xp[inp.name] += h
        xm[inp.name] -= h
        c = (float(model(xp)) - float(model(xm))) / (2.0 * h)
        entries.append((inp, c, c * inp.u))
    u_c = math.sqrt(sum(ci * ci for _, _, ci in entries))
    rows = [BudgetEntry(inp.name, inp.label or inp.name, inp.value, inp.u, inp.unit, c, ci,
                        (ci * ci / (u_c * u_c)) if u_c > 0 else 0.0, inp.distribution, inp.source,
                        inp.correlation_key, inp.declared) for inp, c, ci in entries]
    dominant = max(rows, key=lambda r: abs(r.contribution_J_m2)).label if rows and u_c > 0 else "none"
    notes = [f"{r.label}: no uncertainty declared (counted as exact)" for r in rows if not r.declared]
    b = Budget(equation, g0, u_c, confidence, k, (max(g0 - k * u_c, 0.0), g0 + k * u_c), rows, dominant, notes=notes)
    if n_mc > 0:
        rng = np.random.default_rng(seed)
        draws = {inp.name: inp.draw(rng, n_mc) for inp in inputs}
        inside = np.ones(n_mc, dtype=bool)
        for inp in inputs:
            lo, hi = inp.domain
            inside &= (draws[inp.name] > lo) & (draws[inp.name] < hi)
        n_out = int(n_mc - inside.sum())
        if n_out:
            draws = {k: v[inside] for k, v in draws.items()}
            b.notes.append(f"Monte Carlo: {n_out} of {n_mc} draws ({100 * n_out / n_mc:.3g} %) fell outside the inputs' "
                           "physical range and were discarded; a large share means an input's uncertainty is too "
                           "large for a normal model")
        if not inside.any():
            b.notes.append("Monte Carlo: no draw inside the inputs' physical range; no Monte Carlo check")
            return b
        with np.errstate(all="ignore"):
            g = np.asarray(model(draws), dtype=np.float64)
        g = g[np.isfinite(g)]
        a = (1.0 - confidence) / 2.0
        u_mc = float(np.std(g, ddof=1))
        rel = (u_mc / u_c - 1.0) if u_c > 0 else 0.0
        b.mc = {"n": int(g.size), "seed": seed, "mean_J_m2": float(np.mean(g)), "u_J_m2": u_mc,
                "interval_J_m2": [float(v) for v in np.quantile(g, [a, 1.0 - a])],
                "rel_diff_u": rel, "tolerance": MC_TOLERANCE, "agrees": bool(abs(rel) <= MC_TOLERANCE)}
        if not b.mc["agrees"]:
            b.notes.append(f"Monte Carlo u = {u_mc:.4g} J/m2 differs from the first-order {u_c:.4g} J/m2 by "
                           f"{100 * rel:+.1f} % (tolerance {100 * MC_TOLERANCE:.0f} %): the model is not linear over "
                           "the inputs' ranges; use the Monte Carlo interval")
    return b


# --- the two routes ---------------------------------------------------------------------------

_MAT_LABEL = {"rho_kg_m3": ("density", "kg/m3"), "E_Pa": ("Young's modulus", "Pa"), "nu": ("Poisson ratio", "")}


def material_inputs(pair, *, keys_particle=("rho_kg_m3", "E_Pa", "nu"), keys_substrate=("E_Pa", "nu")) -> list[Input]:
    """Inputs for the material properties of a ContactPair (names ``particle.E_Pa``, ...).

    Properties without a declared uncertainty enter with u = 0 and ``declared=False``.
    """
    out = []
    for role, mat, keys in (("particle", pair.particle, keys_particle), ("substrate", pair.substrate, keys_substrate)):
        for key in keys:
            u = mat.uncertainty(key)
            what, unit = _MAT_LABEL[key]
            out.append(Input(f"{role}.{key}", float(getattr(mat, key)), 0.0 if u is None else float(u), unit,
                             f"{what} of the {role} ({mat.name})", mat.distribution if u else "normal",
                             mat.source or "configuration", f"material:{role}:{mat.name}:{key}", u is not None,
                             (-1.0, 0.5) if key == "nu" else (0.0, math.inf)))
    return out


def _pair_K(x: Mapping) -> np.ndarray:
    """K of Eq. 4 from the material inputs, via katimage.physics (arrays allowed)."""
    from katimage.physics.materials import contact_modulus_K

    p = SimpleNamespace(E_Pa=np.asarray(x["particle.E_Pa"]), nu=np.asarray(x["particle.nu"]))
    s = SimpleNamespace(E_Pa=np.asarray(x["substrate.E_Pa"]), nu=np.asarray(x["substrate.nu"]))
    return contact_modulus_K(p, s)


def _eq12_model(break_at: str):
    from katimage.physics.kat import gamma_from_dc

    def model(x):
        d_m = np.asarray(x["d_c_um"]) * np.asarray(x["px_scale"]) * np.asarray(x["sizing"]) * 1e-6
        return gamma_from_dc(d_m, x["v_m_s"], _pair_K(x), x["particle.rho_kg_m3"], break_at)

    return model


def eq12_inputs(
    pair,
    *,
    d_c_um: float,
    u_d_c_um: float,
    v_m_s: float,
    u_v_m_s: float = 0.0,
    u_px_rel: float | None = None,
    px_per_d: float | None = None,
    u_sizing_rel: float | None = None,
    label: str = "",
    calibration_key: str = "kat",
    d_c_source: str = "estimator interval / (2 z)",
) -> list[Input]:
    """The inputs of Eq. 12: d_C (statistics), pixel scale, sizing bias, v, materials.

    Parameters
    ----------
    pair : ContactPair
    d_c_um, u_d_c_um : float
        d_C [um] and its standard uncertainty from the estimator's interval.
    v_m_s, u_v_m_s : float
        Impact velocity and its standard uncertainty [m/s].
    u_px_rel : float, optional
        Relative standard uncertainty of the pixel size (``[calibration] u_px_rel``);
        None: not declared.
    px_per_d : float, optional
        Pixels per diameter of the particles near d_C (for the sizing bias).
    u_sizing_rel : float, optional
        Override of :func:`sizing_uncertainty_rel` (for example from your own accuracy
        study).
    label : str
        Impact label (makes the d_C and velocity inputs independent between impacts).
    calibration_key : str
        Impacts sharing a calibration (and the sizing pipeline) share this key.
    """
    tag = f":{label}" if label else ""
    if u_sizing_rel is None and px_per_d is not None:
        u_sizing_rel = sizing_uncertainty_rel(px_per_d)
        s_src = f"docs/accuracy_vs_time.md, default pipeline at {px_per_d:.3g} px/d (bias and median error)"
    else:
        s_src = "given" if u_sizing_rel is not None else "not declared (no px/d known)"
    return [
        Input("d_c_um", d_c_um, u_d_c_um, "um", "d_C (estimator statistics)", "normal",
              d_c_source, f"dc{tag}"),
        Input("px_scale", 1.0, u_px_rel or 0.0, "1", "pixel size (calibration)", "normal",
              "[calibration] u_px_rel" if u_px_rel is not None else "not declared", f"px:{calibration_key}",
              u_px_rel is not None),
        Input("sizing", 1.0, u_sizing_rel or 0.0, "1", "sizing bias at the particles' px/d", "normal", s_src,
              f"sizing:{calibration_key}", u_sizing_rel is not None),
        Input("v_m_s", v_m_s, u_v_m_s, "m/s", "impact velocity", "normal",
              "sigma_velocity_m_s" if u_v_m_s > 0 else "not declared (sigma_velocity_m_s = 0)", f"v{tag}", u_v_m_s > 0),
        *material_inputs(pair),
    ]


def eq12_budget(pair, *, confidence: float = 0.9, n_mc: int = 100_000, seed: int = 0, break_at: str = "D",
                **kwargs) -> Budget:
    """Budget of Eq. 12 (``**kwargs``: :func:`eq12_inputs`)."""
    return propagate(_eq12_model(break_at), eq12_inputs(pair, **kwargs), equation="Eq. 12", confidence=confidence,
                     n_mc=n_mc, seed=seed)


def _eq14_model(a0_ref_um: float, R_ref_um: float):
    """Eq. 14 as a correction of a measured Gamma: G * f14(a0 s, R s, K) / f14(a0, R, K0)."""
    from katimage.physics.kat import gamma_from_a0

    def model(x):
        s = np.asarray(x["px_scale"])
        K = _pair_K(x)
        g = gamma_from_a0(a0_ref_um * s * 1e-6, R_ref_um * s * 1e-6, K)
        return np.asarray(x["gamma_stat_J_m2"]) * g / gamma_from_a0(a0_ref_um * 1e-6, R_ref_um * 1e-6, x["K0"])

    return model


def eq14_budget(
    pair,
    *,
    gamma_J_m2: float,
    u_stat_J_m2: float,
    a0_um: float,
    R_um: float,
    u_px_rel: float | None = None,
    confidence: float = 0.9,
    n_mc: int = 100_000,
    seed: int = 0,
    calibration_key: str = "ricm",
    stat_label: str = "Gamma (contact statistics)",
    stat_source: str = "sd of the per-contact Gamma / sqrt(n)",
) -> Budget:
    """Budget of Eq. 14 for a Gamma measured on contacts (a mean, or one contact).

    The statistics of a0 and R (the scatter of the per-contact Gamma, or one contact's
    u(a0) and u(R) propagated by :func:`eq14_single_inputs`) enter as ``gamma_stat``;
    the pixel scale (a0 and R scale together: Gamma ~ s^3 / s^2) and the materials (through
    K) are propagated through :func:`katimage.physics.gamma_from_a0` at a representative
    contact (``a0_um``, ``R_um``, e.g. the medians).
    """
    K0 = pair.K_Pa
    inputs = [
        Input("gamma_stat_J_m2", gamma_J_m2, u_stat_J_m2, "J/m2", stat_label, "normal", stat_source, None),
        Input("px_scale", 1.0, u_px_rel or 0.0, "1", "pixel size (calibration)", "normal",
              "[calibration] u_px_rel" if u_px_rel is not None else "not declared", f"px:{calibration_key}",
              u_px_rel is not None),
        *material_inputs(pair, keys_particle=("E_Pa", "nu")),
    ]
    model = _eq14_model(a0_um, R_um)
    return propagate(lambda x: model({**x, "K0": K0}), inputs, equation="Eq. 14", confidence=confidence,
                     n_mc=n_mc, seed=seed)


def eq14_single_budget(pair, *, a0_um: float, u_a0_um: float, d_um: float, u_d_um: float,
                       u_px_rel: float | None = None, confidence: float = 0.9, n_mc: int = 100_000,
                       seed: int = 0) -> Budget:
    """Budget of Eq. 14 for one contact: a0, the particle diameter, pixel scale, materials."""
    from katimage.physics.kat import gamma_from_a0

    def model(x):
        s = np.asarray(x["px_scale"])
        return gamma_from_a0(np.asarray(x["a0_um"]) * s * 1e-6, np.asarray(x["d_um"]) * s * 0.5e-6, _pair_K(x))

    inputs = [
        Input("a0_um", a0_um, u_a0_um, "um", "contact radius a0", "normal", "given", None),
        Input("d_um", d_um, u_d_um, "um", "particle diameter", "normal", "given", None),
        Input("px_scale", 1.0, u_px_rel or 0.0, "1", "pixel size (calibration)", "normal",
              "u_px_rel" if u_px_rel is not None else "not declared", "px:ricm", u_px_rel is not None),
        *material_inputs(pair, keys_particle=("E_Pa", "nu")),
    ]
    return propagate(model, inputs, equation="Eq. 14", confidence=confidence, n_mc=n_mc, seed=seed)


# --- rendering ------------------------------------------------------------------------------------


def budget_table(b: Budget | Mapping) -> list[dict]:
    """The budget as rows for a table widget or a report (napari, HTML): one dict per input.

    Keys: ``input``, ``label``, ``value``, ``u``, ``unit``, ``sensitivity``,
    ``contribution_J_m2``, ``share_percent``, ``source``; then a final row with
    ``input = "combined"`` (u_c and the expanded interval).
    """
    d = b.to_dict() if isinstance(b, Budget) else dict(b)
    rows = [{"input": e["input"], "label": e["label"], "value": e["value"], "u": e["u"], "unit": e["unit"],
             "sensitivity": e["sensitivity"], "contribution_J_m2": e["contribution_J_m2"],
             "share_percent": 100.0 * e["share"], "source": e["source"]} for e in d["budget"]]
    rows.append({"input": "combined", "label": f"combined u(Gamma), {d['equation']}", "value": d["gamma_J_m2"],
                 "u": d["u_c_J_m2"], "unit": "J/m2", "sensitivity": None, "contribution_J_m2": d["u_c_J_m2"],
                 "share_percent": 100.0,
                 "source": f"{100 * d['confidence']:.0f} % interval [{d['interval_J_m2'][0]:.4g}, "
                           f"{d['interval_J_m2'][1]:.4g}] J/m2 (k = {d['k']:.3g}); dominant: {d['dominant']}"})
    return rows


def format_budget(b: Budget | Mapping, indent: str = "  ") -> str:
    """Plain-text budget table (the CLI's ``--budget``)."""
    d = b.to_dict() if isinstance(b, Budget) else dict(b)
    lines = [f"{indent}uncertainty budget of Gamma ({d['equation']}, GUM first order):",
             f"{indent}  {'input':<44} {'value':>11} {'u':>10} {'sensitivity':>12} {'u_i(Gamma)':>11} {'share':>6}"]
    for e in d["budget"]:
        unit = f" {e['unit']}" if e["unit"] not in ("", "1") else ""
        flag = "" if e["declared"] else " (u not declared)"
        lines.append(f"{indent}  {(e['label'] + unit + flag)[:44]:<44} {e['value']:>11.4g} {e['u']:>10.3g} "
                     f"{e['sensitivity']:>12.4g} {e['contribution_J_m2']:>11.3g} {100 * e['share']:>5.1f}%")
    lines.append(f"{indent}  combined u(Gamma) = {d['u_c_J_m2']:.4g} J/m2 ({100 * d['u_rel']:.2f} %), "
                 f"{100 * d['confidence']:.0f} % expanded interval [{d['interval_J_m2'][0]:.4g}, "
                 f"{d['interval_J_m2'][1]:.4g}] J/m2 (k = {d['k']:.3g}); dominant term: {d['dominant']}")
    mc = d.get("monte_carlo") or {}
    if mc:
        lines.append(f"{indent}  Monte Carlo (GUM-S1, {mc['n']} draws): u = {mc['u_J_m2']:.4g} J/m2 "
                     f"({100 * mc['rel_diff_u']:+.1f} % vs first order, tolerance {100 * mc['tolerance']:.0f} %), "
                     f"interval [{mc['interval_J_m2'][0]:.4g}, {mc['interval_J_m2'][1]:.4g}] J/m2")
    for n in d.get("notes", []):
        lines.append(f"{indent}  note: {n}")
    return "\n".join(lines)
