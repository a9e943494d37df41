"""One threshold for every field of an experiment, learned on the before fields.

Fields taken with the same optics and exposure share one grey level between background
and particles. The before fields hold plenty of particles, so their level is well
defined; an impact field with a few survivors is near-empty and its own histogram has no
particle mode to place a level by. :func:`learn_threshold` measures the level of the
``valley`` threshold stage on (up to ``max_files``) before fields and returns the
pipeline with that level and the majority polarity fixed; the batch runs every field
with it. ``[pipeline] shared_threshold = false`` in ``kat.toml`` keeps per-image levels.

Only the ``valley`` stage is learned: a pipeline that names another threshold stage, or
a valley stage whose ``level_grey`` is already set, is returned unchanged (the user told
otherwise).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Iterable

import numpy as np

__all__ = ["learn_threshold"]


def learn_threshold(pipeline, files: Iterable[tuple[str, float | None]], *, max_files: int = 8) -> tuple[Any, dict | None]:
    """The pipeline with the before fields' median level fixed, and what was learned.

    Parameters
    ----------
    pipeline : katimage.segment.Pipeline
    files : iterable of (path, px_um or None)
        The before fields (first frame of each is used).
    max_files : int, optional

    Returns
    -------
    pipeline : Pipeline
        Unchanged when nothing can be learned (module notes, or no readable field).
    learned : dict or None
        ``level_grey``, ``polarity``, ``n_fields``, ``levels`` (per field).
    """
    from katimage.errors import KatimageError
    from katimage.imageio import read_micrographs
    from katimage.segment import Pipeline

    th = pipeline.threshold
    if getattr(th, "name", "") != "valley" or getattr(th, "level_grey", None) is not None:
        return pipeline, None
    levels, pols, confs = [], [], []
    for path, px_um in list(files)[:max_files]:
        try:
            mg = read_micrographs(path, px_um=px_um)[0]
        except KatimageError:
            continue  # the batch reports unreadable files itself
        img = filtered = mg.data
        for stage in pipeline.filters:
            filtered = stage.apply(filtered, mg.px_um)
        level, mask, pol, info = th.segment(filtered, raw=img)
        # a weakly decided polarity is put to the segmentation's vote (Pipeline.settle_polarity)
        level, _, pol, _, _ = pipeline.settle_polarity(filtered, img, info, (level, mask, pol, None, None))
        levels.append(float(level))
        pols.append(pol)
        confs.append(float(info.get("polarity_confidence", 1.0)))
    if not levels:
        return pipeline, None
    w_bright = sum(c for p, c in zip(pols, confs) if p == "bright")
    w_dark = sum(c for p, c in zip(pols, confs) if p == "dark")
    pol = "bright" if w_bright >= w_dark else "dark"
    level = float(np.median([lv for lv, p in zip(levels, pols) if p == pol]))
    stages = [dataclasses.replace(s, level_grey=level, polarity=pol) if s is th else s for s in pipeline.stages]
    return Pipeline(stages), {"level_grey": level, "polarity": pol, "n_fields": len(levels), "levels": levels}
