"""Particle polarity from evidence that does not depend on which class is smaller.

A grey level ``t`` splits an image into an upper class ``I > t`` and a lower class
``I <= t``. One of them is the background. The old rule ("the smaller class is the
particles") fails on dense fields: on the six AMPIS metal-powder SEM images the bright
particles cover 48 to 66 % of the frame at the Otsu level, and at the histogram valley
77 %, so the rule picks the substrate on four of the six.

:func:`decide_polarity` combines three cues, each in [-1, 1] (positive: bright particles):

``flat`` (weight 0.6)
    The background is the flattest part of a micrograph: a substrate or a clear field
    carries only pixel noise and slow illumination, while particles carry texture,
    highlights, shading, rims and edges. Of the 20 % pixels with the lowest local
    standard deviation (7 x 7 window on the unfiltered image), the share that lies in the
    upper class is ``f``; the cue is ``1 - 2 f``. A smooth illumination gradient does not
    change a 7 x 7 sd. On the AMPIS images 95 to 99 % of the flattest pixels lie in the
    dark class (cue 0.90 to 0.97); on ``blobs.tif`` 86 % (0.73).
``topology`` (weight 0.25)
    Particles are many separate components; the background is few (one frame-spanning
    network, plus enclosed pockets). The cue is ``(n_up - n_lo) / (n_up + n_lo)`` with
    ``n`` the number of 8-connected components of at least 5 px of each class.
``size`` (weight 0.15)
    The old rule as a weak prior: ``1 - 2 * share of the upper class``.

The score is the weighted sum; ``polarity = "bright"`` when it is positive and the
confidence is ``min(1, |score| / 0.5)`` (a score of 0.5 needs the flat cue and one of the
others to agree). On an image without structure (pure noise, a blank field) every cue
is near 0 and the confidence says so.

The cues can cancel on a dense field of large, smooth, dark spheres (transmission): their
shot noise is lower than the bright background's, so their interiors are as flat as the
background, and they join in networks, so the topology cue points the wrong way. Under a
confidence of 0.3 the pipeline therefore segments the image both ways and keeps the
polarity whose objects are not fragments of one another
(:meth:`katimage.segment.pipeline.Pipeline._polarity_vote`). It does so too when the flat and
topology cues contradict each other, both at least 0.5 (``pipeline.CUES_CONFLICT``): on a
dense, low-dose field of smooth dark spheres (25 or 10 photons a background pixel) the
spheres' interiors are the flattest pixels and the flat cue says bright (+0.8) while the
topology cue says dark (-0.8 to -1); weighted, bright won with a confidence of 0.39-0.49.

Examples
--------
>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> img = 50 + rng.normal(0, 2, (128, 128))
>>> yy, xx = np.mgrid[:128, :128]
>>> for cy, cx in ((30, 30), (30, 90), (90, 40), (95, 95)):
...     img[(yy - cy) ** 2 + (xx - cx) ** 2 < 15 ** 2] += 100 + rng.normal(0, 10, 1)
>>> pol, conf, _ = decide_polarity(img, 100.0)
>>> pol, conf > 0.5
('bright', True)
"""

from __future__ import annotations

import numpy as np

__all__ = ["decide_polarity", "local_sd"]

_WEIGHTS = {"flat": 0.6, "topology": 0.25, "size": 0.15}
_FULL_SCORE = 0.5
_MAX_PX = 2_000_000  # the evidence is computed on a block-mean downsampled copy above this


def local_sd(image: np.ndarray, size_px: int = 7) -> np.ndarray:
    """(M, N) float32 standard deviation in a ``size_px`` x ``size_px`` window (reflected borders)."""
    import cv2

    f = np.asarray(image, dtype=np.float32)
    m = cv2.blur(f, (size_px, size_px), borderType=cv2.BORDER_REFLECT)
    m2 = cv2.blur(f * f, (size_px, size_px), borderType=cv2.BORDER_REFLECT)
    np.subtract(m2, m * m, out=m2)
    np.maximum(m2, 0, out=m2)
    return np.sqrt(m2, out=m2)


def _n_components(cls: np.ndarray, min_px: int) -> int:
    import cv2

    _, _, stats, _ = cv2.connectedComponentsWithStats(cls.view(np.uint8), connectivity=8)
    return int(np.count_nonzero(stats[1:, cv2.CC_STAT_AREA] >= min_px))


def _downsample(image: np.ndarray, factor: int) -> np.ndarray:
    import cv2

    h, w = image.shape
    return cv2.resize(np.asarray(image, np.float32), (max(1, w // factor), max(1, h // factor)), interpolation=cv2.INTER_AREA)


def decide_polarity(image: np.ndarray, level, *, smooth: np.ndarray | None = None) -> tuple[str, float, dict]:
    """Bright or dark particles, with a confidence in [0, 1].

    Parameters
    ----------
    image : (M, N) ndarray
        The grey image the flatness is measured on (unfiltered is best).
    level : float or (M, N) ndarray
        Grey level that splits the classes (e.g. Otsu's level); compared with ``smooth``.
    smooth : (M, N) ndarray, optional
        The image the classes are taken from (e.g. after a Gaussian); ``image`` if None.

    Returns
    -------
    polarity : {"bright", "dark"}
    confidence : float
        ``min(1, |score| / 0.5)``, 0 when the evidence is balanced (module notes).
    evidence : dict
        ``score`` and the three cues ``flat``, ``topology``, ``size`` (each in [-1, 1]).
    """
    img = np.asarray(image)
    cls_src = img if smooth is None else np.asarray(smooth)
    if cls_src.shape != img.shape:
        raise ValueError(f"smooth shape {cls_src.shape} differs from image shape {img.shape}")
    lev = np.asarray(level, dtype=np.float64)
    factor = int(np.ceil(np.sqrt(img.size / _MAX_PX))) if img.size > _MAX_PX else 1
    if factor > 1:  # evidence on a block-mean copy: the cues are about regions, not pixels
        img = _downsample(img, factor)
        cls_src = _downsample(cls_src, factor)
        if lev.ndim == 2:
            lev = _downsample(lev, factor)
    upper = np.greater(cls_src, lev)
    n = upper.size
    share_up = float(np.count_nonzero(upper)) / n if n else 0.5
    ev = {"flat": 0.0, "topology": 0.0, "size": 0.0}
    if 0 < share_up < 1:
        sd = local_sd(img)
        k = max(1, int(0.2 * n))
        q = np.partition(sd.ravel(), k - 1)[k - 1]
        flat = sd <= q
        n_flat = int(np.count_nonzero(flat))
        if n_flat and np.ptp(sd) > 0:
            ev["flat"] = 1.0 - 2.0 * float(np.count_nonzero(upper & flat)) / n_flat
        n_up, n_lo = _n_components(upper, 5), _n_components(~upper, 5)
        if n_up + n_lo:
            ev["topology"] = (n_up - n_lo) / (n_up + n_lo)
        ev["size"] = 1.0 - 2.0 * share_up
    score = sum(_WEIGHTS[c] * v for c, v in ev.items())
    ev["score"] = score
    polarity = "bright" if score > 0 or (score == 0 and share_up <= 0.5) else "dark"
    return polarity, float(min(1.0, abs(score) / _FULL_SCORE)), ev
