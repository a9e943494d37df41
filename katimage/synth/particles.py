"""Particle fields: draw a population, place it, rasterise it exactly, apply the effects.

Scene type ``"particles"`` (see :mod:`katimage.synth.scene` for the file format).

Random streams: every draw comes from its own generator seeded with
``[seed, stream, ...]`` (:func:`stream`), so that, e.g., adding an image effect does not
change the particle positions, and the same seed gives byte-identical images.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from katimage.errors import ConfigError
from katimage.jsonio import write_json
from katimage.synth.effects import EffectContext, apply_effects, apply_geometry
from katimage.synth.scene import FieldScene, Placement, Population
from katimage.synth.shapes import ParticleSet, rasterize
from katimage.table import Table

__all__ = [
    "FieldResult",
    "draw_diameters",
    "place",
    "render_particle_field",
    "render_image",
    "stream",
    "load",
    "render",
    "write",
]

# stream ids (the second entry of a generator's seed)
POPULATION, GEOMETRY, PLACEMENT, IMAGE, GAMMA, FATE, DUST, STATIC = range(1, 9)


def stream(seed: int, *keys: int) -> np.random.Generator:
    """The generator of one random stream of a scene: ``default_rng([seed, *keys])``."""
    return np.random.default_rng([int(seed), *map(int, keys)])


def draw_diameters(pop: Population, field_area_um2: float, rng: np.random.Generator) -> np.ndarray:
    """Particle diameters [um] of one field, in drawing order.

    Parameters
    ----------
    pop : Population
    field_area_um2 : float
        Area of the field [um^2] (for ``coverage``).
    rng : numpy.random.Generator

    Returns
    -------
    (n,) ndarray
    """
    if pop.distribution == "list":
        return np.array(pop.diameters_um, dtype=np.float64)

    def batch(m: int) -> np.ndarray:
        out = np.zeros(0)
        for _ in range(10_000):
            if out.size >= m:
                break
            if pop.distribution == "lognormal":
                d = pop.median_um * np.exp(np.log(pop.gsd) * rng.standard_normal(max(m, 64)))
                keep = np.ones(d.size, bool)
                if pop.min_um is not None:
                    keep &= d >= pop.min_um
                if pop.max_um is not None:
                    keep &= d <= pop.max_um
                d = d[keep]
            else:
                d = rng.uniform(pop.min_um, pop.max_um, size=max(m, 64))
            out = np.concatenate([out, d])
        else:
            raise ConfigError(
                f"[population] min_um = {pop.min_um}, max_um = {pop.max_um} keep almost no diameters of the "
                f"lognormal (median_um = {pop.median_um}, gsd = {pop.gsd}); widen the bounds"
            )
        return out[:m]

    if pop.count is not None:
        return batch(pop.count)
    target = pop.coverage * field_area_um2
    d = np.zeros(0)
    while np.sum(np.pi / 4 * d**2) < target:
        d = np.concatenate([d, batch(256)])
    k = int(np.searchsorted(np.cumsum(np.pi / 4 * d**2), target)) + 1
    return d[:k]


def place(
    d_px: np.ndarray,
    bound_px: np.ndarray,
    shape_px: tuple[int, int],
    placement: Placement,
    px_um: float,
    rng: np.random.Generator,
    *,
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    round_: np.ndarray | None = None,
    where: str = "placement",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random non-overlapping positions (random sequential addition, largest first).

    Parameters
    ----------
    d_px, bound_px : (n,) ndarray
        Diameters and bounding radii [px] of the particles to place.
    shape_px : (int, int)
    placement : Placement
    px_um : float
    rng : numpy.random.Generator
    obstacles : (y_px, x_px, bound_px) arrays, optional
        Particles already in the field (kept clear of, with the gap).
    round_ : (n,) bool ndarray, optional
        Circles: a touching pair is then in exact contact (else the bounding circles touch).

    Returns
    -------
    y_px, x_px : (n,) ndarray
    pair : (n,) int ndarray
        Index of the touching partner, -1 for single particles.

    Raises
    ------
    ConfigError
        The field is too crowded to place every particle.
    """
    n = len(d_px)
    H, W = shape_px
    gap = placement.gap_um / px_um
    avoid = placement.edge == "avoid"
    rad = np.where(round_ if round_ is not None else np.zeros(n, bool), 0.5 * d_px, bound_px)
    pair = np.full(n, -1, dtype=np.int64)
    n_pairs = int(round(placement.pairs_fraction * n / 2))
    perm = rng.permutation(n)
    for k in range(n_pairs):
        a, b = perm[2 * k], perm[2 * k + 1]
        pair[a], pair[b] = b, a
    units = [(i,) for i in range(n) if pair[i] < 0] + [(perm[2 * k], perm[2 * k + 1]) for k in range(n_pairs)]
    units.sort(key=lambda u: -sum(bound_px[i] for i in u))
    m0 = 0 if obstacles is None else len(obstacles[0])
    PY, PX, PB = (np.empty(m0 + n) for _ in range(3))
    if m0:
        PY[:m0], PX[:m0], PB[:m0] = obstacles
    m = m0
    y, x = np.zeros(n), np.zeros(n)

    def inside(cy, cx, b):
        if avoid:
            return b <= cy <= H - b and b <= cx <= W - b
        return 0 <= cy < H and 0 <= cx < W

    def free(cy, cx, b):
        return m == 0 or bool(np.all(np.hypot(PY[:m] - cy, PX[:m] - cx) >= PB[:m] + b + gap))

    for done, u in enumerate(units):
        for _ in range(placement.max_tries):
            lo = bound_px[u[0]] if avoid else 0.0
            cy = rng.uniform(lo, H - lo) if H > 2 * lo else -1.0
            cx = rng.uniform(lo, W - lo) if W > 2 * lo else -1.0
            if not inside(cy, cx, bound_px[u[0]]) or not free(cy, cx, bound_px[u[0]]):
                continue
            if len(u) == 2:
                phi = rng.uniform(0, 2 * np.pi)
                dist = rad[u[0]] + rad[u[1]]
                cy2, cx2 = cy + dist * np.sin(phi), cx + dist * np.cos(phi)
                if not inside(cy2, cx2, bound_px[u[1]]) or not free(cy2, cx2, bound_px[u[1]]):
                    continue
            break
        else:
            raise ConfigError(
                f"{where}: the field is too crowded: placed {done} of {len(units)} particles (or pairs) "
                f"in {placement.max_tries} tries each; lower count/coverage, gap_um or pairs_fraction, "
                "or enlarge shape_px"
            )
        y[u[0]], x[u[0]] = cy, cx
        PY[m], PX[m], PB[m] = cy, cx, bound_px[u[0]]
        m += 1
        if len(u) == 2:
            y[u[1]], x[u[1]] = cy2, cx2
            PY[m], PX[m], PB[m] = cy2, cx2, bound_px[u[1]]
            m += 1
    return y, x, pair


def to_output(image: np.ndarray, ctx: EffectContext) -> np.ndarray:
    """Cast to uint8/uint16 when a ``bit_depth`` effect ran, else keep float64."""
    bits = ctx.info.get("bit_depth")
    if bits is None:
        return image
    return image.astype(np.uint8 if bits <= 8 else np.uint16)


def render_image(ps: ParticleSet, shape_px, px_um: float, effects, rng: np.random.Generator, *,
                 field_seed: int = 0, supersample: int = 16, info: Mapping[str, Any] | None = None):
    """Rasterise placed particles and run the image effects.

    Returns
    -------
    image : (M, N) ndarray
        float64, or uint8/uint16 after a ``bit_depth`` effect.
    area_in_frame_px : (n,) ndarray
    edge : (n,) bool ndarray
    """
    cov, area, edge = rasterize(ps, shape_px, supersample=supersample)
    ctx = EffectContext(rng, px_um, {"particles": ps, "coverage": cov, "field_seed": int(field_seed), **(info or {})})
    image = apply_effects(cov.copy(), effects, ctx)
    return to_output(image, ctx), area, edge


def shaped_particles(d_um: np.ndarray, scene: FieldScene, rng: np.random.Generator) -> ParticleSet:
    """Unplaced particles of diameters ``d_um`` after the scene's geometry effects."""
    ps = ParticleSet(np.zeros(d_um.size), np.zeros(d_um.size), d_um / scene.px_um)
    return apply_geometry(ps, scene.effects, EffectContext(rng, scene.px_um, {}))


def particle_truth(ps: ParticleSet, px_um: float, area_px: np.ndarray, edge: np.ndarray, pair: np.ndarray) -> Table:
    """Truth table of drawn particles (um; centre = area centroid of the outline)."""
    cy, cx = ps.centroid_px()
    return Table({
        "id": np.arange(len(ps)),
        "y_um": cy * px_um,
        "x_um": cx * px_um,
        "d_um": ps.d_px * px_um,
        "d_px": ps.d_px,
        "aspect": ps.aspect,
        "angle_rad": ps.angle_rad,
        "pair": pair,
        "edge": edge,
        "area_in_frame_um2": area_px * px_um**2,
    })


@dataclass
class FieldResult:
    """A rendered particle field: ``image`` ((M, N) ndarray) and its ``truth`` Table."""

    scene: FieldScene
    image: np.ndarray
    truth: Table


def render_particle_field(scene: FieldScene) -> tuple[np.ndarray, Table]:
    """Render one particle field.

    Parameters
    ----------
    scene : FieldScene

    Returns
    -------
    image : (M, N) ndarray
        float64 (the coverage map when there are no effects), or uint8/uint16 after a
        ``bit_depth`` effect.
    truth : Table
        One row per particle: ``id, y_um, x_um`` (area centroid), ``d_um`` (area-equivalent
        diameter of the drawn outline), ``d_px, aspect, angle_rad, pair`` (touching partner
        or -1), ``edge`` (cut by the frame), ``area_in_frame_um2`` (rendered coverage).

    Examples
    --------
    >>> from katimage.synth import FieldScene, Population
    >>> scene = FieldScene((64, 64), 1.0, 1, Population("list", diameters_um=(10.0,)))
    >>> image, truth = render_particle_field(scene)
    >>> round(float(image.sum()) / (3.141592653589793 * 25), 6)
    1.0
    """
    H, W = scene.shape_px
    d_um = draw_diameters(scene.population, H * W * scene.px_um**2, stream(scene.seed, POPULATION))
    ps = shaped_particles(d_um, scene, stream(scene.seed, GEOMETRY))
    y, x, pair = place(ps.d_px, ps.bound_px, scene.shape_px, scene.placement, scene.px_um,
                       stream(scene.seed, PLACEMENT), round_=ps.is_round)
    ps = ps.moved(y, x)
    image, area, edge = render_image(ps, scene.shape_px, scene.px_um, scene.effects, stream(scene.seed, IMAGE),
                                     field_seed=scene.seed, supersample=scene.supersample)
    return image, particle_truth(ps, scene.px_um, area, edge, pair)


def truth_rows(table: Table) -> list[dict[str, Any]]:
    """JSON-ready rows of a truth table."""
    return list(table.rows())


# -- scene-type protocol (see katimage.synth) ---------------------------------
def load(data: Mapping[str, Any], *, where: str = "scene") -> FieldScene:
    """Scene type "particles": the scene from a parsed TOML document."""
    return FieldScene.from_dict(data, where=where)


def render(scene: FieldScene) -> FieldResult:
    """Scene type "particles": render it."""
    image, truth = render_particle_field(scene)
    return FieldResult(scene, image, truth)


def write(result: FieldResult, outdir: Path) -> list[Path]:
    """Scene type "particles": ``field.tif`` and ``truth.json`` in ``outdir``."""
    from katimage.imageio import write_tiff

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    img = outdir / "field.tif"
    write_tiff(img, result.image, result.scene.px_um)
    truth = outdir / "truth.json"
    write_json(truth, {
        "type": "particles",
        "px_um": result.scene.px_um,
        "shape_px": list(result.scene.shape_px),
        "image": img.name,
        "note": "d_um is the area-equivalent diameter of the drawn outline; y_um/x_um its area centroid "
                "(pixel i spans [i, i+1) px)",
        "scene": result.scene.to_dict(),
        "particles": truth_rows(result.truth),
    })
    return [img, truth]
