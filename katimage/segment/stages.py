"""Base classes of the five stage kinds of the segmentation chain.

Every stage is a plugin of registry kind ``"stage"`` (see :mod:`katimage.registry`): a
frozen dataclass whose constructor parameters are its whole state. The class attribute
``stage_kind`` says where it may sit in a :class:`~katimage.segment.pipeline.Pipeline`:

``filter* -> threshold -> split? -> label -> measure``

All stages work in pixels; only the measure stage converts to micrometres with the
pixel size of the micrograph.

=========  ==========================================================================
kind       method
=========  ==========================================================================
filter     ``apply(image, px_um) -> image`` (same shape; integer images stay integer)
threshold  ``level(image) -> t`` (scalar or per-pixel array), ``mask(image, t)``,
           ``segment(image, raw=) -> (t, mask, polarity, info)``
split      ``apply(mask, connectivity) -> labels`` ((M, N) int32 partition) or None;
           with ``accepts_image`` also ``image=, level=, polarity=`` (the filtered image)
label      ``apply(mask, partition) -> labels`` ((M, N) int32, 1..n, 0 = background)
measure    ``apply(image, labels, px_um, image_name) -> Table`` (particle table)
=========  ==========================================================================
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from katimage.registry import Plugin, param

__all__ = [
    "FilterStage",
    "LabelStage",
    "MeasureStage",
    "SplitStage",
    "Stage",
    "ThresholdStage",
    "STAGE_KINDS",
]

#: pipeline order of the stage kinds
STAGE_KINDS = ("filter", "threshold", "split", "label", "measure")


class Stage(Plugin):
    """Base of all segmentation stages (registry kind ``stage``)."""

    kind = "stage"
    stage_kind: ClassVar[str] = ""


class FilterStage(Stage):
    """Image -> image of the same shape (denoising, flat-field correction)."""

    stage_kind = "filter"

    def apply(self, image: np.ndarray, px_um: float) -> np.ndarray:  # pragma: no cover - abstract
        """Filtered image ((M, N), same dtype as ``image``; integers are rounded)."""
        raise NotImplementedError


class ThresholdStage(Stage):
    """Image -> foreground mask, with particle polarity.

    The level ``t`` splits grey values into ``{I <= t}`` and ``{I > t}``. Bright particles
    are ``I > t``; dark particles ``I <= t``; ``auto`` decides from the evidence of
    :func:`katimage.segment.polarity.decide_polarity` (which class is flat, which is
    fragmented into many components; not which class is smaller, which fails on dense
    fields).
    """

    stage_kind = "threshold"

    def level(self, image: np.ndarray) -> float | np.ndarray:  # pragma: no cover - abstract
        """The threshold level (scalar, or an (M, N) array for local methods)."""
        raise NotImplementedError

    def mask(self, image: np.ndarray, level: float | np.ndarray) -> tuple[np.ndarray, str]:
        """Foreground mask ((M, N) bool) and the polarity used ("bright" or "dark")."""
        fg, polarity, _ = self.classify(image, level)
        return fg, polarity

    def classify(self, image: np.ndarray, level: float | np.ndarray, *, raw: np.ndarray | None = None) -> tuple[np.ndarray, str, dict]:
        """Foreground mask, polarity, and what was measured to decide it.

        Parameters
        ----------
        image : (M, N) ndarray
            The (filtered) image the level applies to.
        level : float or (M, N) ndarray
        raw : (M, N) ndarray, optional
            The unfiltered image, for the flatness cue of
            :func:`katimage.segment.polarity.decide_polarity` (``image`` if None).

        Returns
        -------
        mask : (M, N) bool ndarray
        polarity : {"bright", "dark"}
        info : dict
            ``polarity_confidence`` (1.0 when ``polarity`` was given) and
            ``polarity_source`` ("evidence" or "given").
        """
        upper = image > level
        polarity = getattr(self, "polarity", "auto")
        if polarity == "auto":
            from katimage.segment.polarity import decide_polarity

            polarity, conf, ev = decide_polarity(image if raw is None else raw, level, smooth=image)
            info = {"polarity_confidence": conf, "polarity_source": "evidence", "polarity_evidence": ev}
        else:
            info = {"polarity_confidence": 1.0, "polarity_source": "given"}
        if polarity == "dark":
            np.logical_not(upper, out=upper)
        return upper, polarity, info

    def segment(self, image: np.ndarray, *, raw: np.ndarray | None = None) -> tuple[float | np.ndarray, np.ndarray, str, dict]:
        """:meth:`level` and :meth:`classify` in one call -> ``(level, mask, polarity, info)``.

        Stages whose level depends on the polarity (e.g. ``valley``) override this.
        """
        level = self.level(image)
        fg, polarity, info = self.classify(image, level, raw=raw)
        return level, fg, polarity, info


def polarity_param():
    """The ``polarity`` field every threshold stage has."""
    return param(
        "auto",
        choices=("auto", "bright", "dark"),
        help="particles brighter or darker than the background; auto = decided from the image (flat background, components)",
    )


class SplitStage(Stage):
    """Mask -> partition of touching particles into separate regions."""

    stage_kind = "split"
    #: True when ``apply`` takes ``image=`` (the filtered image), ``level=`` (the threshold
    #: level, scalar or (M, N)) and ``polarity=`` ("bright" or "dark") as keywords
    accepts_image: ClassVar[bool] = False

    def apply(self, mask: np.ndarray, connectivity: int) -> np.ndarray | None:  # pragma: no cover
        """(M, N) int32 partition (0 = background) or None for "no split"."""
        raise NotImplementedError


class LabelStage(Stage):
    """Mask (+ optional partition) -> sequential particle labels."""

    stage_kind = "label"
    connectivity: int

    def apply(self, mask: np.ndarray, partition: np.ndarray | None) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def apply_with_slices(self, mask: np.ndarray, partition: np.ndarray | None) -> tuple[np.ndarray, list | None]:
        """:meth:`apply` and ``scipy.ndimage.find_objects`` of the labels, or None when not known."""
        return self.apply(mask, partition), None


class MeasureStage(Stage):
    """Labels + grey image -> particle table (um, with trust flags)."""

    stage_kind = "measure"
    #: True when ``apply`` takes ``slices=`` (``find_objects`` of the labels, from the label stage)
    accepts_slices: ClassVar[bool] = False

    def apply(self, image: np.ndarray, labels: np.ndarray, px_um: float, image_name: str = ""):  # pragma: no cover
        raise NotImplementedError
