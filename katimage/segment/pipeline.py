"""Pipelines: an ordered, validated list of stages, TOML round trip, and running one.

A pipeline file::

    [[stages]]
    use = "flatfield"

    [[stages]]
    use = "gaussian"
    sigma_px = 1.0

    [[stages]]
    use = "valley"
    polarity = "auto"

    [[stages]]
    use = "watershed"
    h_px = 0.4
    neck_ratio = 0.9

    [[stages]]
    use = "label"

    [[stages]]
    use = "measure"
    min_px_per_d = 10.0

Kind order: ``filter* -> threshold -> split? -> label -> measure``.

The default pipeline (:func:`default_pipeline`) is the one above, chosen for the paper's
micrographs (bright-field, about 10 px per diameter, sparse to touching spheres) and for
real micrographs drawn by others (dense SEM powder):

- ``flatfield``: detects an uneven background (a robust cubic through the background
  pixels of a block-mean copy: a linear gradient times a radial vignetting is cubic;
  relief above 2 x the pixel noise and 5 % of the contrast) and corrects it; a no-op on
  a flat background. A field without particles gives none (the fit also starts from
  "no particles", so the surface is not extrapolated over the half of the frame that
  Otsu's split of a gradient calls particles). On the independent truth fields of
  ``tests/_truth_fields.py`` (10 px/d, gradient 0.3, vignetting 0.25, highlight, halo,
  texture, PSF 0.1-0.25 d, 35 % touching; seeds 0-3, 768 x 768) it raises the mean
  recall from 0.87 to 0.91 and the precision from 0.90 to 0.99 with Otsu (0.90 / 0.99
  with the valley level below);
- ``gaussian sigma_px = 1``: suppresses pixel noise before the threshold so that a noisy
  background does not create specks or ragged outlines; it does not bias the sizes,
  because the diameters are integrated on the *unfiltered* image;
- ``valley`` with automatic polarity: the polarity comes from evidence
  (:mod:`katimage.segment.polarity`: the flattest pixels are background), not from which
  class is smaller, which picked the substrate on four of the six AMPIS powder SEM images
  (particles cover 48-77 % of the frame); the level is the histogram valley between the
  background peak and Otsu's level, never within 5 background sd of the background (the
  noise floor). On the AMPIS images Otsu lands at grey 74-100 inside the textured
  particles (20-31 % of the objects inside another one's hull), the valley at 37-47
  (2-6 %); on a near-empty field the floor keeps the level out of the noise. When the
  cues nearly cancel (confidence under 0.3: a dense field of large, smooth, dark spheres),
  the image is segmented both ways and the polarity whose objects are not fragments of one
  another is kept (:meth:`Pipeline._polarity_vote`);
- ``watershed h_px = 0.4, neck_ratio = 0.9``: touching spheres are cut at the neck of
  the distance transform, basins merged hierarchically from the highest saddle; a neck
  must be 0.4 px deep and narrower than 0.9 x the smaller inscribed radius. At 10 px per
  diameter, blur and threshold fill the contact of two touching spheres so that the
  neck is only about 0.5 px deep (saddle about 0.89 of the peak), while the spurious
  maxima of pixelisation on one round particle lie within 0.2 px of the peak (measured
  on synthetic pairs, :mod:`tests.test_segment`); particles more elongated than about
  3 : 1 at 10 px width may be cut. A small particle touching one 3 to 5 times larger
  (30 + 8, 40 + 8 px), or any pair under a PSF of 0.2-0.25 d, has no distance maximum
  of its own once blur fills the contact; ``notch = 0.25`` then cuts between the two
  notches the contact leaves in the outline (plugins/stages/split.py): recall 0.98 at
  10 and 20 px/d on the independent truth fields (0.89 without). Its core pass
  (``cores = true``) re-cuts large components at the grey-level cores of their particles
  when the pieces are round: dense islands of packed spheres, whose mask is one solid blob
  (recall 0.45 -> 0.999 on ``benchmarks/bench_dense_islands.py``);
- ``label`` 8-connected, holes filled, ``min_size_px = 5`` (drops noise specks; they
  would be unresolved anyway), edge particles kept and flagged;
- ``measure`` sub-pixel ECD, ``min_px_per_d = 10`` (the paper's resolution rule).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from katimage.errors import ConfigError
from katimage.registry import available, create
from katimage.segment.stages import STAGE_KINDS, Stage
from katimage.table import Table

__all__ = ["Pipeline", "SegmentationResult", "default_pipeline", "measure_micrograph"]

_DEFAULT = (
    {"use": "flatfield"},
    {"use": "gaussian", "sigma_px": 1.0},
    {"use": "valley", "polarity": "auto"},
    {"use": "watershed", "h_px": 0.4, "neck_ratio": 0.9},
    {"use": "label", "connectivity": 2, "fill_holes": True, "min_size_px": 5},
    {"use": "measure", "min_px_per_d": 10.0},
)
_ORDER = "filter* -> threshold -> split? -> label -> measure"
#: the polarity cues ``flat`` and ``topology`` contradict each other when both reach this, with opposite signs
#: (:meth:`Pipeline._vote_needed`: the image is then segmented both ways)
CUES_CONFLICT = 0.5
#: a ``grainy`` background whose spread is this many times the white noise left by the filters is a correlated
#: texture: the image is segmented again with more smoothing (:meth:`Pipeline._smoother_if_grainy`)
GRAIN_CORRELATED = 1.5


@dataclass
class SegmentationResult:
    """Everything one run produced (for the napari widget and for checks).

    Attributes
    ----------
    image : (M, N) ndarray
        The input image.
    filtered : (M, N) ndarray or None
        After the filter stages (None when ``keep_intermediates=False``).
    mask : (M, N) bool ndarray or None
        Threshold foreground (None when ``keep_intermediates=False``).
    labels : (M, N) int32 ndarray
        Particle labels 1..n; label k is row ``table["label"] == k``.
    table : Table
        The particle table (schema in :mod:`katimage.table`).
    threshold : float or (M, N) ndarray
        The threshold level (array for local thresholds).
    polarity : str
        "bright" or "dark" (resolved when the stage said "auto").
    px_um : float
    info : dict
        What the stages measured about the image (threshold stage: ``polarity_confidence``,
        ``background_mean``, ``background_sd``; filled by the stages, read by the checks).
    findings : list of katimage.verdict.Finding
        The image verdicts (empty: status "ok"); see :mod:`katimage.verdict`.
    """

    image: np.ndarray
    filtered: np.ndarray | None
    mask: np.ndarray | None
    labels: np.ndarray
    table: Table
    threshold: Any
    polarity: str
    px_um: float
    info: dict = field(default_factory=dict)
    findings: list = field(default_factory=list)

    @property
    def status(self) -> str:
        """``"ok"``, ``"warning"`` or ``"refused"`` (the worst of :attr:`findings`)."""
        from katimage.verdict import worst_status

        return worst_status(self.findings)


def _with_apply(stage: Any, attr: str) -> bool:
    """True when ``attr`` of ``stage`` comes from the class that defines its ``apply`` or a subclass.

    A subclass that overrides only ``apply`` of a built-in stage keeps its ``apply`` in the
    pipeline (its inherited ``apply_with_slices`` / ``accepts_slices`` are not trusted).
    """
    mro = type(stage).__mro__
    owner = [next(c for c in mro if name in c.__dict__) for name in (attr, "apply")]
    return issubclass(owner[0], owner[1])


def _owns(stage: Any, attr: str, *others: str) -> bool:
    """True when ``stage`` has ``attr`` from a class at least as derived as the owners of ``others``.

    ``segment`` of a threshold stage is used only when no subclass overrode ``level`` or
    ``mask`` below the class that defines it (then the old two-call path is kept).
    """
    mro = type(stage).__mro__
    owner = next((c for c in mro if attr in c.__dict__), None)
    if owner is None:
        return False
    return all(issubclass(owner, next(c for c in mro if o in c.__dict__)) for o in others if hasattr(stage, o))


def _kind_of(stage: Any) -> str:
    kind = getattr(stage, "stage_kind", "")
    if not isinstance(stage, Stage) or kind not in STAGE_KINDS:
        raise ConfigError(f"{stage!r} is not a segmentation stage (kinds: {', '.join(STAGE_KINDS)})")
    return kind


def _check_order(kinds: list[str], names: list[str]) -> None:
    listing = ", ".join(f"{n} ({k})" for n, k in zip(names, kinds)) or "(no stages)"
    i = 0
    while i < len(kinds) and kinds[i] == "filter":
        i += 1
    expected = ["threshold", "split?", "label", "measure"]
    for exp in expected:
        optional = exp.endswith("?")
        exp = exp.rstrip("?")
        if i < len(kinds) and kinds[i] == exp:
            i += 1
        elif not optional:
            got = f"'{names[i]}' ({kinds[i]})" if i < len(kinds) else "the end of the list"
            raise ConfigError(
                f"pipeline order must be {_ORDER}: expected a {exp} stage at position {i + 1}, "
                f"found {got}. Stages given: {listing}"
            )
    if i < len(kinds):
        raise ConfigError(
            f"pipeline order must be {_ORDER}: '{names[i]}' ({kinds[i]}) after the measure stage. "
            f"Stages given: {listing}"
        )


class Pipeline:
    """An ordered list of stages ``filter* -> threshold -> split? -> label -> measure``.

    Parameters
    ----------
    stages : iterable of Stage
        Stage plugin instances (``katimage.registry.create("stage", {...})``).

    Raises
    ------
    ConfigError
        Stages in the wrong kind order (the message lists the stages given).

    Examples
    --------
    >>> p = Pipeline.from_dict({"stages": [{"use": "otsu"}, {"use": "label"}, {"use": "measure"}]})
    >>> [s.name for s in p.stages]
    ['otsu', 'label', 'measure']
    """

    def __init__(self, stages: Iterable[Stage]) -> None:
        self.stages: tuple[Stage, ...] = tuple(stages)
        kinds = [_kind_of(s) for s in self.stages]
        _check_order(kinds, [s.name for s in self.stages])
        by_kind = {k: [s for s, sk in zip(self.stages, kinds) if sk == k] for k in STAGE_KINDS}
        self.filters: tuple[Stage, ...] = tuple(by_kind["filter"])
        self.threshold = by_kind["threshold"][0]
        self.split = by_kind["split"][0] if by_kind["split"] else None
        self.label = by_kind["label"][0]
        self.measure = by_kind["measure"][0]
        self._grain_retry = True  # run: segment a grainy image once more with more smoothing (_smoother_if_grainy)

    # construction / serialisation
    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "pipeline") -> "Pipeline":
        """From ``{"stages": [{"use": name, **params}, ...]}`` (a parsed TOML file)."""
        extra = sorted(set(data) - {"stages"})
        if extra:
            raise ConfigError(f"{where}: unknown key(s) {', '.join(extra)}; a pipeline file has only [[stages]] tables")
        specs = data.get("stages")
        if not isinstance(specs, list) or not specs:
            raise ConfigError(
                f"{where}: no [[stages]] tables; available stages: {', '.join(available('stage'))}"
            )
        stages = []
        for i, spec in enumerate(specs, start=1):
            if not isinstance(spec, Mapping):
                raise ConfigError(f"{where}: [[stages]] #{i} must be a table with use = \"NAME\"")
            stages.append(create("stage", spec, where=f"{where} [[stages]] #{i}"))
        try:
            return cls(stages)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {exc}") from None

    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> "Pipeline":
        """Read a pipeline TOML file."""
        from katimage.tomlio import load_toml

        return cls.from_dict(load_toml(path), where=str(path))

    @classmethod
    def loads(cls, text: str, *, where: str = "<pipeline>") -> "Pipeline":
        """Parse pipeline TOML text."""
        from katimage.tomlio import loads_toml

        return cls.from_dict(loads_toml(text, where=where), where=where)

    def to_dict(self) -> dict[str, Any]:
        """``{"stages": [stage.to_dict(), ...]}``, TOML-ready."""
        return {"stages": [s.to_dict() for s in self.stages]}

    def dumps(self) -> str:
        """TOML text that :meth:`loads` reads back to an equal pipeline."""
        from katimage.tomlio import dumps_toml

        return dumps_toml(self.to_dict())

    def to_toml(self, path: str | os.PathLike) -> None:
        """Write the pipeline as TOML (atomically)."""
        from katimage.tomlio import dump_toml

        dump_toml(self.to_dict(), path)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Pipeline) and self.stages == other.stages

    def __repr__(self) -> str:
        return f"Pipeline({' -> '.join(s.name for s in self.stages)})"

    # running
    def threshold_and_label(self, filtered: np.ndarray, image: np.ndarray, info: dict) -> tuple:
        """The threshold, split and label stages on a filtered image.

        Parameters
        ----------
        filtered : (M, N) ndarray
            The image after the filter stages.
        image : (M, N) ndarray
            The unfiltered image (for the polarity's flatness cue).
        info : dict
            Updated in place with what the threshold stage measured (``polarity_confidence``,
            ``polarity_source``, ...) and, when the polarity was put to the vote of
            :meth:`_polarity_vote`, ``polarity_vote``.

        Returns
        -------
        level : float or (M, N) ndarray
        mask : (M, N) bool ndarray
        polarity : {"bright", "dark"}
        labels : (M, N) int32 ndarray
        slices : list or None
            ``scipy.ndimage.find_objects`` of ``labels`` when the label stage gives it.
        """
        if _owns(self.threshold, "segment", "level", "mask", "classify"):
            level, mask, polarity, th_info = self.threshold.segment(filtered, raw=image)
            info.update(th_info)
        else:  # a third-party stage that overrides level/mask only
            level = self.threshold.level(filtered)
            mask, polarity = self.threshold.mask(filtered, level)
        labels, slices = self._partition_and_label(mask, filtered, level, polarity, info)
        return self.settle_polarity(filtered, image, info, (level, mask, polarity, labels, slices))

    def settle_polarity(self, filtered: np.ndarray, image: np.ndarray, info: dict, first: tuple) -> tuple:
        """``first`` = ``(level, mask, polarity, labels, slices)``, or the other polarity's when the vote says so.

        The vote (:meth:`_polarity_vote`) runs only when the polarity was decided from the
        image's cues with a confidence under ``checks.POLARITY_MIN`` and the threshold stage
        has a ``polarity`` parameter; otherwise ``first`` is returned as it is. ``labels``
        (and ``slices``) may be None: they are computed when the vote needs them.
        """
        if not self._vote_needed(info):
            return first
        level, mask, polarity, labels, slices = first
        if labels is None:
            labels, slices = self._partition_and_label(mask, filtered, level, polarity, info)
        return self._polarity_vote(filtered, image, info, (level, mask, polarity, labels, slices))

    def _partition_and_label(self, mask: np.ndarray, filtered: np.ndarray, level, polarity: str,
                             info: dict | None = None):
        """(labels, slices or None) of the split and label stages on ``mask``.

        ``info`` gets what a split stage with ``apply_with_info`` measured (``n_hollow``).
        """
        if self.split is None:
            partition = None
        elif self.split.accepts_image and _with_apply(self.split, "accepts_image"):
            kw = {"image": filtered, "level": level, "polarity": polarity}
            if _owns(self.split, "apply_with_info", "apply"):
                partition, split_info = self.split.apply_with_info(mask, self.label.connectivity, **kw)
                if info is not None:
                    info.update(split_info)
            else:
                partition = self.split.apply(mask, self.label.connectivity, **kw)
        else:
            partition = self.split.apply(mask, self.label.connectivity)
        if _with_apply(self.label, "apply_with_slices"):
            return self.label.apply_with_slices(mask, partition)
        return self.label.apply(mask, partition), None

    def _vote_needed(self, info: dict) -> bool:
        """True when the polarity was decided from the image's cues, weakly or against itself, and can be forced.

        Weakly: a confidence under ``checks.POLARITY_MIN``. Against itself: the flat-background
        and the topology cues (:mod:`katimage.segment.polarity`) both at least
        :data:`CUES_CONFLICT` and of opposite signs. On a dense field of smooth dark particles
        under shot noise (cryo-TEM, low dose), the particles' interiors are the flattest pixels
        (fewer photons) and the flat cue points to bright particles while the topology cue
        points firmly to dark ones (``tests/_truth_fields.py``, 20 px/d, 40 % covered, 25 and 10
        photons a background pixel: flat +0.78 and +0.80, topology -0.97 and -0.83, confidence
        0.39 and 0.49: the background was segmented, 9 and 673 objects for 1116 particles).
        Three AMPIS images (dense powder, background pockets) have flat +0.91-0.97 against
        topology -0.51 to -0.59: the vote keeps their (right) polarity.
        """
        from katimage.segment.checks import POLARITY_MIN

        fields = getattr(type(self.threshold), "__dataclass_fields__", {})
        if info.get("polarity_source") != "evidence" or "polarity" not in fields:
            return False
        if float(info.get("polarity_confidence", 1.0)) < POLARITY_MIN:
            return True
        ev = info.get("polarity_evidence") or {}
        flat, topo = float(ev.get("flat", 0.0)), float(ev.get("topology", 0.0))
        return flat * topo < 0 and min(abs(flat), abs(topo)) >= CUES_CONFLICT

    def _polarity_vote(self, filtered: np.ndarray, image: np.ndarray, info: dict, first: tuple) -> tuple:
        """Segment with the other polarity too and keep the one whose objects are not fragments.

        When the cues of :func:`~katimage.segment.polarity.decide_polarity` nearly cancel
        (confidence under ``checks.POLARITY_MIN``: a dense field of large, smooth, dark
        spheres, whose shot noise is lower than the bright background's and which join in
        networks), the wrong class segments into the background's pockets, nearly all of
        them inside the hull of a network of particles (:func:`~katimage.segment.qa.fragment_share`).
        Both polarities are segmented; the vote's confidence is ``min(1, |f_b - f_d| / 0.5)``
        with ``f`` the fragment shares. The other polarity is taken when it has fewer
        fragments and the vote's confidence reaches ``POLARITY_MIN``; the reported
        ``polarity_confidence`` is the larger of the cues' and the vote's when they agree.
        ``info`` gets ``polarity_vote`` (both shares, the vote's confidence, and the cues'
        polarity and confidence).
        """
        import dataclasses

        from katimage.segment.checks import POLARITY_MIN
        from katimage.segment.qa import fragment_share

        level, mask, polarity, labels, slices = first
        other = "dark" if polarity == "bright" else "bright"
        alt = dataclasses.replace(self.threshold, polarity=other)
        level2, mask2, _, info2 = alt.segment(filtered, raw=image)
        labels2, slices2 = self._partition_and_label(mask2, filtered, level2, other, info2)
        share = {polarity: fragment_share(labels), other: fragment_share(labels2)}
        conf = min(1.0, abs(share[polarity] - share[other]) / 0.5)
        cue_conf = float(info["polarity_confidence"])
        info["polarity_vote"] = {"fragment_share": share, "confidence": conf, "cues_polarity": polarity,
                                 "cues_confidence": cue_conf}
        if share[other] < share[polarity] and conf >= POLARITY_MIN:
            info.update({k: v for k, v in info2.items() if not k.startswith("polarity")})
            info["polarity_confidence"] = conf
            return level2, mask2, other, labels2, slices2
        if share[polarity] <= share[other]:
            info["polarity_confidence"] = max(cue_conf, conf)
        return level, mask, polarity, labels, slices

    def run(self, image: np.ndarray, px_um: float, *, name: str = "", keep_intermediates: bool = True) -> SegmentationResult:
        """Segment and measure one 2-D image.

        Parameters
        ----------
        image : (M, N) ndarray
            Grey image (any real dtype).
        px_um : float
            Pixel size [um/px].
        name : str, optional
            Value of the ``image`` column of the table.
        keep_intermediates : bool, optional
            Keep the filtered image and the mask in the result (False saves memory).

        Returns
        -------
        SegmentationResult
        """
        from katimage._validate import positive
        from katimage.errors import InputError

        image = np.asarray(image)
        if image.ndim != 2 or min(image.shape) < 1:
            raise InputError(f"image {name or ''} has shape {image.shape}; expected a 2-D (M, N) image")
        if image.dtype.kind not in "uif" or image.dtype == np.bool_:
            raise InputError(f"image {name or ''} has dtype {image.dtype}; expected integer or float grey values")
        if image.dtype.kind == "f" and not np.all(np.isfinite(image)):
            raise InputError(f"image {name or ''} contains NaN or inf pixels; replace them before sizing")
        px_um = positive("px_um", px_um, fix="give the pixel size [um/px] (--px-um)")
        filtered = image
        info: dict = {}
        raw_noise = None  # the pixel noise of ``image``, when the first filter measured it
        for i, stage in enumerate(self.filters):
            if _owns(stage, "apply_with_info", "apply"):
                filtered, stage_info = stage.apply_with_info(filtered, px_um)
                stage_info = dict(stage_info)
                noise = stage_info.pop("noise_sd", None)
                if i == 0:
                    raw_noise = noise
                info.update(stage_info)
            else:
                filtered = stage.apply(filtered, px_um)
        # the checks need the filtered image (the noise floor of the threshold): kept, not
        # filtered again; for an 8-bit image it is one byte a pixel
        for_checks = filtered
        if not keep_intermediates:
            filtered = None
        level, mask, polarity, labels, slices = self.threshold_and_label(for_checks, image, info)
        if not keep_intermediates:
            mask = None
        # the checks' background level needs the filtered image and the particles: taken now,
        # so that the filtered image is not held through the measure stage
        from katimage.segment.noise import background_stats

        fg = labels > 0
        background = background_stats(for_checks, fg)
        np.logical_not(fg, out=fg)
        foreground = background_stats(for_checks, fg, margin_px=0)  # the particles' pixels
        del for_checks, fg
        if slices is not None and self.measure.accepts_slices and _with_apply(self.measure, "accepts_slices"):
            table = self.measure.apply(image, labels, px_um, name, slices=slices)
        else:
            table = self.measure.apply(image, labels, px_um, name)
        res = SegmentationResult(
            image=image,
            filtered=filtered if keep_intermediates else None,
            mask=mask if keep_intermediates else None,
            labels=labels,
            table=table,
            threshold=level,
            polarity=polarity,
            px_um=px_um,
            info=info,
        )
        from katimage.segment.checks import check_segmentation

        res.findings = check_segmentation(res, self, background=background, foreground=foreground,  # image verdicts
                                          noise_sd=raw_noise)
        return self._smoother_if_grainy(res, image, px_um, name, keep_intermediates)

    def _smoother_if_grainy(self, res: SegmentationResult, image: np.ndarray, px_um: float, name: str,
                            keep_intermediates: bool) -> SegmentationResult:
        """``res``, or the image segmented again with its last Gaussian stage twice as wide when a grain did it.

        When the ``grainy`` check fired (:mod:`katimage.segment.checks`: the background's spread
        after the filters is over ``GRAIN_MAX`` of the particle contrast) and that spread is more
        than :data:`GRAIN_CORRELATED` = 1.5 times the white noise the filters leave (a correlated
        texture: a TEM's carbon film, a rough substrate; white noise gives about 1.2), the image
        is run again with the last ``gaussian`` filter's ``sigma_px`` doubled, once. The second
        result is kept when its background spread is smaller; it then carries the finding
        ``smoothed`` (a warning: the image was not segmented with the configured pipeline) and
        ``info["smoothing"]``. Measured (``tests/_truth_fields.py``, 1024^2, dense dark spheres
        on a carbon-like grain of 5-10 %, 30-100 photons): x50 -1.3 to -43 % and precision
        0.25-0.91 at 1 px; -0.9 to +0.9 % and 0.97-1.00 at 2 px. A dense field under white shot
        noise alone (10 photons a pixel, ``low_contrast``) has 2.2 and is run again too: recall
        1.000 -> 0.965, precision 0.72 -> 0.96, x50 -3.3 -> +3.2 %.
        """
        import dataclasses

        from katimage.verdict import Finding

        fig = res.info.get("checks", {}) if isinstance(res.info, dict) else {}
        codes = [f.code for f in res.findings]
        gauss = [i for i, st in enumerate(self.stages) if _kind_of(st) == "filter" and st.name == "gaussian"]
        if (not getattr(self, "_grain_retry", True) or "grainy" not in codes or not gauss
                or not fig.get("structure_noise", 0.0) > GRAIN_CORRELATED or not self.stages[gauss[-1]].sigma_px > 0):
            return res
        i = gauss[-1]
        sigma = float(self.stages[i].sigma_px)
        stages = list(self.stages)
        stages[i] = dataclasses.replace(stages[i], sigma_px=2.0 * sigma)
        smoother = type(self)(stages)
        smoother._grain_retry = False  # once
        res2 = smoother.run(image, px_um, name=name, keep_intermediates=keep_intermediates)
        fig2 = res2.info.get("checks", {})
        before, after = float(fig.get("background_structure", np.nan)), float(fig2.get("background_structure", np.nan))
        if not after < before:
            return res
        res2.info["smoothing"] = {"gaussian_sigma_px": [sigma, 2.0 * sigma], "background_structure": [before, after]}
        res2.findings = [Finding(
            "warning", "smoothed",
            f"a grain reached the threshold at the configured Gaussian of {sigma:g} px (background spread {before:.2f} "
            f"of the particle contrast): the image was segmented at {2.0 * sigma:g} px ({after:.2f})",
            f"set sigma_px = {2.0 * sigma:g} in the gaussian stage for these images")] + list(res2.findings)
        return res2


def default_pipeline() -> Pipeline:
    """The pipeline for the paper's micrographs (see the module notes for why)."""
    return Pipeline.from_dict({"stages": [dict(s) for s in _DEFAULT]}, where="default pipeline")


def measure_micrograph(micrograph, pipeline: Pipeline | None = None, *, roi=None) -> Table:
    """Particle table of one :class:`~katimage.imageio.Micrograph` (default pipeline if None).

    ``roi``: a rectangle ``(y0, x0, y1, x1)`` [px] or a mask file; without one, a burnt-in
    data bar is left out (:func:`katimage.segment.roi.run_pipeline`).
    """
    from katimage.segment.roi import run_pipeline

    pipeline = pipeline or default_pipeline()
    res = run_pipeline(pipeline, micrograph.data, micrograph.px_um, name=micrograph.name, roi=roi,
                       keep_intermediates=False)
    return res.table
