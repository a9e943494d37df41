"""Synthetic scenes with exact truth: particle fields, KAT experiments, RICM contacts.

A scene simulates only what it lists: the particles it draws and the ``[[effects]]``
(plugins of kind ``effect``, built-ins in :mod:`katimage.plugins.effects`) in order.

Scene types
-----------
A scene file's ``[scene] type`` selects the module that handles it (:data:`SCENE_TYPES`):

=============  ================================  ===================================
type           module                            result
=============  ================================  ===================================
"particles"    :mod:`katimage.synth.particles`   one field: ``field.tif``, truth
"kat"          :mod:`katimage.synth.kat`         a whole KAT experiment
"ricm"         :mod:`katimage.synth.ricm`        RICM contact images
=============  ================================  ===================================

Each module provides three functions (the scene-type protocol)::

    load(data: dict, *, where: str) -> scene      # parsed TOML document -> scene object
    render(scene) -> result                       # images + truth, in memory
    write(result, outdir: Path) -> list[Path]     # calibrated TIFFs (katimage.imageio.write_tiff)
                                                  # and truth.json; returns the files written

and the scene object has ``to_dict()`` (written back into ``truth.json``) and a
``seed`` reachable as ``scene.seed`` or ``scene.field.seed``. ``katimage synth SCENE.toml
OUTDIR`` calls ``load``, ``render`` and ``write``. A module may reuse
:func:`katimage.synth.scene.parse_effects` for its ``[[effects]]`` and
:func:`katimage.synth.particles.render_image`/:func:`katimage.synth.effects.apply_effects`
(image effects work on any (M, N) float64 image; those needing particles say so).

Python API
----------
- :func:`render_particle_field` ``(FieldScene) -> (image, truth Table)``
- :func:`simulate_kat_experiment` ``(KatScene) -> KatExperiment`` (before/after images, truth)
- :func:`kat_populations` ``(KatScene, seed=, n_particles=) -> KatPopulations`` (truth only,
  no images: milliseconds)
- :func:`load_scene` ``(path or dict) -> scene``, :func:`synthesize` ``(path, outdir)``
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path
from typing import Any, Mapping

from katimage.errors import ConfigError

#: scene type -> module implementing load/render/write.
SCENE_TYPES: dict[str, str] = {
    "particles": "katimage.synth.particles",
    "kat": "katimage.synth.kat",
    "ricm": "katimage.synth.ricm",
}

__all__ = [
    "SCENE_TYPES", "scene_module", "load_scene", "synthesize",
    "FieldScene", "Population", "Placement", "render_particle_field",
    "KatScene", "Impact", "Nuisance", "simulate_kat_experiment", "kat_populations",
]

_LAZY = {
    "FieldScene": "katimage.synth.scene", "Population": "katimage.synth.scene", "Placement": "katimage.synth.scene",
    "render_particle_field": "katimage.synth.particles",
    "KatScene": "katimage.synth.kat", "Impact": "katimage.synth.kat", "Nuisance": "katimage.synth.kat",
    "simulate_kat_experiment": "katimage.synth.kat", "kat_populations": "katimage.synth.kat",
}


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'katimage.synth' has no attribute {name!r}")


def scene_module(scene_type: str, *, where: str = "scene"):
    """The module handling a scene type (ConfigError when unknown or not installed)."""
    if scene_type not in SCENE_TYPES:
        raise ConfigError(f"{where}: [scene] type = {scene_type!r}; types are {', '.join(map(repr, SCENE_TYPES))}")
    try:
        return importlib.import_module(SCENE_TYPES[scene_type])
    except ModuleNotFoundError as exc:
        if exc.name != SCENE_TYPES[scene_type]:
            raise
        raise ConfigError(f"{where}: scene type {scene_type!r} is not available in this installation") from None


def _document(source: str | os.PathLike | Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    from katimage.tomlio import load_toml

    if isinstance(source, Mapping):
        return dict(source), "scene"
    return load_toml(source), str(source)


def load_scene(source: str | os.PathLike | Mapping[str, Any]):
    """A scene from a TOML file or a parsed document, dispatched on ``[scene] type``."""
    data, where = _document(source)
    return _load_from(data, where)


def synthesize(source, outdir: str | os.PathLike, *, seed: int | None = None) -> list[Path]:
    """Load, render and write a scene; returns the files written.

    Parameters
    ----------
    source : path-like or mapping
        Scene file or parsed document.
    outdir : path-like
    seed : int, optional
        Overrides ``[scene] seed``.
    """
    data, where = _document(source)
    if seed is not None:
        data = {**data, "scene": {**data.get("scene", {}), "seed": int(seed)}}
    scene = _load_from(data, where)
    mod = scene_module(data["scene"]["type"], where=where)
    from katimage.imageio import check_writable

    check_writable(Path(outdir) / "truth.json")  # before rendering: an unwritable folder fails at once
    return mod.write(mod.render(scene), Path(outdir))


def _load_from(data: dict[str, Any], where: str):
    head = data.get("scene")
    if not isinstance(head, Mapping) or "type" not in head:
        raise ConfigError(f"{where}: needs a [scene] table with type = one of {', '.join(map(repr, SCENE_TYPES))}")
    return scene_module(head["type"], where=where).load(data, where=where)
