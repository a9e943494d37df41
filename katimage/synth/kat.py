"""A whole synthetic Kinetic Adhesion Test: fields before, and after each impact.

Scene type ``"kat"``. One dispersion is imaged in ``fields`` fields of view; then each
impact (in order: the paper's cases A then B) removes the particles that Eq. 12 says
detach. The after images show the same fields (same geometry, same substrate texture),
so particles can be matched one to one. Scene file::

    [scene]
    type = "kat"
    shape_px = [1024, 1024]
    px_um = 1.05
    seed = 7
    fields = 4

    [population]            # per field (see katimage.synth.scene)
    [placement]
    [[effects]]             # applied to every image

    [particle]
    material = "316L"       # or rho_kg_m3, E_Pa, nu
    [substrate]
    material = "UPVC"
    [adhesion]
    gamma_J_m2 = 17.0
    gamma_cv = 0.0          # per-particle lognormal scatter of Gamma (mean gamma_J_m2)

    [[impact]]
    name = "A"
    velocity_m_s = 1.40     # or drop_height_m

    [nuisance]              # optional
    dust_per_field = 5      # dust specks added to each after image
    dust_min_um = 2.0
    dust_max_um = 8.0
    stuck_fraction = 0.0    # of the particles that should detach, fraction that stay
    moved_fraction = 0.0    # ... fraction that move elsewhere in the field instead

Criterion: particle i (area-equivalent diameter d_i, its own Gamma_i) stays at impact
velocity v iff ``d_i < d_C(Gamma_i, v)`` (:meth:`ContactPair.dc_from_gamma`, Eq. 12).
The true ``d_C`` of an impact is Eq. 12's critical diameter for the scene's Gamma.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from katimage.errors import ConfigError
from katimage.jsonio import write_json
from katimage.synth import particles as P
from katimage.synth.scene import FieldScene, check_number, check_keys, table_to
from katimage.synth.shapes import ParticleSet, random_harmonics
from katimage.table import Table

__all__ = ["Impact", "Nuisance", "KatScene", "KatPopulations", "KatExperiment", "KatTables", "kat_populations",
           "kat_tables", "simulate_kat_experiment", "load", "render", "write"]

FATES = ("stays", "stuck", "moved", "detached", "gone")
#: stream id of the table-level measurement (positions, size noise); beside those of katimage.synth.particles
_TABLES = 9


@dataclass(frozen=True)
class Impact:
    """One impact: ``name`` and ``velocity_m_s`` or ``drop_height_m`` (v = sqrt(2 g h))."""

    name: str
    velocity_m_s: float | None = None
    drop_height_m: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or "/" in self.name:
            raise ConfigError(f"name = {self.name!r}: give each impact a short name (\"A\", \"B\")")
        if (self.velocity_m_s is None) == (self.drop_height_m is None):
            raise ConfigError(f"impact {self.name!r}: give exactly one of velocity_m_s or drop_height_m")
        for k in ("velocity_m_s", "drop_height_m"):
            if getattr(self, k) is not None:
                object.__setattr__(self, k, check_number(k, getattr(self, k), lo=0, lo_open=True))

    @property
    def v_m_s(self) -> float:
        from katimage.physics import velocity_from_drop_height

        return self.velocity_m_s if self.velocity_m_s is not None else float(velocity_from_drop_height(self.drop_height_m))

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in (("name", self.name), ("velocity_m_s", self.velocity_m_s),
                                  ("drop_height_m", self.drop_height_m)) if v is not None}


@dataclass(frozen=True)
class Nuisance:
    """Misdetection-like nuisances of the after images (all off by default)."""

    dust_per_field: int = 0
    dust_min_um: float = 1.0
    dust_max_um: float = 5.0
    stuck_fraction: float = 0.0
    moved_fraction: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "dust_per_field", check_number("dust_per_field", self.dust_per_field, lo=0, integer=True))
        for k in ("dust_min_um", "dust_max_um"):
            object.__setattr__(self, k, check_number(k, getattr(self, k), lo=0, lo_open=True))
        if self.dust_max_um < self.dust_min_um:
            raise ConfigError(f"dust_max_um = {self.dust_max_um} is below dust_min_um = {self.dust_min_um}")
        for k in ("stuck_fraction", "moved_fraction"):
            object.__setattr__(self, k, check_number(k, getattr(self, k), lo=0, hi=1))
        if self.stuck_fraction + self.moved_fraction > 1:
            raise ConfigError("stuck_fraction + moved_fraction must not exceed 1")

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class KatScene:
    """A KAT experiment (``[scene] type = "kat"``).

    Parameters
    ----------
    field : FieldScene
        Geometry, pixel size, seed, per-field population, placement and effects.
    fields : int
        Number of fields of view.
    particle, substrate : dict
        Material tables (``{"material": "316L"}`` or ``{"rho_kg_m3", "E_Pa", "nu"}``),
        written unchanged to ``kat.toml``.
    gamma_J_m2 : float
        Adhesive energy of the scene [J/m2].
    impacts : tuple of Impact
        In order.
    gamma_cv : float
        Coefficient of variation of the per-particle Gamma (lognormal, mean gamma_J_m2).
    nuisance : Nuisance
    ricm : dict, optional
        The ``[ricm]`` table of the batch's ``kat.toml`` (RICM contact images kept beside
        the experiment, rendered from their own ``type = "ricm"`` scene): written
        unchanged to ``kat.toml`` (the batch validates it).
    """

    field: FieldScene
    fields: int
    particle: Mapping[str, Any]
    substrate: Mapping[str, Any]
    gamma_J_m2: float
    impacts: tuple
    gamma_cv: float = 0.0
    nuisance: Nuisance = Nuisance()
    ricm: Mapping[str, Any] | None = None

    type = "kat"

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", check_number("fields", self.fields, lo=1, integer=True))
        object.__setattr__(self, "gamma_J_m2", check_number("gamma_J_m2", self.gamma_J_m2, lo=0, lo_open=True))
        object.__setattr__(self, "gamma_cv", check_number("gamma_cv", self.gamma_cv, lo=0, hi=2))
        imps = tuple(i if isinstance(i, Impact) else table_to(Impact, i, "[[impact]]") for i in self.impacts)
        if not imps:
            raise ConfigError("a KAT scene needs at least one [[impact]] with name and velocity_m_s")
        names = [i.name for i in imps]
        if len(set(names)) != len(names):
            raise ConfigError(f"impact names {names} repeat; give each [[impact]] its own name")
        object.__setattr__(self, "impacts", imps)
        for role in ("particle", "substrate"):
            tbl = getattr(self, role)
            object.__setattr__(self, role, {"material": tbl} if isinstance(tbl, str) else dict(tbl))
        if self.ricm is not None and not (isinstance(self.ricm, Mapping) and "images" in self.ricm):
            raise ConfigError(f"[ricm] = {self.ricm!r}: give a table with images = \"FOLDER\" (+ the batch's [ricm] keys)")
        self.pair  # validates the materials

    @property
    def pair(self):
        """The ContactPair (particle on substrate)."""
        from katimage.physics import ContactPair, material_from_table

        return ContactPair(material_from_table(self.particle, where="particle"),
                           material_from_table(self.substrate, where="substrate"))

    @property
    def gamma_median_J_m2(self) -> float:
        """Median of the per-particle Gamma [J/m2]: ``gamma_J_m2 / sqrt(1 + gamma_cv**2)`` (lognormal, mean gamma_J_m2)."""
        return self.gamma_J_m2 / float(np.sqrt(1.0 + self.gamma_cv**2))

    def dc_um(self, impact: Impact) -> float:
        """True critical diameter of an impact [um]: Eq. 12 for the scene Gamma."""
        return float(self.pair.dc_from_gamma(self.gamma_J_m2, impact.v_m_s)) * 1e6

    def image_dirs(self) -> dict[str, str]:
        """Folder of each image set: "before", then "after" (one impact) or "after_NAME"."""
        one = len(self.impacts) == 1
        return {"before": "before", **{i.name: "after" if one else f"after_{i.name}" for i in self.impacts}}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "scene") -> "KatScene":
        check_keys(data, ("scene", "population", "placement", "effects", "particle", "substrate", "adhesion",
                          "impact", "nuisance", "ricm"), where)
        head = dict(data.get("scene", {}))
        fields_ = head.pop("fields", 1)
        for key in ("particle", "substrate", "adhesion", "impact"):
            if key not in data:
                raise ConfigError(f"{where}: a KAT scene needs [{key}] (see katimage.synth.kat)")
        adhesion = dict(data["adhesion"])
        check_keys(adhesion, ("gamma_J_m2", "gamma_cv"), f"{where} [adhesion]")
        if "gamma_J_m2" not in adhesion:
            raise ConfigError(f"{where} [adhesion]: gamma_J_m2 is required")
        fs = FieldScene.from_dict({**{k: data[k] for k in ("population", "placement", "effects") if k in data},
                                   "scene": head}, where=where)
        try:
            return cls(field=fs, fields=fields_, particle=data["particle"], substrate=data["substrate"],
                       gamma_J_m2=adhesion["gamma_J_m2"], gamma_cv=adhesion.get("gamma_cv", 0.0),
                       impacts=tuple(data["impact"]),
                       nuisance=table_to(Nuisance, data.get("nuisance"), f"{where} [nuisance]"),
                       ricm=dict(data["ricm"]) if "ricm" in data else None)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        d = self.field.to_dict()
        d["scene"] = {**d["scene"], "type": self.type, "fields": self.fields}
        d.update(particle=dict(self.particle), substrate=dict(self.substrate),
                 adhesion={"gamma_J_m2": self.gamma_J_m2, "gamma_cv": self.gamma_cv},
                 impact=[i.to_dict() for i in self.impacts], nuisance=self.nuisance.to_dict())
        if self.ricm is not None:
            d["ricm"] = dict(self.ricm)
        return d


@dataclass
class KatPopulations:
    """Truth populations of a KAT scene, without images (the cheap, table-level path).

    Attributes
    ----------
    d_um : (n,) ndarray
        Area-equivalent diameters of every particle before the first impact.
    field : (n,) int ndarray
        Field of view of each particle.
    gamma_J_m2 : (n,) ndarray
        Per-particle Gamma.
    fate : dict of str to (n,) str ndarray
        Per impact: "stays" (Eq. 12 criterion), "stuck" (should detach, stays),
        "moved" (should detach, lands elsewhere in its field), "detached", or "gone"
        (left at an earlier impact).
    dc_um, v_m_s : dict of str to float
        True d_C (Eq. 12, scene Gamma) and velocity per impact.
    dust_d_um, dust_field : dict of str to ndarray
        Dust specks of each impact's after images.
    """

    d_um: np.ndarray
    field: np.ndarray
    gamma_J_m2: np.ndarray
    fate: dict[str, np.ndarray]
    dc_um: dict[str, float]
    v_m_s: dict[str, float]
    dust_d_um: dict[str, np.ndarray] = field(default_factory=dict)
    dust_field: dict[str, np.ndarray] = field(default_factory=dict)

    def stays(self, impact: str) -> np.ndarray:
        """(n,) bool: at its original place after ``impact``."""
        return np.isin(self.fate[impact], ("stays", "stuck"))

    def present(self, impact: str) -> np.ndarray:
        """(n,) bool: in the after images of ``impact`` (stays, stuck or moved)."""
        return np.isin(self.fate[impact], ("stays", "stuck", "moved"))

    def before_d_um(self) -> np.ndarray:
        """Diameters in the before images [um]."""
        return self.d_um.copy()

    def after_d_um(self, impact: str, *, nuisance: bool = True) -> np.ndarray:
        """Diameters in the after images of ``impact`` [um] (with the dust specks when ``nuisance``)."""
        d = self.d_um[self.present(impact)]
        return np.concatenate([d, self.dust_d_um.get(impact, np.zeros(0))]) if nuisance else d


def _gammas(spec: KatScene, n: int, seed: int) -> np.ndarray:
    if spec.gamma_cv == 0:
        return np.full(n, spec.gamma_J_m2)
    s = np.sqrt(np.log1p(spec.gamma_cv**2))
    return spec.gamma_J_m2 * np.exp(s * P.stream(seed, P.GAMMA).standard_normal(n) - 0.5 * s * s)


def kat_populations(spec: KatScene, *, seed: int | None = None, n_particles: int | None = None) -> KatPopulations:
    """Who stays at each impact: the truth populations only, no images (milliseconds).

    Parameters
    ----------
    spec : KatScene
    seed : int, optional
        Overrides the scene's seed.
    n_particles : int, optional
        Draw this many particles in all (one field) instead of the scene's per-field
        population count/coverage.

    Returns
    -------
    KatPopulations
        The same populations :func:`simulate_kat_experiment` images (same seed, no
        ``n_particles``).
    """
    seed = spec.field.seed if seed is None else int(seed)
    H, W = spec.field.shape_px
    area = H * W * spec.field.px_um**2
    pop, nf = spec.field.population, spec.fields
    if n_particles is not None:
        pop, nf = replace(pop, count=int(n_particles), coverage=None), 1
    ds = [P.draw_diameters(pop, area, P.stream(seed, P.POPULATION, f)) for f in range(nf)]
    d = np.concatenate(ds)
    fld = np.concatenate([np.full(x.size, f) for f, x in enumerate(ds)]).astype(np.int64)
    g = _gammas(spec, d.size, seed)
    pair, nz = spec.pair, spec.nuisance
    present = np.ones(d.size, bool)
    fate, dc, v, dust_d, dust_f = {}, {}, {}, {}, {}
    for j, imp in enumerate(spec.impacts):
        v[imp.name] = imp.v_m_s
        dc[imp.name] = spec.dc_um(imp)
        crit = d < np.asarray(pair.dc_from_gamma(g, imp.v_m_s)) * 1e6
        u = P.stream(seed, P.FATE, j).random(d.size)
        f = np.full(d.size, "detached", dtype="<U8")
        f[crit] = "stays"
        f[~crit & (u < nz.stuck_fraction)] = "stuck"
        f[~crit & (u >= nz.stuck_fraction) & (u < nz.stuck_fraction + nz.moved_fraction)] = "moved"
        f[~present] = "gone"
        fate[imp.name] = f
        present = np.isin(f, ("stays", "stuck", "moved"))
        rng = P.stream(seed, P.DUST, j)
        dust_d[imp.name] = rng.uniform(nz.dust_min_um, nz.dust_max_um, nz.dust_per_field * nf)
        dust_f[imp.name] = np.repeat(np.arange(nf), nz.dust_per_field)
    return KatPopulations(d, fld, g, fate, dc, v, dust_d, dust_f)


@dataclass
class KatTables:
    """Particle tables of a KAT experiment as ``katimage measure`` writes them, without images.

    Attributes
    ----------
    before : Table
        Particles of the before fields (``katimage.table`` schema).
    after : dict of str to Table
        Per impact name, the particles of its after fields (dust specks included).
    populations, after_populations : KatPopulations
        Truth of the before fields and of the after fields (the same object for the same fields).
    area_before_mm2, area_after_mm2 : float
        Imaged area of the before and of the after fields [mm2].
    same_fields : bool
        The after fields are the before fields (particles can be matched by position).
    """

    before: Table
    after: dict[str, Table]
    populations: KatPopulations
    after_populations: KatPopulations
    area_before_mm2: float
    area_after_mm2: float
    same_fields: bool


def _measured_table(d_um, fld, y_um, x_um, spec: KatScene, rng, d_rel_sd: float, min_px_per_d: float) -> Table:
    """Measure-schema rows of round particles at given centroids (size noise, edge flags, ML weights)."""
    from katimage.segment.geometry import ml_weights

    H, W = spec.field.shape_px
    px = spec.field.px_um
    n = d_um.size
    d = d_um * np.maximum(1.0 + d_rel_sd * rng.standard_normal(n), 0.05)
    r = d / 2
    reach = r + 0.5 * px  # a drawn disc covers pixel 0 (centre at px / 2) when its centre lies within this
    edge = (y_um < reach) | (x_um < reach) | (y_um > H * px - reach) | (x_um > W * px - reach)
    ext_px = np.minimum(d / px, min(H, W) - 1.0)
    return Table({
        "image": np.array([f"field_{f:02d}.tif" for f in fld], dtype=object),
        "label": np.arange(1, n + 1), "y_um": y_um, "x_um": x_um, "d_um": d, "d_count_um": d,
        "area_um2": np.pi / 4 * d * d, "px_per_d": d / px, "edge": edge, "resolved": d / px >= min_px_per_d,
        "ml_weight": ml_weights(ext_px, ext_px, W, H, edge),
        "px_um": np.full(n, px), "image_h_px": np.full(n, H, dtype=np.int64), "image_w_px": np.full(n, W, dtype=np.int64),
    })


def _uniform_positions(fld: np.ndarray, spec: KatScene, rng) -> tuple[np.ndarray, np.ndarray]:
    H, W = spec.field.shape_px
    return rng.uniform(0, H * spec.field.px_um, fld.size), rng.uniform(0, W * spec.field.px_um, fld.size)


def _after_table(pops: KatPopulations, spec: KatScene, name: str, pos, rng, d_rel_sd, min_px_per_d):
    """After-impact table of ``pops``: staying particles in place, moved ones elsewhere, dust specks."""
    y, x = pos
    fate = pops.fate[name]
    here = pops.present(name)
    y, x = y.copy(), x.copy()
    jitter = d_rel_sd * pops.d_um  # re-measured centroids scatter like the sizes
    y += jitter * rng.standard_normal(y.size)
    x += jitter * rng.standard_normal(x.size)
    mv = fate == "moved"
    y[mv], x[mv] = _uniform_positions(pops.field[mv], spec, rng)
    dd, df = pops.dust_d_um[name], pops.dust_field[name]
    dy, dx = _uniform_positions(df, spec, rng)
    return _measured_table(np.concatenate([pops.d_um[here], dd]), np.concatenate([pops.field[here], df]),
                           np.concatenate([y[here], dy]), np.concatenate([x[here], dx]), spec, rng,
                           d_rel_sd, min_px_per_d)


def kat_tables(
    spec: KatScene,
    *,
    seed: int | None = None,
    d_rel_sd: float = 0.0,
    after_seed: int | None = None,
    after_spec: KatScene | None = None,
    min_px_per_d: float = 10.0,
) -> KatTables:
    """Particle tables before and after each impact, as a measurement of :func:`kat_populations` (no images).

    Parameters
    ----------
    spec : KatScene
    seed : int, optional
        Overrides the scene's seed.
    d_rel_sd : float
        Relative sd of the measured diameter (drawn anew for every image set; the fate
        is decided on the true diameter); re-measured centroids scatter by ``d_rel_sd * d``.
    after_seed : int, optional
        The after images show *other* fields of the same powder: their populations are
        :func:`kat_populations` of ``after_spec`` (default ``spec``) with this seed.
        Default: the after images show the before fields (same positions).
    after_spec : KatScene, optional
        Scene of the other after fields (e.g. more fields); needs ``after_seed``.
    min_px_per_d : float
        ``resolved`` is ``d / px_um >= min_px_per_d``.

    Returns
    -------
    KatTables

    Notes
    -----
    Particles are round, at uniform centroids in their field (no overlap check); a
    particle whose disk crosses the border is an edge particle (``ml_weight = 0``), the
    others carry their Miles-Lantuejoul weight. Images are named ``field_NN.tif`` in
    every set, as :func:`write` names them. A field where nothing is left has no row:
    give its area (``area_after_mm2``) when reading the tables.

    Examples
    --------
    >>> from katimage.synth import load_scene
    >>> from katimage.synth.kat import kat_tables
    >>> spec = load_scene({"scene": {"type": "kat", "shape_px": [512, 512], "px_um": 1.0, "seed": 1},
    ...     "population": {"median_um": 20.0, "gsd": 1.3, "min_um": 10.0, "count": 50},
    ...     "particle": {"material": "316L"}, "substrate": {"material": "UPVC"},
    ...     "adhesion": {"gamma_J_m2": 10.0}, "impact": [{"name": "A", "velocity_m_s": 1.4}]})
    >>> t = kat_tables(spec, d_rel_sd=0.01)
    >>> len(t.before), len(t.after["A"]) < len(t.before)
    (50, True)
    """
    if not (np.isfinite(d_rel_sd) and 0 <= d_rel_sd < 1):
        raise ConfigError(f"d_rel_sd = {d_rel_sd!r} must lie in [0, 1)")
    if after_spec is not None and after_seed is None:
        raise ConfigError("after_spec describes other after fields: give after_seed too")
    seed = spec.field.seed if seed is None else int(seed)
    pops = kat_populations(spec, seed=seed)
    pos = _uniform_positions(pops.field, spec, P.stream(seed, _TABLES, 0))
    before = _measured_table(pops.d_um, pops.field, *pos, spec, P.stream(seed, _TABLES, 1), d_rel_sd, min_px_per_d)
    a_spec = spec if after_spec is None else after_spec
    if after_seed is None:
        a_pops, a_pos, a_seed = pops, pos, seed
    else:
        a_seed = int(after_seed)
        a_pops = kat_populations(a_spec, seed=a_seed)
        a_pos = _uniform_positions(a_pops.field, a_spec, P.stream(a_seed, _TABLES, 0))
    after = {imp.name: _after_table(a_pops, a_spec, imp.name, a_pos, P.stream(a_seed, _TABLES, 2 + j),
                                    d_rel_sd, min_px_per_d)
             for j, imp in enumerate(a_spec.impacts)}

    def area(s):
        return s.fields * s.field.shape_px[0] * s.field.shape_px[1] * s.field.px_um**2 * 1e-6

    return KatTables(before, after, pops, a_pops, area(spec), area(a_spec), after_seed is None)


@dataclass
class KatExperiment:
    """Images and truth of a simulated KAT experiment.

    Attributes
    ----------
    scene : KatScene
    populations : KatPopulations
    before : list of (M, N) ndarray
        One image per field.
    after : dict of str to list of (M, N) ndarray
        Per impact name, one image per field (same fields as ``before``).
    truth : Table
        Per particle: ``id, field, y_um, x_um, d_um, gamma_J_m2, edge, pair`` and, per
        impact NAME, ``fate_NAME``, ``stays_NAME`` and the position ``y_um_NAME, x_um_NAME``
        after it (moved particles move; NaN once gone).
    dust : Table
        ``impact, field, y_um, x_um, d_um`` of the dust specks.
    """

    scene: KatScene
    populations: KatPopulations
    before: list
    after: dict
    truth: Table
    dust: Table


def _dust(d_um: np.ndarray, px_um: float, rng) -> ParticleSet:
    k = np.arange(2, 7)
    return ParticleSet(np.zeros(d_um.size), np.zeros(d_um.size), d_um / px_um,
                       harm_c=random_harmonics(d_um.size, 0.12, k, 1.0, rng), harm_k=k)


def simulate_kat_experiment(spec: KatScene) -> KatExperiment:
    """Render every field before and after each impact.

    Parameters
    ----------
    spec : KatScene

    Returns
    -------
    KatExperiment
    """
    fs, seed, px = spec.field, spec.field.seed, spec.field.px_um
    pops = kat_populations(spec)
    n = pops.d_um.size
    names = [i.name for i in spec.impacts]
    cy, cx = np.full(n, np.nan), np.full(n, np.nan)
    edge, pair_all = np.zeros(n, bool), np.full(n, -1, dtype=np.int64)
    pos_after = {nm: (np.full(n, np.nan), np.full(n, np.nan)) for nm in names}
    before, after = [], {nm: [] for nm in names}
    dust_rows = []
    single = replace(fs.placement, pairs_fraction=0.0)
    for f in range(spec.fields):
        idx = np.flatnonzero(pops.field == f)
        ps = P.shaped_particles(pops.d_um[idx], fs, P.stream(seed, P.GEOMETRY, f))
        y, x, pair = P.place(ps.d_px, ps.bound_px, fs.shape_px, fs.placement, px, P.stream(seed, P.PLACEMENT, f),
                             round_=ps.is_round, where=f"field {f}")
        ps = ps.moved(y, x)
        field_seed = int(P.stream(seed, P.STATIC, f).integers(2**62))
        img, _, e = P.render_image(ps, fs.shape_px, px, fs.effects, P.stream(seed, P.IMAGE, f, 0),
                                   field_seed=field_seed, supersample=fs.supersample)
        before.append(img)
        a, b = ps.centroid_px()
        cy[idx], cx[idx], edge[idx] = a * px, b * px, e
        pair_all[idx] = np.where(pair >= 0, idx[np.maximum(pair, 0)], -1)
        cur = ps
        for j, nm in enumerate(names):
            fate = pops.fate[nm][idx]
            keep = np.isin(fate, ("stays", "stuck"))
            mv = fate == "moved"
            yy, xx = cur.y_px.copy(), cur.x_px.copy()
            if np.any(mv):
                rng = P.stream(seed, P.PLACEMENT, f, j + 1)
                bnd = cur.bound_px
                ny, nx, _ = P.place(cur.d_px[mv], bnd[mv], fs.shape_px, single, px, rng,
                                    obstacles=(yy[keep], xx[keep], bnd[keep]), where=f"field {f}, impact {nm}")
                yy[mv], xx[mv] = ny, nx
            cur = cur.moved(yy, xx)
            here = keep | mv
            dsel = pops.dust_field[nm] == f
            dust = _dust(pops.dust_d_um[nm][dsel], px, P.stream(seed, P.DUST, j, f + 1))
            if len(dust):
                dy, dx, _ = P.place(dust.d_px, dust.bound_px, fs.shape_px, single, px, P.stream(seed, P.DUST, j, f + 1, 1),
                                    obstacles=(yy[here], xx[here], cur.bound_px[here]), where=f"field {f} dust")
                dust = dust.moved(dy, dx)
                ddy, ddx = dust.centroid_px()
                for k in range(len(dust)):
                    dust_rows.append((nm, f, ddy[k] * px, ddx[k] * px, dust.d_px[k] * px))
            shown = ParticleSet.concat([cur.take(here), dust])
            img, _, _ = P.render_image(shown, fs.shape_px, px, fs.effects, P.stream(seed, P.IMAGE, f, j + 1),
                                       field_seed=field_seed, supersample=fs.supersample)
            after[nm].append(img)
            a, b = cur.centroid_px()
            pos_after[nm][0][idx[here]], pos_after[nm][1][idx[here]] = a[here] * px, b[here] * px
    cols: dict[str, Any] = {"id": np.arange(n), "field": pops.field, "y_um": cy, "x_um": cx, "d_um": pops.d_um,
                            "gamma_J_m2": pops.gamma_J_m2, "edge": edge, "pair": pair_all}
    for nm in names:
        cols[f"fate_{nm}"] = pops.fate[nm]
        cols[f"stays_{nm}"] = pops.stays(nm)
        cols[f"y_um_{nm}"], cols[f"x_um_{nm}"] = pos_after[nm]
    dust_t = Table({k: np.array([r[i] for r in dust_rows]) if dust_rows else np.zeros(0)
                    for i, k in enumerate(("impact", "field", "y_um", "x_um", "d_um"))})
    return KatExperiment(spec, pops, before, after, Table(cols), dust_t)


# -- scene-type protocol (see katimage.synth) ---------------------------------
def load(data: Mapping[str, Any], *, where: str = "scene") -> KatScene:
    """Scene type "kat": the scene from a parsed TOML document."""
    return KatScene.from_dict(data, where=where)


def render(spec: KatScene) -> KatExperiment:
    """Scene type "kat": simulate it."""
    return simulate_kat_experiment(spec)


def kat_toml(spec: KatScene) -> dict[str, Any]:
    """The experiment file the batch reads (``kat.toml``)."""
    dirs = spec.image_dirs()
    doc = {
        "particle": dict(spec.particle),
        "substrate": dict(spec.substrate),
        "calibration": {"px_um": spec.field.px_um},
        "before": {"images": dirs["before"]},
        "impact": [{**i.to_dict(), "images": dirs[i.name]} for i in spec.impacts],
    }
    if spec.ricm is not None:
        doc["ricm"] = dict(spec.ricm)
    return doc


def kat_toml_text(spec: KatScene) -> str:
    """``kat.toml`` as text, with one ``[[impact]]`` table per impact."""
    from katimage.tomlio import dumps_toml

    doc = kat_toml(spec)
    impacts = doc.pop("impact")
    ricm = doc.pop("ricm", None)
    text = "# written by katimage synth (synthetic KAT experiment; the truth is in truth.json)\n"
    text += dumps_toml(doc)
    for imp in impacts:
        text += "\n[[impact]]\n" + dumps_toml(imp)
    if ricm is not None:
        text += "\n" + dumps_toml({"ricm": ricm})
    return text


def truth_dict(exp: KatExperiment) -> dict[str, Any]:
    """The content of ``truth.json``."""
    spec, pops = exp.scene, exp.populations
    dirs = spec.image_dirs()
    names = [i.name for i in spec.impacts]
    parts = []
    for row in exp.truth.rows():
        item = {k: row[k] for k in ("id", "field", "y_um", "x_um", "d_um", "gamma_J_m2", "edge", "pair")}
        item["impacts"] = {}
        for nm in names:
            rec = {"stays": row[f"stays_{nm}"], "fate": row[f"fate_{nm}"]}
            if row[f"fate_{nm}"] == "moved":
                rec.update(y_um=row[f"y_um_{nm}"], x_um=row[f"x_um_{nm}"])
            item["impacts"][nm] = rec
        parts.append(item)
    impacts = []
    for imp in spec.impacts:
        nm = imp.name
        impacts.append({**imp.to_dict(), "velocity_m_s": imp.v_m_s, "images": dirs[nm], "d_c_um": pops.dc_um[nm],
                        "n_present_before": int(np.sum(pops.fate[nm] != "gone")),
                        "n_stays": int(np.sum(pops.stays(nm))),
                        **{f"n_{k}": int(np.sum(pops.fate[nm] == k)) for k in ("stuck", "moved", "detached")},
                        "n_dust": int(pops.dust_d_um[nm].size)})
    return {
        "type": "kat",
        "px_um": spec.field.px_um,
        "shape_px": list(spec.field.shape_px),
        "fields": spec.fields,
        "images": [f"field_{f:02d}.tif" for f in range(spec.fields)],
        "gamma_J_m2": spec.gamma_J_m2,
        "gamma_cv": spec.gamma_cv,
        "materials": spec.pair.to_dict(),
        "impacts": impacts,
        "criterion": "particle stays iff d_um < d_C(gamma_J_m2 of the particle, v) (Eq. 12); d_c_um uses the "
                     "scene gamma_J_m2; d_um is the area-equivalent diameter of the drawn outline",
        "particles": parts,
        "dust": list(exp.dust.rows()),
        "scene": spec.to_dict(),
    }


def write(exp: KatExperiment, outdir: Path) -> list[Path]:
    """Scene type "kat": image folders, ``kat.toml`` and ``truth.json`` in ``outdir``."""
    from katimage.imageio import atomic_write, write_tiff

    outdir = Path(outdir)
    spec = exp.scene
    dirs = spec.image_dirs()
    written = []
    for key, images in [("before", exp.before)] + [(i.name, exp.after[i.name]) for i in spec.impacts]:
        folder = outdir / dirs[key]
        folder.mkdir(parents=True, exist_ok=True)
        for f, img in enumerate(images):
            path = folder / f"field_{f:02d}.tif"
            write_tiff(path, img, spec.field.px_um)
            written.append(path)
    with atomic_write(outdir / "kat.toml", "w", encoding="utf-8") as fh:
        fh.write(kat_toml_text(spec))
    write_json(outdir / "truth.json", truth_dict(exp))
    return written + [outdir / "kat.toml", outdir / "truth.json"]
