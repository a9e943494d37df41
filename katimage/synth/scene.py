"""Scene descriptions as data: dataclasses that load from TOML tables and write back.

A particle-field scene file::

    [scene]
    type = "particles"
    shape_px = [1024, 1024]
    px_um = 1.0
    seed = 1

    [population]             # diameters in um, number-weighted
    distribution = "lognormal"
    median_um = 30.0
    gsd = 1.3                # geometric standard deviation
    min_um = 5.0             # optional truncation
    count = 300              # or coverage = 0.15 (areal fraction)

    [placement]
    edge = "avoid"           # or "allow": particles may be cut by the frame
    pairs_fraction = 0.1     # fraction of particles placed in touching pairs
    gap_um = 1.0             # minimum free gap between non-paired particles

    [[effects]]              # run in this order; nothing else runs
    use = "appearance"
    background = 0.8
    particle = 0.2

Every table is validated on loading; errors name the file, the key, the value and the
fix. :meth:`to_dict` writes a scene back (``load(scene.to_dict())`` gives an equal scene).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Mapping

from katimage._validate import check_number
from katimage.errors import ConfigError

__all__ = ["Population", "Placement", "FieldScene", "parse_effects", "table_to", "check_keys", "check_number"]


def check_keys(table: Mapping[str, Any], allowed, where: str) -> None:
    """Refuse unknown keys of a TOML table, listing the valid ones."""
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; valid keys are {', '.join(allowed)}")


def table_to(cls, table: Mapping[str, Any] | None, where: str):
    """Build dataclass ``cls`` from a TOML table (unknown keys refused, lists -> tuples)."""
    table = dict(table or {})
    names = [f.name for f in fields(cls)]
    check_keys(table, names, where)
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None


def _dict(obj) -> dict[str, Any]:
    out = {}
    for f in fields(obj):
        v = getattr(obj, f.name)
        if v is None:
            continue
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out


@dataclass(frozen=True)
class Population:
    """Particle diameters [um]: lognormal, uniform, or an explicit list.

    Parameters
    ----------
    distribution : {"lognormal", "uniform", "list"}
    median_um, gsd : float
        Lognormal median [um] and geometric standard deviation (>= 1; 1 = monodisperse).
    min_um, max_um : float, optional
        Bounds of the uniform distribution; truncation of the lognormal (by rejection).
    diameters_um : tuple of float
        The explicit list (``distribution = "list"``), one particle each.
    count : int, optional
        Number of particles (per field). Exactly one of ``count`` and ``coverage``
        (except for a list).
    coverage : float, optional
        Areal fraction of the field covered by particles, in (0, 0.6].
    """

    distribution: str = "lognormal"
    median_um: float | None = None
    gsd: float | None = None
    min_um: float | None = None
    max_um: float | None = None
    diameters_um: tuple | None = None
    count: int | None = None
    coverage: float | None = None

    def __post_init__(self) -> None:
        d = self.distribution
        need = {"lognormal": ("median_um", "gsd"), "uniform": ("min_um", "max_um"), "list": ("diameters_um",)}
        if d not in need:
            raise ConfigError(f"distribution = {d!r}; use \"lognormal\", \"uniform\" or \"list\"")
        missing = [k for k in need[d] if getattr(self, k) is None]
        if missing:
            raise ConfigError(f"distribution = {d!r} needs {', '.join(missing)}")
        for k in ("median_um", "min_um", "max_um"):
            if getattr(self, k) is not None:
                object.__setattr__(self, k, check_number(k, getattr(self, k), lo=0, lo_open=True))
        if self.gsd is not None:
            object.__setattr__(self, "gsd", check_number("gsd", self.gsd, lo=1.0))
        if self.min_um is not None and self.max_um is not None and self.max_um <= self.min_um:
            raise ConfigError(f"max_um = {self.max_um} must exceed min_um = {self.min_um}")
        if d == "list":
            if not self.diameters_um:
                raise ConfigError("diameters_um is empty; give at least one diameter")
            object.__setattr__(self, "diameters_um", tuple(check_number("diameters_um[]", v, lo=0, lo_open=True) for v in self.diameters_um))
            if self.count is not None or self.coverage is not None:
                raise ConfigError("distribution = \"list\" draws each listed diameter once; remove count/coverage")
            return
        if (self.count is None) == (self.coverage is None):
            raise ConfigError("give exactly one of count (particles per field) or coverage (areal fraction)")
        if self.count is not None:
            object.__setattr__(self, "count", check_number("count", self.count, lo=0, integer=True))
        if self.coverage is not None:
            object.__setattr__(self, "coverage", check_number("coverage", self.coverage, lo=0, lo_open=True, hi=0.6))

    def to_dict(self) -> dict[str, Any]:
        return _dict(self)


@dataclass(frozen=True)
class Placement:
    """Where particles go: random, non-overlapping, some in touching pairs.

    Parameters
    ----------
    edge : {"avoid", "allow"}
        "allow": centres anywhere in the frame, so particles may be cut by it.
    pairs_fraction : float
        Fraction of the particles placed in touching pairs (two particles in contact).
    gap_um : float
        Minimum free gap [um] between particles that are not a pair.
    max_tries : int
        Random positions tried per particle before the field counts as too crowded.
    """

    edge: str = "avoid"
    pairs_fraction: float = 0.0
    gap_um: float = 0.0
    max_tries: int = 500

    def __post_init__(self) -> None:
        if self.edge not in ("avoid", "allow"):
            raise ConfigError(f"edge = {self.edge!r}; use \"avoid\" or \"allow\"")
        object.__setattr__(self, "pairs_fraction", check_number("pairs_fraction", self.pairs_fraction, lo=0, hi=1))
        object.__setattr__(self, "gap_um", check_number("gap_um", self.gap_um, lo=0))
        object.__setattr__(self, "max_tries", check_number("max_tries", self.max_tries, lo=1, integer=True))

    def to_dict(self) -> dict[str, Any]:
        return _dict(self)


def parse_effects(items, where: str) -> tuple:
    """Effect plugins from a TOML array of tables ``[[effects]]`` (in order)."""
    from katimage.registry import create
    from katimage.synth.effects import Effect

    if items is None:
        return ()
    if not isinstance(items, (list, tuple)):
        raise ConfigError(f"{where}: effects must be an array of tables [[effects]] with use = NAME")
    out = []
    for i, item in enumerate(items):
        if isinstance(item, Effect):
            out.append(item)
        else:
            out.append(create("effect", item, where=f"{where} [[effects]] #{i + 1}"))
    return tuple(out)



def check_pixel_budget(shape_px) -> None:
    """Refuse a scene whose images katimage could not read back (the pixel budget of
    :func:`katimage.imageio.max_pixels`), before anything is allocated."""
    from katimage.imageio import max_pixels

    n, budget = int(shape_px[0]) * int(shape_px[1]), max_pixels()
    if n > budget:
        raise ConfigError(f"shape_px = {list(shape_px)!r}: {n:.3g} px per image exceed the pixel budget of {budget:.3g} "
                          "(the images would not be readable, and rendering would need "
                          f"{n * 8 * 4 / 2**30:.0f} GiB or more); use a smaller field or several fields")

@dataclass(frozen=True)
class FieldScene:
    """One field of view of particles (``[scene] type = "particles"``).

    Parameters
    ----------
    shape_px : (int, int)
        Image height and width [px].
    px_um : float
        Pixel size [um/px].
    seed : int
        Seed of every random draw (same seed -> byte-identical images).
    population : Population
    placement : Placement
    effects : tuple of Effect
        Run in this order; nothing else runs. No effects: the image is the coverage map
        (particles 1, background 0).
    supersample : int
        Sub-pixel grid of boundary pixels of non-circular outlines.
    """

    shape_px: tuple
    px_um: float
    seed: int
    population: Population
    placement: Placement = Placement()
    effects: tuple = ()
    supersample: int = 16

    type = "particles"

    def __post_init__(self) -> None:
        if not isinstance(self.shape_px, (list, tuple)) or len(self.shape_px) != 2:
            raise ConfigError(f"shape_px = {self.shape_px!r}: expected [height, width] in px")
        object.__setattr__(self, "shape_px", tuple(check_number("shape_px[]", v, lo=8, integer=True) for v in self.shape_px))
        check_pixel_budget(self.shape_px)
        object.__setattr__(self, "px_um", check_number("px_um", self.px_um, lo=0, lo_open=True))
        object.__setattr__(self, "seed", check_number("seed", self.seed, lo=0, integer=True))
        object.__setattr__(self, "supersample", check_number("supersample", self.supersample, lo=2, hi=64, integer=True))
        object.__setattr__(self, "effects", parse_effects(self.effects, "scene"))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "scene") -> "FieldScene":
        check_keys(data, ("scene", "population", "placement", "effects"), where)
        head = dict(data.get("scene", {}))
        head.pop("type", None)
        check_keys(head, ("shape_px", "px_um", "seed", "supersample"), f"{where} [scene]")
        for key in ("shape_px", "px_um", "seed"):
            if key not in head:
                raise ConfigError(f"{where} [scene]: {key} is required (e.g. shape_px = [1024, 1024], px_um = 1.0, seed = 1)")
        try:
            return cls(
                population=table_to(Population, data.get("population"), f"{where} [population]"),
                placement=table_to(Placement, data.get("placement"), f"{where} [placement]"),
                effects=parse_effects(data.get("effects"), where),
                **head,
            )
        except ConfigError as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith(where) else f"{where} [scene]: {msg}") from None

    def head_dict(self) -> dict[str, Any]:
        """The ``[scene]`` table."""
        return {"type": self.type, "shape_px": list(self.shape_px), "px_um": self.px_um, "seed": self.seed,
                "supersample": self.supersample}

    def to_dict(self) -> dict[str, Any]:
        return {
            "scene": self.head_dict(),
            "population": self.population.to_dict(),
            "placement": self.placement.to_dict(),
            "effects": [e.to_dict() for e in self.effects],
        }
