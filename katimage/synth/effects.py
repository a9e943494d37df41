"""The base class of synthetic-scene effects (plugins of kind ``effect``).

A scene lists its effects in order; exactly those run, in that order, and nothing
else. An effect that is not listed costs nothing: its module may not even be imported
(built-ins live in ``katimage.plugins.effects`` and are loaded on the first registry
lookup of kind ``effect``).

Image-level effects transform a float64 intensity image. Effects that act on the
particle geometry or appearance before rasterisation override the corresponding hook
(see the scene renderer in :mod:`katimage.synth`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from katimage.registry import Plugin

__all__ = ["Effect", "EffectContext", "apply_effects"]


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
        Scene-specific extras (e.g. the particle list of a particle scene).
    """

    rng: np.random.Generator
    px_um: float
    info: dict[str, Any] = field(default_factory=dict)


class Effect(Plugin):
    """Base class of effects. Subclasses are frozen dataclasses registered with ``@register``."""

    kind = "effect"

    def apply(self, image: np.ndarray, ctx: EffectContext) -> np.ndarray:
        """Return the transformed image ((M, N) float64; may be a new array)."""
        raise NotImplementedError(f"effect '{self.name}' does not act on images")


def apply_effects(image: np.ndarray, effects, ctx: EffectContext) -> np.ndarray:
    """Apply ``effects`` (a sequence of Effect instances) in order; nothing else runs."""
    out = np.asarray(image, dtype=np.float64)
    for eff in effects:
        out = eff.apply(out, ctx)
    return out
