"""Elastic materials: the paper's Table 1, user materials, and the contact modulus (Eq. 4).

Examples
--------
>>> from katimage.physics.materials import material, contact_modulus_K
>>> K = contact_modulus_K(material("316L"), material("UPVC"))
>>> round(K / 1e9, 3)
4.334
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from katimage._validate import poisson_ratio, positive
from katimage.errors import ConfigError, InputError

__all__ = [
    "Material",
    "BUILTIN",
    "material",
    "material_from_table",
    "effective_modulus_Pa",
    "contact_modulus_K",
]


@dataclass(frozen=True)
class Material:
    """An isotropic elastic material.

    Parameters
    ----------
    name : str
        Display name.
    rho_kg_m3 : float
        Density [kg/m3], > 0.
    E_Pa : float
        Young's modulus [Pa], > 0.
    nu : float
        Poisson ratio, in (-1, 0.5).
    u_rho_kg_m3, u_E_Pa, u_nu : float or None, optional
        Standard uncertainties of the three properties (GUM sense); None: not declared
        (the uncertainty budget counts the value as exact and says so).
    distribution : {"normal", "rectangular"}
        How the Monte Carlo budget draws the properties: ``rectangular`` when the
        uncertainty comes from a range (u = half-width / sqrt(3)).
    source : str
        Where the values and their uncertainties come from.
    """

    name: str
    rho_kg_m3: float
    E_Pa: float
    nu: float
    u_rho_kg_m3: float | None = None
    u_E_Pa: float | None = None
    u_nu: float | None = None
    distribution: str = "normal"
    source: str = ""

    def __post_init__(self) -> None:
        where = f"material '{self.name}'"
        try:
            object.__setattr__(self, "rho_kg_m3", positive("rho_kg_m3", self.rho_kg_m3))
            object.__setattr__(self, "E_Pa", positive("E_Pa", self.E_Pa))
            object.__setattr__(self, "nu", poisson_ratio("nu", self.nu))
            for key in ("u_rho_kg_m3", "u_E_Pa", "u_nu"):
                if getattr(self, key) is not None:
                    object.__setattr__(self, key, positive(key, getattr(self, key), allow_zero=True))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
        if self.distribution not in ("normal", "rectangular"):
            raise InputError(f"{where}: distribution = {self.distribution!r}: use 'normal' or 'rectangular'")

    def uncertainty(self, key: str) -> float | None:
        """Standard uncertainty of ``"rho_kg_m3"``, ``"E_Pa"`` or ``"nu"`` (None: not declared)."""
        return getattr(self, f"u_{key}")

    def to_dict(self, *, uncertainty: bool = False) -> dict[str, Any]:
        """The values (TOML/JSON-ready); with ``uncertainty`` also the declared u, distribution and source."""
        out = {"name": self.name, "rho_kg_m3": self.rho_kg_m3, "E_Pa": self.E_Pa, "nu": self.nu}
        if not uncertainty:
            return out
        for key in ("u_rho_kg_m3", "u_E_Pa", "u_nu"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        if any(getattr(self, k) is not None for k in ("u_rho_kg_m3", "u_E_Pa", "u_nu")):
            out["distribution"] = self.distribution
        if self.source:
            out["source"] = self.source
        return out


def _rect_u(lo: float, hi: float, nominal: float) -> float:
    """Standard uncertainty of ``nominal`` for a value known only to lie in [lo, hi].

    The range's rectangular variance (GUM 4.3.7, half-width^2 / 3) plus the square of the
    nominal value's offset from the range's middle: the paper's values are kept as the
    best estimates (not moved to the middle), so the offset is an uncorrected known
    deviation counted in the uncertainty (cf. GUM F.2.4.5).
    """
    half, mid = (hi - lo) / 2.0, (hi + lo) / 2.0
    return (half * half / 3.0 + (nominal - mid) ** 2) ** 0.5


#: The paper's Table 1 (keys are lower-case; aliases below), nominal values as the paper
#: prints them. The uncertainties come from ranges of the material *class* (the paper does
#: not characterise its specimens): rectangular over the range, plus the nominal value's
#: offset from the range's middle (:func:`_rect_u`); each range is written next to its
#: source. They are typical datasheet/handbook values recalled for the class,
#: not certified measurements: replace them with your own specimens' data when you have it.
BUILTIN: dict[str, Material] = {
    "316l": Material(
        "316L stainless steel", 7980.0, 2.11e11, 0.3,
        # rho 7.90-8.00 g/cm3 and E 193-200 GPa: austenitic stainless 316/316L producer
        # datasheets (e.g. AK Steel / Outokumpu 316L product data) and the ASM Handbook
        # Vol. 1 class value; the paper's 211 GPa lies above them, so the range is taken
        # 193-215 GPa to hold both. nu 0.27-0.30 (same datasheets).
        u_rho_kg_m3=_rect_u(7900.0, 8000.0, 7980.0), u_E_Pa=_rect_u(1.93e11, 2.15e11, 2.11e11),
        u_nu=_rect_u(0.27, 0.30, 0.3),
        distribution="rectangular",
        source="Table 1 (paper); ranges: 316L producer datasheets / ASM Handbook class values "
               "(rho 7.90-8.00 g/cm3, E 193-215 GPa incl. the paper's 211, nu 0.27-0.30)",
    ),
    "borosilicate": Material(
        "borosilicate glass", 2510.0, 7.3e10, 0.2,
        # The glass of beads and slides is rarely specified: Schott Borofloat 33 datasheet
        # (rho 2.23 g/cm3, E 64 GPa, nu 0.20), soda-lime glass (about 2.50 g/cm3, 72 GPa,
        # 0.22) and Schott N-BK7 datasheet (2.51 g/cm3, 82 GPa, 0.206) span the class.
        u_rho_kg_m3=_rect_u(2230.0, 2510.0, 2510.0), u_E_Pa=_rect_u(6.4e10, 8.2e10, 7.3e10),
        u_nu=_rect_u(0.20, 0.22, 0.2),
        distribution="rectangular",
        source="Table 1 (paper); ranges: Schott Borofloat 33 and N-BK7 datasheets, soda-lime glass "
               "handbook values (rho 2.23-2.51 g/cm3, E 64-82 GPa, nu 0.20-0.22)",
    ),
    "upvc": Material(
        "UPVC film", 1440.0, 3.0e9, 0.3,
        # Rigid (unplasticised) PVC, polymer handbook / datasheet class range (e.g. the
        # Polymer Data Handbook and MatWeb's rigid-PVC class): E 2.4-4.1 GPa,
        # rho 1.30-1.45 g/cm3, nu 0.37-0.40; the paper's 0.3 lies below, so 0.30-0.40.
        u_rho_kg_m3=_rect_u(1300.0, 1450.0, 1440.0), u_E_Pa=_rect_u(2.4e9, 4.1e9, 3.0e9),
        u_nu=_rect_u(0.30, 0.40, 0.3),
        distribution="rectangular",
        source="Table 1 (paper); ranges: rigid-PVC polymer handbook / datasheet class "
               "(rho 1.30-1.45 g/cm3, E 2.4-4.1 GPa, nu 0.30-0.40 incl. the paper's 0.3)",
    ),
}
_ALIASES = {
    "316l stainless steel": "316l",
    "steel": "316l",
    "stainless": "316l",
    "glass": "borosilicate",
    "borosilicate glass": "borosilicate",
    "upvc film": "upvc",
    "pvc": "upvc",
}


def material(name: str) -> Material:
    """A built-in material by name (case-insensitive: "316L", "borosilicate", "UPVC").

    Raises
    ------
    ConfigError
        Unknown name; the message lists the built-in materials and how to give one.
    """
    key = str(name).strip().lower()
    key = _ALIASES.get(key, key)
    try:
        return BUILTIN[key]
    except KeyError:
        raise ConfigError(
            f"unknown material {name!r}; built-in: 316L, borosilicate, UPVC. "
            "Or give rho_kg_m3, E_Pa and nu (TOML table, or --particle-rho/-E/-nu flags)"
        ) from None


def material_from_table(table: Mapping[str, Any] | str, *, where: str = "material") -> Material:
    """A material from a TOML table: ``{material = "316L"}`` or ``{rho_kg_m3, E_Pa, nu}``.

    A table may name a built-in material and override some of its properties; the
    material's name then says so, by property, with the built-in value (``"316L stainless
    steel (overridden: E_Pa = 2e+11, built-in 2.11e+11)"``), so that every report that
    prints the material shows the override. An explicit ``name`` replaces that name.
    Uncertainties: ``u_rho_kg_m3``, ``u_E_Pa``, ``u_nu`` (standard uncertainties) or
    ``u_rho_rel``, ``u_E_rel``, ``u_nu_rel`` (relative to the value); ``distribution``
    ("normal" or "rectangular"), ``source``. Overriding a built-in value drops the
    built-in uncertainty of that value (it belonged to the built-in value) unless a
    ``u_`` key is given with it.
    """
    if isinstance(table, str):
        return material(table)
    t = dict(table)
    base = None
    if "material" in t:
        base = material(t.pop("material"))
    values = ("rho_kg_m3", "E_Pa", "nu")
    unc_keys = {f"u_{k}" for k in values} | {f"u_{k.split('_')[0]}_rel" for k in values}
    allowed = {*values, "name", "distribution", "source", *unc_keys}
    unknown = sorted(set(t) - allowed)
    if unknown:
        raise ConfigError(
            f"[{where}] has unknown key(s) {', '.join(unknown)}; use material = NAME or rho_kg_m3, E_Pa, nu "
            "(uncertainties: u_rho_kg_m3, u_E_Pa, u_nu or u_rho_rel, u_E_rel, u_nu_rel)"
        )
    if base is None:
        missing = [k for k in values if k not in t]
        if missing:
            raise ConfigError(
                f"[{where}] needs material = NAME (316L, borosilicate, UPVC) or all of rho_kg_m3, E_Pa, nu; "
                f"missing {', '.join(missing)}"
            )
        vals = {k: t[k] for k in values}
        unc = {k: None for k in values}
        name, dist, source = t.get("name", where), t.get("distribution", "normal"), t.get("source", "")
    else:
        vals = {k: t.get(k, getattr(base, k)) for k in values}
        unc = {k: (None if k in t else base.uncertainty(k)) for k in values}
        changed = [f"{k} = {t[k]:g}, built-in {getattr(base, k):g}" for k in values
                   if k in t and isinstance(t[k], (int, float)) and not isinstance(t[k], bool) and t[k] != getattr(base, k)]
        name = f"{base.name} (overridden: {'; '.join(changed)})" if changed else base.name
        name, dist = t.get("name", name), t.get("distribution", base.distribution)
        source = t.get("source", base.source + ("; values overridden in the configuration" if set(values) & set(t) else ""))
    for k in values:
        absolute, rel = f"u_{k}", f"u_{k.split('_')[0]}_rel"
        if absolute in t and rel in t:
            raise ConfigError(f"[{where}] gives both {absolute} and {rel}; keep one")
        if absolute in t:
            unc[k] = _number(t[absolute], f"[{where}] {absolute}")
        elif rel in t:
            unc[k] = _number(t[rel], f"[{where}] {rel}") * abs(_number(vals[k], f"[{where}] {k}"))
    return _build(name, vals, unc, dist, source, where)


def _number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{what} = {v!r}: expected a number")
    return float(v)


def _build(name, vals, unc, dist, source, where) -> Material:
    for key, v in vals.items():
        _number(v, f"[{where}] {key}")
    try:
        return Material(str(name), vals["rho_kg_m3"], vals["E_Pa"], vals["nu"], u_rho_kg_m3=unc["rho_kg_m3"],
                        u_E_Pa=unc["E_Pa"], u_nu=unc["nu"], distribution=str(dist), source=str(source))
    except InputError as exc:
        raise ConfigError(f"[{where}] {exc}") from None


def effective_modulus_Pa(m1: Material, m2: Material) -> float:
    """Effective modulus E* [Pa]: 1/E* = (1 - nu1^2)/E1 + (1 - nu2^2)/E2 (Eq. 4)."""
    return 1.0 / ((1.0 - m1.nu**2) / m1.E_Pa + (1.0 - m2.nu**2) / m2.E_Pa)


def contact_modulus_K(m1: Material, m2: Material) -> float:
    """JKR elastic constant K [Pa] = 4/3 E* (Eq. 4).

    Parameters
    ----------
    m1, m2 : Material
        Particle and substrate.

    Returns
    -------
    float
        K [Pa]. For 316L on UPVC, 4.334e9 Pa (the paper prints 4.33e9).
    """
    return 4.0 / 3.0 * effective_modulus_Pa(m1, m2)

