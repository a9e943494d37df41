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
    """

    name: str
    rho_kg_m3: float
    E_Pa: float
    nu: float

    def __post_init__(self) -> None:
        where = f"material '{self.name}'"
        try:
            object.__setattr__(self, "rho_kg_m3", positive("rho_kg_m3", self.rho_kg_m3))
            object.__setattr__(self, "E_Pa", positive("E_Pa", self.E_Pa))
            object.__setattr__(self, "nu", poisson_ratio("nu", self.nu))
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "rho_kg_m3": self.rho_kg_m3, "E_Pa": self.E_Pa, "nu": self.nu}


#: The paper's Table 1 (keys are lower-case; aliases below).
BUILTIN: dict[str, Material] = {
    "316l": Material("316L stainless steel", 7980.0, 2.11e11, 0.3),
    "borosilicate": Material("borosilicate glass", 2510.0, 7.3e10, 0.2),
    "upvc": Material("UPVC film", 1440.0, 3.0e9, 0.3),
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
    """
    if isinstance(table, str):
        return material(table)
    t = dict(table)
    base = None
    if "material" in t:
        base = material(t.pop("material"))
    allowed = {"rho_kg_m3", "E_Pa", "nu", "name"}
    unknown = sorted(set(t) - allowed)
    if unknown:
        raise ConfigError(
            f"[{where}] has unknown key(s) {', '.join(unknown)}; use material = NAME or rho_kg_m3, E_Pa, nu"
        )
    if base is None:
        missing = [k for k in ("rho_kg_m3", "E_Pa", "nu") if k not in t]
        if missing:
            raise ConfigError(
                f"[{where}] needs material = NAME (316L, borosilicate, UPVC) or all of rho_kg_m3, E_Pa, nu; "
                f"missing {', '.join(missing)}"
            )
        return _build(t.get("name", where), t["rho_kg_m3"], t["E_Pa"], t["nu"], where)
    changed = [f"{k} = {t[k]:g}, built-in {getattr(base, k):g}" for k in ("rho_kg_m3", "E_Pa", "nu")
               if k in t and isinstance(t[k], (int, float)) and not isinstance(t[k], bool) and t[k] != getattr(base, k)]
    name = f"{base.name} (overridden: {'; '.join(changed)})" if changed else base.name
    return _build(
        t.get("name", name),
        t.get("rho_kg_m3", base.rho_kg_m3),
        t.get("E_Pa", base.E_Pa),
        t.get("nu", base.nu),
        where,
    )


def _build(name, rho, E, nu, where) -> Material:
    for key, v in (("rho_kg_m3", rho), ("E_Pa", E), ("nu", nu)):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(f"[{where}] {key} = {v!r}: expected a number")
    try:
        return Material(str(name), rho, E, nu)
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

