"""The base class of synthetic-scene effects (plugins of kind ``effect``).

A scene lists its effects in order; exactly those run, in that order, and nothing
else. An effect that is not listed costs nothing: its module may not even be imported
(built-ins live in ``katimage.plugins.effects`` and are loaded on the first registry
lookup of kind ``effect``).

Image-level effects transform a float64 intensity image. Effects that act on the
particle geometry before rasterisation set ``acts_on = "geometry"`` and override
:meth:`Effect.shape` instead (see :mod:`katimage.synth.particles`). Within each phase the
scene's list order is kept; geometry effects always run before rasterisation, image
effects after it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from katimage.registry import Plugin

__all__ = ["Effect", "EffectContext", "apply_effects", "apply_geometry"]


@dataclass
class EffectContext:
    """What an effect may use besides the image.

    Attributes
    ----------
    rng : numpy.random.Generator
        The scene's generator (seeded): effects draw all randomness from it.
    px_um : float
        Pixel size [um/px].
    info : dict
        Scene-specific extras. Particle scenes set ``"particles"`` (the
        :class:`katimage.synth.shapes.ParticleSet` drawn, in px), ``"coverage"`` (the
        (M, N) coverage map before any image effect) and ``"field_seed"`` (an int fixed
        per field of view, for structure that must be the same in the before and after
        images, e.g. a substrate texture). The ``bit_depth`` effect sets ``"bit_depth"``.
    """

    rng: np.random.Generator
    px_um: float
    info: dict[str, Any] = field(default_factory=dict)


class Effect(Plugin):
    """Base class of effects. Subclasses are frozen dataclasses registered with ``@register``."""

    kind = "effect"
    #: "image" (transforms the rendered image) or "geometry" (reshapes particles before
    #: rasterisation, through :meth:`shape`).
    acts_on: ClassVar[str] = "image"

    def shape(self, particles, ctx: EffectContext):
        """Return the reshaped ParticleSet (geometry effects only)."""
        raise NotImplementedError(f"effect '{self.name}' does not act on particle geometry")

    def apply(self, image: np.ndarray, ctx: EffectContext) -> np.ndarray:
        """Return the transformed image ((M, N) float64; may be a new array)."""
        raise NotImplementedError(f"effect '{self.name}' does not act on images")


def apply_effects(image: np.ndarray, effects, ctx: EffectContext) -> np.ndarray:
    """Apply the image effects of ``effects`` in order; nothing else runs.

    Geometry effects (``acts_on == "geometry"``) are skipped here: they ran before
    rasterisation (:func:`apply_geometry`).
    """
    out = np.asarray(image, dtype=np.float64)
    for eff in effects:
        if eff.acts_on == "geometry":
            continue
        out = eff.apply(out, ctx)
    return out


def apply_geometry(particles, effects, ctx: EffectContext):
    """Apply the geometry effects of ``effects`` to a ParticleSet, in order."""
    for eff in effects:
        if eff.acts_on == "geometry":
            particles = eff.shape(particles, ctx)
    return particles
