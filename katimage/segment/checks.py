"""Image verdicts: does a segmentation support the particle sizes it produced?

:func:`image_figures` measures what the checks need from a
:class:`~katimage.segment.pipeline.SegmentationResult` (no truth, only the image, the
labels and the particle table); :func:`image_findings` turns the figures into
:class:`~katimage.verdict.Finding` objects. :meth:`Pipeline.run
<katimage.segment.pipeline.Pipeline.run>` fills ``res.findings`` with them.

Each check, with its threshold and the reason for it:

``all_unresolved`` (refused)
    Every object lies below ``min_px_per_d`` of the measure stage: there is no size to
    report (the resolution rule of the paper: fewer than 10 px per diameter leaves the
    ECD error above a few %). The fix names the magnification factor that would resolve
    the median object.
``mostly_unresolved`` (warning)
    More than :data:`UNRESOLVED_SHARE` = 50 % of the objects (not all) lie below
    ``min_px_per_d``: the PSD, which leaves them out, describes the tail of the sizes above the
    limit, and its x50 is not the median of the powder (fluorescent beads of 8 px drawn outside
    the package: 98 % below the limit, x50 of the 2 % left +46 %, status ok before this check).
    Below half, the lower size limit and the share under it are stated with the PSD.
``specks`` (warning)
    More than :data:`SPECK_SHARE` = 30 % of the objects (at least :data:`SPECK_MIN` = 20)
    are smaller than :data:`SPECK_FRACTION` = half the resolution limit (5 px per
    diameter by default). The particles of a PSD that straddles the limit lie just under
    it (the benchmark scenes with the median at 10 px per diameter and a geometric sd of
    1.2 have half their objects unresolved but none under 5 px; at a median of 7 px, 3 %),
    while noise, texture and dust specks that pass ``min_size_px = 5`` measure 2.5-5 px
    (the noise-only field: 91 % of its objects). The share of the objects under the limit
    itself is stated with every PSD (:attr:`katimage.psd.PSD.limit`), not as a warning.
``polarity_weak`` (warning)
    The polarity was decided automatically (``res.info["polarity_source"] ==
    "evidence"``) and its ``polarity_confidence`` (in [0, 1], :mod:`katimage.segment.polarity`:
    ``min(1, |score| / 0.5)`` of the weighted cue vote) is below :data:`POLARITY_MIN` = 0.3,
    i.e. a vote score under 0.15: the flat-background cue and the others nearly cancel.
    The six AMPIS SEM images score 0.72-1.00.
``polarity_suspect`` (warning)
    The background (label 0) is not one connected sea: its largest 8-connected piece
    holds less than :data:`BACKGROUND_CONNECTED_MIN` = 50 % of the background pixels,
    and the objects cover more than 30 % of the frame. Particles lie on a substrate that
    connects around them; when the "background" is broken into islands and the
    "particles" fill the space between them, the two classes are swapped (the SEM case
    of issue 14: the background cut into cells). Measured: 0.97-1.0 on the demo and the
    synthetic scenes. Checked only when the polarity was not decided from the image's
    evidence (given by the user, or by a threshold stage that reports none): the evidence
    vote (:mod:`katimage.segment.polarity`) already weighs the background's topology, and
    dense powder fields with the right polarity have their background cut into pockets
    (the AMPIS SEM images: largest piece 20-49 % at 75-78 % coverage).
``fragmented`` (warning)
    More than :data:`FRAGMENT_SHARE` = 2 % of the objects (at least 3) have their centroid
    inside the convex hull of a larger object. Particles are convex; a centroid inside
    another object's hull is a fragment of it (texture, highlight or a hole cut as a
    separate object). 2 % is the target of issue 13; the demo has none.
``nearly_full`` (warning)
    The objects cover more than :data:`COVERAGE_FULL` = 80 % of the frame: the background
    no longer gives a level for the threshold and the sub-pixel ECD, and a frame-filling
    foreground is usually the swapped polarity. The densest random packing of discs covers
    about 82 %; touching monolayers of spheres imaged for sizing cover 40-70 %.
``low_contrast`` (warning)
    The median particle contrast ``|fg - bg|`` is below :data:`CONTRAST_MIN` = 3 pixel-noise
    sd (:func:`~katimage.segment.noise.pixel_noise_sd`). With two levels 3 sd apart, a
    threshold half-way misclassifies Phi(-1.5) = 6.7 % of the pixels of each class: ragged
    outlines, holes and specks.
``threshold_in_noise`` (warning)
    The threshold lies within :data:`NOISE_K` = 3 noise sd of the background level
    (:func:`~katimage.segment.noise.background_stats` of the filtered image); the noise sd
    is the pixel noise of the raw image (:func:`~katimage.segment.noise.pixel_noise_sd`)
    times the measured noise gain of the pipeline's filters (texture of the background is
    structure, not noise, and is not counted). Phi(-3) = 0.13 % of
    the background pixels cross it by noise alone, which on a 1 Mpx field is more than a
    thousand false pixels (the near-empty-field case of issue 13: 65,000 specks on six
    fields). The message says when the field is also nearly empty (coverage under 1 %),
    the situation where a per-image threshold falls into the noise.
``blurred`` (warning)
    The apparent edge blur of the particles exceeds :data:`BLUR_MAX` = 0.12 of their
    median diameter. Per resolved particle, blur sd = contrast / (sqrt(2 pi) x the
    steepest grey-level gradient at its outline), on the image smoothed by 1 px (1.2 px,
    the smoothing and the Sobel kernel measured on drawn discs, removed in quadrature);
    the median over the particles is compared. On small particles the figure
    underestimates a wide PSF (the core loses contrast too): the benchmark scenes of
    ``benchmarks/accuracy_vs_time.py`` at 10 px per diameter give 0.047 for a PSF of
    0.05 d, 0.088 for 0.1 d (median ECD error 0.5 %) and 0.158 for 0.25 d (median error
    11.7 %); 0.12 lies half-way between the last two. A highlight or a halo only steepens the
    gradient, so they can hide blur but not fake it (the demo fields: 0.025). Where the edge
    fit ran, its image-wide blur over the median diameter is taken when larger: on
    Phong-lit spheres (a specular spot, directional shading; 10 px/d, PSF 0.15-0.2 d) the
    gradient figure stayed under 0.12 while the fitted blur was 0.19-0.23 d and ``d_um``
    -11 %.
``scale_bar`` (warning)
    A strip of exactly uniform pixels longer than 20 % of the image side and at least 10
    times longer than thick (:func:`~katimage.segment.roi.find_scale_bars`): a burnt-in
    scale bar. A micrograph with pixel noise has no exactly uniform 5 x 5 patch (at most
    0.4 % of the rows of the sem_sio2 images hold one); the split stage would cut a bar
    into squares, so it is found in the image, not among the objects.

``shading`` (warning)
    The image's fitted limb shading (``limb_amp``, :mod:`katimage.segment.edge_profile`)
    is within :data:`LIMB_AT_BOUND` = 0.01 of a bound of its fit: ``LIMB_MAX`` = 3, or
    ``LIMB_MIN`` = -1 (a rim without contrast) with no concave curvature (``curv_amp`` 0: an
    absorbing sphere's thickness profile fits -1 with ``curv_amp`` 0.2-0.25). The interior
    is then likely brighter-centred, or rimmed, beyond what the edge model describes.
    Measured on spheres drawn by a second independent renderer (``tests/_lit_spheres.py``:
    diffuse + specular Phong lighting, the light 35-60 deg above the field, 10 and 20 px/d,
    PSF 0.1 d): the limb went to -1.00 and ``d_um`` came out +4.0 and +5.4 % (median). On issue 13's test fields the limb stays within -0.3 and +0.5,
    on flat discs it is 0, on the AMPIS SEM images +1.16 and +1.69 where it is fitted.
    Also when a model the optics fit refused at a bound (a halo at its amplitude's bound, a
    curvature that bulges) would have removed more than :data:`MISFIT_MAX` = 50 % of the
    selected model's cost (``optics_misfit``): the profiles hold a ring the model cannot follow.
    Measured: dense absorbing spheres with a bright Fresnel fringe at 16 px/d
    (``tests/test_lit_spheres.py``) 0.86 and x50 -2.8 %; the AMPIS images 0-0.07, the demo and
    issue 13's fields 0.
``count_fallback`` (warning)
    More than :data:`COUNT_FALLBACK_SHARE` = 50 % of the resolved particles off the frame's
    edge have neither an edge fit (``edge_ok``) nor a grey-level integral (``subpx_ok``): their
    ``d_um`` is the pixel count at the threshold, which the blur and the threshold's place
    bias by several % (the measure stage's notes: 7.5 % median at a PSF of 0.25 d). It
    happens where the particles have no background around them (packed islands: on
    ``tests/_truth_fields.dense_islands`` of 12 px spheres under a PSF of 0.21 d, 91 % of
    them, +12 %) and on dense SEM clusters (two of the three ``sem_sio2`` images: 55 and
    76 %). The six AMPIS SEM images: at most 1.1 %; the truth fields of the accuracy tests:
    at most 1 %. Checked only when the measure stage's ``diameter`` is not ``"count"``.
``background_structured`` (warning)
    The background between the objects is no bare substrate: its robust sd (in the filtered
    image, :func:`~katimage.segment.noise.background_stats`) is more than
    :data:`STRUCTURE_MAX` = 0.25 of the particle contrast (the median grey level of the
    particles' pixels minus the background's, in the same image) and more than
    :data:`STRUCTURE_NOISE_MIN` = 3 filtered-noise sd (structure, not noise: a noisy flat
    field is ``low_contrast``'s case). Deeper layers of particles, a packed layer or a rough
    substrate lie in the background; no threshold separates particles from it, and the
    objects are then often the brightest parts of particles (their caps or rims) rather than
    whole particles. Measured (sd over the contrast): the six AMPIS SEM images 0.030-0.059,
    blobs 0.050, the demo 0.036, issue 13's truth fields 0.010-0.020, the lit spheres, the
    dense islands and the crowded benchmark field 0.011-0.027, the two ``sem_sio2``
    monolayers 0.135 and 0.178; the seven ``sem_sio2`` multilayers 0.32-0.45 (their objects:
    bright caps, cut into pieces) and a truth field over a blurred dense layer of deeper
    particles 0.35 (``tests/test_segment_real.py``).

``grainy`` (warning)
    The same spread is more than :data:`GRAIN_MAX` = 0.15 of the particle contrast (and the
    background is not ``background_structured``): noise or a grainy texture of the substrate
    that the filters leave (a correlated texture, such as a TEM's carbon film, passes the
    smoothing that white noise does not) reaches the threshold, the outlines are ragged and the
    split cuts particles into pieces. Measured on dense dark spheres (``tests/_truth_fields.py``,
    24 px/d, 35 % covered) with a carbon-like grain (Gaussian-correlated, sd 1.5 px) of 0, 5, 7,
    10 % of the level at 100 photons a pixel: 0.079, 0.119, 0.154, 0.206, x50 -0.4, -0.2, -1.5,
    -34 % (1680 objects for 690 particles, status ok until this check); at 30 photons 0.137
    (-2.0 %, ``low_contrast``), 0.171 (-6.4 %), 0.220 (-44 %). A Gaussian of 2 px instead of 1
    brings the 10 % field to -0.1 %, and :meth:`Pipeline.run
    <katimage.segment.pipeline.Pipeline.run>` does that itself where the spread is a correlated
    texture (the finding ``smoothed``). The AMPIS images, blobs, the demo and issue 13's truth
    fields: 0.010-0.059; the ``sem_sio2`` monolayers 0.135 and 0.178 (the second warns).

``saturated`` (warning)
    More than :data:`SATURATED_SHARE` = 20 % of the resolved particles off the frame's edge
    have their own level (the median of their core, ``fg_grey``, or of their background
    annulus, ``bg_grey``) at the image's extreme value (its maximum or minimum): the
    detector clipped them, their edge profiles are cut flat, and the grey-level diameters
    (edge fit, integral) are biased. An unclipped image's noise spreads every level below
    its maximum, so a particle's median reaches it only when most of its core is clipped.
    Not checked on two-level images (at least :data:`TWO_LEVEL_SHARE` = 90 % of the pixels at
    the extremes: binary renderings such as ISO TR 19672). Measured on ``tests/_truth_fields.py``
    fields (20 px/d, 8 bits) whose grey scale was stretched until particles clip: 0 % of the
    particles clipped at a stretch of 1.2, 0-1.5 % at 1.4 (bias unchanged, -1.0 and +1.2 %),
    28-41 % at 1.6 (bias -1.7 and -2.4 % instead of -1.0 and +1.3 %), 99-100 % at 2.5
    (+9 and +16 %, recall 0.73-0.87); the AMPIS SEM images, whose bright rims clip (0.5-1.9 %
    of their pixels at 255), 0 %; blobs (31 grey levels, its top level 2 % of the pixels) 6 %.

``hollow`` (warning)
    More than :data:`HOLLOW_SHARE` = 20 % of the objects are rings around a round hole that the
    split took for their centre (``res.info["n_hollow"]``, :func:`katimage.segment.geometry.hollow_holes`):
    beads in bright field (a dark rim around a centre at or above the background), shells.
    They are counted as one particle each, but their interior is not a particle's level: the
    core level the sub-pixel diameters start from lies near the background's, and their
    ``d_um`` is not a solid particle's edge. Measured on bright-field bead fields drawn
    outside the package (``tests/_bead_fields.py``, rims 0.3 of the radius wide, 12-30 px/d):
    about 85-100 % of the objects; x50 of ``d_um`` +3 % at 20 px/d, -1 % at 30 and +33 % at 12 (there
    the edge fit is refused and the mid-level count lies between two near levels); the six AMPIS
    images, blobs and the ``sem_sio2`` images: 0 or 1 hole (under 1 % of the objects),
    fluorescent beads 0.

A nearly empty field alone is not a fault: the after fields of a KAT experiment are
near-empty by design; it is reported only together with a threshold inside the noise.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from katimage.verdict import Finding

__all__ = ["image_figures", "image_findings", "check_segmentation"]

SPECK_SHARE = 0.3
UNRESOLVED_SHARE = 0.5  # share of the objects under min_px_per_d above which "mostly_unresolved" warns
SPECK_MIN = 20
SPECK_FRACTION = 0.5
POLARITY_MIN = 0.3
BACKGROUND_CONNECTED_MIN = 0.5
FRAGMENT_SHARE = 0.02
COVERAGE_FULL = 0.8
CONTRAST_MIN = 3.0
NOISE_K = 3.0
NEARLY_EMPTY = 0.01
BLUR_MAX = 0.12
COUNT_FALLBACK_SHARE = 0.5
LIMB_AT_BOUND = 0.01  # a fitted limb this close to LIMB_MIN or LIMB_MAX is at its bound
SATURATED_SHARE = 0.2  # share of the resolved particles whose own level is clipped above which "saturated" warns
TWO_LEVEL_SHARE = 0.9  # share of the pixels at the image's two extremes above which it is a two-level (binary) image
STRUCTURE_MAX = 0.25  # background sd / particle contrast above which the background is not a bare substrate
GRAIN_MAX = 0.15  # background sd / particle contrast (filtered image) above which noise or grain reaches the threshold
STRUCTURE_NOISE_MIN = 3.0  # ... and background sd / filtered noise sd above which its spread is structure
HOLLOW_SHARE = 0.2  # share of the objects that are rings around a hollow centre above which "hollow" warns
MISFIT_MAX = 0.5  # share of the optics fit's cost a model refused at a bound may remove before "shading" warns
_ROWS_PER_STRIP = 256  # the edge-blur figure is measured in row strips (bounded temporaries)


def _min_px_per_d(pipeline) -> float | None:
    if pipeline is None:
        return None
    v = getattr(pipeline.measure, "min_px_per_d", None)
    return float(v) if v is not None else None


def _fragments(labels: np.ndarray) -> tuple[int, int]:
    """(objects whose centroid lies inside a larger object's convex hull, objects tested).

    The one definition of a fragment (:func:`katimage.segment.qa.hull_fragments`): objects of
    at least 10 px on both sides.
    """
    from katimage.segment.qa import hull_fragments

    ids, inside = hull_fragments(labels)
    return int(inside.sum()), int(ids.size)


def _edge_blur(image: np.ndarray, labels: np.ndarray, table) -> float:
    """Median over resolved, non-edge particles of (edge blur sd [px]) / (diameter [px]); NaN if none."""
    import cv2

    if not len(table) or "fg_grey" not in table or "bg_grey" not in table:
        return float("nan")
    use = np.asarray(table["resolved"], bool) & ~np.asarray(table["edge"], bool)
    if not use.any():
        return float("nan")
    n_lab = int(labels.max())
    per = np.zeros(n_lab + 1)
    H = labels.shape[0]
    k = np.ones((5, 5), np.uint8)
    for r0 in range(0, H, _ROWS_PER_STRIP):  # row strips: no full-image float or label copies
        r1 = min(r0 + _ROWS_PER_STRIP, H)
        # rows a..b: the strip, 1 row for the Sobel, 4 for the Gaussian's 9-tap kernel (exact: same taps)
        a, b = max(r0 - 5, 0), min(r1 + 5, H)
        img = cv2.GaussianBlur(np.asarray(image[a:b], np.float32), (0, 0), 1.0)
        c, d = max(r0 - 2, 0), min(r1 + 2, H)  # the 5 x 5 ring
        lab_cv = labels[c:d].astype(np.uint16 if n_lab < 2**16 else np.float32)  # exact (float32: labels < 2**24)
        grown = cv2.dilate(lab_cv, k)[r0 - c:r1 - c]
        ring = cv2.erode(lab_cv, k)[r0 - c:r1 - c] == 0
        del lab_cv
        ring &= grown > 0  # 2 px either side of the outlines
        at = np.flatnonzero(ring)  # flat gathers: several times faster than (ys, xs) fancy indexing
        lab_ring = np.take(grown, at)
        if lab_ring.dtype != np.uint16:
            lab_ring = lab_ring.astype(np.int64)
        del grown, ring
        gx, gy = _sobel_at(img, r0 - a + at // labels.shape[1], at % labels.shape[1])  # rows of img
        g_ring = np.hypot(gx, gy) * np.float32(0.125)
        del gx, gy, img, at
        # the largest gradient of each label: sort by label (uint16: numpy's radix sort), reduce each run
        order = np.argsort(lab_ring, kind="stable")
        lab_ring, g_ring = lab_ring[order], g_ring[order]
        if lab_ring.size:
            starts = np.flatnonzero(np.r_[True, lab_ring[1:] != lab_ring[:-1]])
            got = lab_ring[starts].astype(np.int64)
            per[got] = np.maximum(per[got], np.maximum.reduceat(g_ring, starts))
    ids = np.asarray(table["label"], np.int64)[use]
    gmax = per[ids]
    contrast = np.abs(np.asarray(table["fg_grey"], float) - np.asarray(table["bg_grey"], float))[use]
    d_px = np.asarray(table["px_per_d"], float)[use]
    ok = (gmax > 0) & np.isfinite(contrast)  # a particle without its own levels has no contrast (NaN)
    if not ok.any():
        return float("nan")
    sd_tot = contrast[ok] / (np.sqrt(2 * np.pi) * gmax[ok])
    sd = np.sqrt(np.clip(sd_tot**2 - 1.2**2, 0.0, None))  # 1.2 px: the 1 px smoothing and the Sobel, measured on drawn discs
    return float(np.median(sd / d_px[ok]))


def _sobel_at(img: np.ndarray, y: np.ndarray, x: np.ndarray):
    """3 x 3 Sobel gradients ``gx, gy`` (float32, not scaled) of the float32 image ``img`` at the pixels ``(y, x)``.

    ``img`` is a strip of an image: the rows above and below each pixel are in it, or the
    pixel is on the image's first or last row. Borders are reflected (``BORDER_REFLECT_101``,
    as ``cv2.Sobel``) and the sums are taken in a fixed order, in float32:
    ``gx = (R0 + 2 R1 + R2) - (L0 + 2 L1 + L2)`` and ``gy = (L2 + 2 M2 + R2) - (L0 + 2 M0 + R0)``
    (rows 0, 1, 2 above, at and below; columns L, M, R left, at and right). Each bracket is
    a 1-2-1 sum of the strip (vertical for ``gx``, horizontal for ``gy``), taken once for
    the strip with a reflected frame; the differences are taken at the pixels only (the
    edge-blur figure needs the gradient on the rings around the outlines: 14 % of the
    pixels of a crowded 4096 x 4096 field of 5600 particles).
    """
    h, w = img.shape
    i_up, i_dn = min(1, h - 1), max(h - 2, 0)  # the reflected rows above row 0 and below row h - 1
    j_lf, j_rt = min(1, w - 1), max(w - 2, 0)
    # vertical 1-2-1 sums (rows of img), a reflected column on each side
    vert = np.empty((h, w + 2), np.float32)
    _sum_121(img[:-2], img[1:-1], img[2:], vert[1:-1, 1:-1])
    vert[0, 1:-1] = img[i_up] + 2 * img[0] + img[1 if h > 1 else 0]
    vert[-1, 1:-1] = img[h - 2 if h > 1 else 0] + 2 * img[-1] + img[i_dn]
    vert[:, 0] = vert[:, 1 + j_lf]
    vert[:, -1] = vert[:, 1 + j_rt]
    # horizontal 1-2-1 sums (columns of img), a reflected row above and below
    horiz = np.empty((h + 2, w), np.float32)
    _sum_121(img[:, :-2], img[:, 1:-1], img[:, 2:], horiz[1:-1, 1:-1])
    horiz[1:-1, 0] = img[:, j_lf] + 2 * img[:, 0] + img[:, 1 if w > 1 else 0]
    horiz[1:-1, -1] = img[:, w - 2 if w > 1 else 0] + 2 * img[:, -1] + img[:, j_rt]
    horiz[0] = horiz[1 + i_up]
    horiz[-1] = horiz[1 + i_dn]
    at_v = y * (w + 2) + x + 1
    at_h = (y + 1) * w + x
    gx = vert.reshape(-1)[at_v + 1] - vert.reshape(-1)[at_v - 1]
    gy = horiz.reshape(-1)[at_h + w] - horiz.reshape(-1)[at_h - w]
    return gx, gy


def _sum_121(a: np.ndarray, b: np.ndarray, c: np.ndarray, out: np.ndarray) -> None:
    """``out[...] = a + 2 * b + c`` (float32, in this order), without temporaries.

    ``2 * b + a`` is ``a + 2 * b`` exactly (IEEE addition commutes), then ``+ c``.
    """
    np.multiply(b, 2, out=out)
    out += a
    out += c


def _background_connected(labels: np.ndarray) -> float:
    """Share of the background pixels in the largest 8-connected background piece.

    One flood fill from the first background pixel: a piece that holds more than half of
    the background is the largest; only when it holds less are all the pieces labelled
    (a label image of 4 bytes a pixel).
    """
    import cv2

    bg = cv2.compare(labels, 0, cv2.CMP_EQ) if labels.dtype in (np.uint8, np.int32, np.float32) else \
        (labels == 0).astype(np.uint8) * np.uint8(255)
    total = cv2.countNonZero(bg)
    if total == 0:
        return 0.0
    seed = int(np.argmax(bg.reshape(-1)))
    y, x = divmod(seed, bg.shape[1])
    filled = cv2.floodFill(bg, None, (x, y), 1, flags=8)[0]  # 255 -> 1 over the seed's 8-connected piece
    if 2 * filled > total:
        return float(filled) / total
    bg[bg == 1] = 255
    n, _, stats, _ = cv2.connectedComponentsWithStats(bg, connectivity=8)
    if n <= 1:
        return 0.0
    return float(stats[1:, cv2.CC_STAT_AREA].max()) / total


def _filtered(res, pipeline) -> np.ndarray:
    if res.filtered is not None:
        return res.filtered
    out = res.image
    for stage in (pipeline.filters if pipeline is not None else ()):
        out = stage.apply(out, res.px_um)
    return out


def _noise_gain(pipeline, px_um: float) -> float:
    """sd of white noise of sd 1 after the pipeline's filter stages (1 without filters).

    Measured on a 128 x 128 noise patch (fixed seed) rather than derived, so that any
    filter plugin is handled. A Gaussian of sigma 1 px gives about 0.28.
    """
    filters = tuple(pipeline.filters) if pipeline is not None else ()
    if not filters:
        return 1.0
    try:
        return _noise_gain_of(filters, float(px_um))
    except TypeError:  # a third-party filter that is not hashable
        return _noise_gain_of.__wrapped__(filters, float(px_um))


@functools.lru_cache(maxsize=32)
def _noise_gain_of(filters: tuple, px_um: float) -> float:
    """:func:`_noise_gain` of a tuple of (frozen, hashable) filter stages, once per process."""
    patch = np.random.default_rng(12345).normal(0.0, 1.0, (128, 128))
    out = patch
    for stage in filters:
        out = stage.apply(out, px_um)
    core = np.asarray(out, dtype=np.float64)[16:-16, 16:-16]
    return float(np.std(core))


def _clipped_share(image: np.ndarray, t, resolved: np.ndarray) -> float:
    """Share of the resolved particles off the frame's edge whose ``fg_grey`` or ``bg_grey`` is the
    image's maximum or minimum (``saturated``; NaN on a two-level image or without such particles)."""
    if "fg_grey" not in t or "bg_grey" not in t or "edge" not in t:
        return float("nan")
    use = resolved & ~np.asarray(t["edge"], bool)
    if not use.any():
        return float("nan")
    img = np.asarray(image)
    lo, hi = img.min(), img.max()
    fg, bg = np.asarray(t["fg_grey"], float)[use], np.asarray(t["bg_grey"], float)[use]
    share = float(np.mean((fg == float(lo)) | (fg == float(hi)) | (bg == float(lo)) | (bg == float(hi))))
    # the two-level test counts the whole frame: only where some particle is clipped (a two-level
    # image's particles all are), one comparison at a time (no frame-sized temporaries beside it)
    if share > 0 and (lo == hi or
                      np.count_nonzero(img == lo) + np.count_nonzero(img == hi) >= TWO_LEVEL_SHARE * img.size):
        return float("nan")
    return share


def image_figures(res, pipeline=None, *, filtered: np.ndarray | None = None, noise_sd: float | None = None,
                  background: tuple | None = None, foreground: tuple | None = None) -> dict:
    """The measured figures the image checks decide on.

    Parameters
    ----------
    res : SegmentationResult
    pipeline : Pipeline, optional
        The pipeline that produced ``res`` (for ``min_px_per_d`` and, when ``res.filtered``
        was not kept, to filter the image again for the noise floor of the threshold).
    filtered : (M, N) ndarray, optional
        The image after the pipeline's filters, when the caller still holds it
        (:meth:`Pipeline.run <katimage.segment.pipeline.Pipeline.run>`): not filtered again.
    noise_sd : float, optional
        :func:`~katimage.segment.noise.pixel_noise_sd` of ``res.image``, when already measured.
    background : (float, float, int), optional
        :func:`~katimage.segment.noise.background_stats` of the filtered image and
        ``res.labels > 0``, when the caller measured it before letting the filtered image
        go (then ``filtered`` is not needed).
    foreground : (float, float, int), optional
        The same statistics of the particles' pixels (``background_stats(filtered, res.labels
        == 0, margin_px=0)``), measured with ``background``.

    Returns
    -------
    dict
        ``n_objects``, ``n_unresolved``, ``unresolved_share``, ``median_px_per_d``,
        ``min_px_per_d``, ``coverage``, ``background_connected``, ``n_fragments``,
        ``fragment_share``, ``noise_sd``, ``contrast_noise``, ``threshold_k``,
        ``polarity_confidence``, ``blur_per_d``, ``count_fallback_share``, ``n_scale_bar``,
        ``clipped_share``, ``background_sd`` (filtered image), ``background_structure`` (that sd over the particle
        contrast), ``structure_noise`` (that sd over the filtered noise sd), ``hollow_share``; NaN / None where
        not defined.
    """
    from katimage.segment.noise import background_stats, pixel_noise_sd

    t = res.table
    labels = res.labels
    n = len(t)
    fig: dict = {"n_objects": n, "min_px_per_d": _min_px_per_d(pipeline)}
    resolved = np.asarray(t["resolved"], bool) if n else np.zeros(0, bool)
    fig["n_unresolved"] = int(np.count_nonzero(~resolved))
    fig["unresolved_share"] = float(np.mean(~resolved)) if n else float("nan")
    ppd = np.asarray(t["px_per_d"], float) if n else np.zeros(0)
    fig["median_px_per_d"] = float(np.median(ppd)) if n else float("nan")
    speck_px = SPECK_FRACTION * (fig["min_px_per_d"] or 10.0)
    fig["speck_px"] = speck_px
    fig["n_specks"] = int(np.count_nonzero(ppd < speck_px))
    fig["speck_share"] = fig["n_specks"] / n if n else float("nan")
    fg = labels > 0
    fig["coverage"] = float(np.count_nonzero(fg)) / fg.size
    fig["background_connected"] = _background_connected(labels)
    nf, nt = _fragments(labels) if n else (0, 0)
    fig["n_fragments"], fig["fragment_share"] = nf, (nf / nt if nt else float("nan"))
    noise = float(noise_sd) if noise_sd is not None else pixel_noise_sd(res.image)
    fig["noise_sd"] = noise
    if n and "fg_grey" in t and "bg_grey" in t:
        use = resolved if resolved.any() else np.ones(n, bool)
        contrast = np.abs(np.asarray(t["fg_grey"], float) - np.asarray(t["bg_grey"], float))[use]
        contrast = contrast[np.isfinite(contrast)]  # a particle without its own level (no annulus) has none
        fig["contrast_noise"] = (float(np.median(contrast) / noise) if noise > 0 else float("inf")) if contrast.size \
            else float("nan")
    else:
        fig["contrast_noise"] = float("nan")
    fig["threshold_k"] = float("nan")
    fig["background_sd"] = fig["background_structure"] = fig["structure_noise"] = float("nan")
    if n and noise > 0:
        if background is None or foreground is None:
            f_img = np.asarray(filtered if filtered is not None else _filtered(res, pipeline))
            background = background_stats(f_img, fg) if background is None else background
            foreground = background_stats(f_img, ~fg, margin_px=0) if foreground is None else foreground
            del f_img
        c, bg_sd, nb = background
        noise_f = noise * _noise_gain(pipeline, res.px_um)
        fig["noise_sd_filtered"] = noise_f
        if nb >= 100 and np.isfinite(bg_sd):
            fig["background_sd"] = float(bg_sd)
            con = abs(float(foreground[0]) - c)
            fig["background_structure"] = float(bg_sd / con) if con > 0 else float("inf")
            fig["structure_noise"] = float(bg_sd / noise_f) if noise_f > 0 else float("inf")
        level = np.asarray(res.threshold, dtype=np.float64)
        if nb >= 100 and noise_f > 0:
            if level.ndim == 0:
                fig["threshold_k"] = float(abs(float(level) - c) / noise_f)
            elif level.shape == fg.shape:  # the filtered image has the image's shape
                fig["threshold_k"] = float(np.median(np.abs(level[~fg] - c)) / noise_f)
    info = res.info if isinstance(res.info, dict) else {}
    fig["polarity_source"] = info.get("polarity_source")
    fig["hollow_share"] = float(info["n_hollow"]) / n if n and "n_hollow" in info else float("nan")
    fig["polarity_confidence"] = (info.get("polarity_confidence")
                                  if info.get("polarity_source", "evidence") == "evidence" else None)
    fig["blur_per_d"] = _edge_blur(res.image, labels, t) if n else float("nan")
    fig["limb_amp"] = fig["curv_amp"] = fig["optics_misfit"] = float("nan")
    if n and "edge_sigma_px" in t and "px_per_d" in t and "edge_ok" in t:
        # the edge fit's blur: a highlight or shading steepens the outline's gradient, not the fit's sigma
        use = resolved & ~np.asarray(t["edge"], bool)
        sig = float(np.asarray(t["edge_sigma_px"], float)[0])
        if use.any() and np.isfinite(sig) and np.asarray(t["edge_ok"], bool).any():  # a fitted sigma, not a guess
            fit_bl = sig / float(np.median(np.asarray(t["px_per_d"], float)[use]))
            fig["blur_per_d"] = float(np.nanmax([fig["blur_per_d"], fit_bl]))
        for k in ("limb_amp", "curv_amp", "optics_misfit"):
            if k in t:
                fig[k] = float(np.asarray(t[k], float)[0])
    fig["clipped_share"] = _clipped_share(res.image, t, resolved) if n else float("nan")
    fig["count_fallback_share"] = float("nan")
    if (n and "edge_ok" in t and "subpx_ok" in t and "edge" in t
            and getattr(getattr(pipeline, "measure", None), "diameter", "count") != "count"):
        use = resolved & ~np.asarray(t["edge"], bool)
        if use.any():
            sized = np.asarray(t["edge_ok"], bool) | np.asarray(t["subpx_ok"], bool)
            fig["count_fallback_share"] = float(np.mean(~sized[use]))
    from katimage.segment.roi import find_scale_bars

    nbar = len(find_scale_bars(res.image))
    fig["n_scale_bar"] = nbar
    return fig


def image_findings(fig: dict) -> list[Finding]:
    """Findings from the figures of :func:`image_figures` (thresholds: module notes)."""
    out: list[Finding] = []
    n = fig["n_objects"]
    rule = fig.get("min_px_per_d")
    rule_txt = f"{rule:g}" if rule else "min_px_per_d"
    med = fig["median_px_per_d"]
    magnify = rule / med if rule and med > 0 else float("nan")  # NaN: no objects, or a median of 0 px
    resolution_fix = (f"image at about {math.ceil(magnify * 10) / 10:g}x the magnification" if np.isfinite(magnify)
                      else "image at a higher magnification") + \
        " (or a finer pixel size), or lower min_px_per_d of the measure stage if a larger size error is acceptable"
    if n and fig["n_unresolved"] == n and rule:
        out.append(Finding(
            "refused", "all_unresolved",
            f"all {n} objects lie below the resolution limit of {rule_txt} px per diameter (median {med:.3g} px): "
            "no particle size can be reported", resolution_fix))
    elif n and rule and fig["unresolved_share"] > UNRESOLVED_SHARE:
        out.append(Finding(
            "warning", "mostly_unresolved",
            f"{fig['n_unresolved']} of {n} objects ({100 * fig['unresolved_share']:.0f} %) lie below the resolution limit "
            f"of {rule_txt} px per diameter (median {med:.3g} px): the PSD describes the "
            f"{100 * (1 - fig['unresolved_share']):.0f} % above it, not the powder (its x50 is not the powder's)",
            resolution_fix))
    if n and fig.get("n_specks", 0) >= SPECK_MIN and fig.get("speck_share", 0.0) > SPECK_SHARE and \
            not (fig["n_unresolved"] == n and rule):
        out.append(Finding(
            "warning", "specks",
            f"{fig['n_specks']} of {n} objects ({100 * fig['speck_share']:.0f} %) are under {fig['speck_px']:.3g} px "
            f"across, half the resolution limit of {rule_txt} px: specks, not the tail of the particle sizes",
            "check the threshold (noise, dust or texture is being segmented), smooth more, "
            "or image at a higher magnification"))
    pc = fig.get("polarity_confidence")
    if pc is not None and np.isfinite(pc) and pc < POLARITY_MIN:
        out.append(Finding(
            "warning", "polarity_weak",
            f"polarity confidence {pc:.2f} (< {POLARITY_MIN:g}): bright or dark particles is barely decided",
            "set polarity = \"bright\" or \"dark\" in the threshold stage"))
    if (n and fig.get("polarity_source") != "evidence" and fig["coverage"] > 0.3
            and fig["background_connected"] < BACKGROUND_CONNECTED_MIN):
        out.append(Finding(
            "warning", "polarity_suspect",
            f"the background is broken into islands (largest piece {100 * fig['background_connected']:.0f} % of it) "
            f"while objects cover {100 * fig['coverage']:.0f} % of the frame: the background was probably segmented "
            "as particles",
            "set the other polarity in the threshold stage and look at the overlay"))
    if fig["n_fragments"] >= 3 and fig["fragment_share"] > FRAGMENT_SHARE:
        out.append(Finding(
            "warning", "fragmented",
            f"{fig['n_fragments']} of {n} objects ({100 * fig['fragment_share']:.1f} %) lie inside the convex hull "
            "of a larger object: particles cut into fragments",
            "smooth more before the threshold (texture, highlights) or fill holes; look at the overlay"))
    if fig["coverage"] > COVERAGE_FULL:
        out.append(Finding(
            "warning", "nearly_full",
            f"objects cover {100 * fig['coverage']:.0f} % of the frame (> {100 * COVERAGE_FULL:g} %): "
            "no background left to set the levels",
            "check the polarity, or image a sparser field"))
    cn = fig["contrast_noise"]
    if n and np.isfinite(cn) and cn < CONTRAST_MIN:
        out.append(Finding(
            "warning", "low_contrast",
            f"particle contrast is {cn:.2g} x the pixel noise sd ({fig['noise_sd']:.3g} grey levels; "
            f"< {CONTRAST_MIN:g}): outlines are set by the noise",
            "increase the exposure or dwell time, or add a median/gaussian filter stage"))
    k = fig["threshold_k"]
    if n and np.isfinite(k) and k < NOISE_K:
        empty = fig["coverage"] < NEARLY_EMPTY
        where = f" of a nearly empty field ({100 * fig['coverage']:.2g} % covered)" if empty else ""
        out.append(Finding(
            "warning", "threshold_in_noise",
            f"the threshold{where} lies {k:.2g} noise sd from the background level (< {NOISE_K:g}): "
            "noise crosses it",
            "use the threshold learned on the before fields (or a manual level) above the noise, "
            "or smooth more"))
    bl = fig.get("blur_per_d", float("nan"))
    if n and np.isfinite(bl) and bl > BLUR_MAX:
        out.append(Finding(
            "warning", "blurred",
            f"particle edges are blurred by a sd of {bl:.2f} x the median diameter (> {BLUR_MAX:g}): "
            "the diameters may be biased by several % (more where the particles are shaded spheres)",
            "focus, or image at a higher magnification so that the blur is a smaller share of the diameter"))
    from katimage.segment.edge_profile import LIMB_MAX, LIMB_MIN

    lb, cv = fig.get("limb_amp", float("nan")), fig.get("curv_amp", float("nan"))
    pinned = np.isfinite(lb) and ((lb <= LIMB_MIN + LIMB_AT_BOUND and not cv > 0) or lb >= LIMB_MAX - LIMB_AT_BOUND)
    mf = fig.get("optics_misfit", float("nan"))
    shading = None  # (message, fix)
    if np.isfinite(mf) and mf > MISFIT_MAX:
        shading = (f"the particles' edge profiles hold a ring or a shading beyond the bounds of the edge model (a "
                   f"model at its bound would remove {100 * mf:.0f} % of the fit's misfit, > {100 * MISFIT_MAX:g} %): "
                   "a bright or dark fringe stronger than the particles' contrast, or a bulge inside them; their "
                   "diameters may be biased by a few %",
                   "compare d_um with d_count_um and area_subpx_um2 on the overlay; in TEM, image closer to focus "
                   "(a weaker Fresnel fringe)")
    elif pinned:
        shading = (f"the edge fit's limb shading ran to its bound ({lb:+.2f}): the particles' interior (a specular "
                   "highlight, light from one side, a rim far brighter than the centre) is beyond the flat or "
                   "dome-shaped one the edge model describes, and their diameters may be biased by several %",
                   "image with diffuse light (no specular highlight), or compare d_um with d_count_um and "
                   "area_subpx_um2 on the overlay")
    if n and shading is not None:
        out.append(Finding("warning", "shading", *shading))
    cf = fig.get("count_fallback_share", float("nan"))
    if n and np.isfinite(cf) and cf > COUNT_FALLBACK_SHARE:
        out.append(Finding(
            "warning", "count_fallback",
            f"{100 * cf:.0f} % of the resolved particles have neither an edge fit nor a grey-level integral "
            f"(> {100 * COUNT_FALLBACK_SHARE:g} %): their diameters are pixel counts at the threshold, "
            "biased by the blur (several %)",
            "disperse the particles so that background surrounds them, or image at a higher magnification; "
            "look at the overlay"))
    cs = fig.get("clipped_share", float("nan"))
    if n and np.isfinite(cs) and cs > SATURATED_SHARE:
        out.append(Finding(
            "warning", "saturated",
            f"{100 * cs:.0f} % of the resolved particles have their own grey level (core or background around them) at "
            f"the image's extreme value (> {100 * SATURATED_SHARE:g} %): the detector clipped them, their edge profiles "
            "are cut flat and their diameters are biased (several %)",
            "lower the exposure, gain or contrast (SEM: brightness / contrast) so that no particle reaches the full "
            "scale; compare d_um with d_count_um on the overlay"))
    hs = fig.get("hollow_share", float("nan"))
    if n and np.isfinite(hs) and hs > HOLLOW_SHARE:
        out.append(Finding(
            "warning", "hollow",
            f"{100 * hs:.0f} % of the objects are rings around a round hole (> {100 * HOLLOW_SHARE:g} %: beads in bright "
            "field, shells): each is counted as one particle, but its centre is not the particle's level and its "
            "d_um is not a solid particle's edge (several % off)",
            "count them as they are; size them where they look solid (fluorescence, dark field, another focus), "
            "or compare d_um with d_count_um on the overlay"))
    st, sn = fig.get("background_structure", float("nan")), fig.get("structure_noise", float("nan"))
    if n and np.isfinite(st) and st > STRUCTURE_MAX and sn > STRUCTURE_NOISE_MIN:
        out.append(Finding(
            "warning", "background_structured",
            f"the background between the objects is no bare substrate: its spread (sd {fig['background_sd']:.3g} grey) "
            f"is {st:.2f} of the particle contrast (> {STRUCTURE_MAX:g}) and {sn:.3g} x the noise: deeper layers of "
            "particles, a packed layer or a rough substrate. No threshold separates particles from it; the objects "
            "may be the brightest parts of particles (caps, rims), not whole particles",
            "disperse the powder to a monolayer on a flat substrate (the KAT images particles on the substrate); "
            "look at the overlay"))
    elif n and np.isfinite(st) and st > GRAIN_MAX:
        out.append(Finding(
            "warning", "grainy",
            f"the background's spread after the filters (sd {fig['background_sd']:.3g} grey) is {st:.2f} of the particle "
            f"contrast (> {GRAIN_MAX:g}): noise or a grainy substrate reaches the threshold, outlines are ragged and "
            "particles may be cut into pieces (too many, too small objects)",
            "smooth more before the threshold (gaussian sigma_px 2, or a median stage) and look at the overlay; "
            "or image with more dose or exposure"))
    if fig["n_scale_bar"]:
        out.append(Finding(
            "warning", "scale_bar",
            f"{fig['n_scale_bar']} burnt-in scale bar(s) (uniform strips longer than 20 % of the image side) "
            "in the measured region",
            "give --roi y0,x0,y1,x1 (or [roi] rect in kat.toml) to leave the bar out"))
    return out


def check_segmentation(res, pipeline=None, *, filtered: np.ndarray | None = None,
                       noise_sd: float | None = None, background: tuple | None = None,
                       foreground: tuple | None = None) -> list[Finding]:
    """The image findings of ``res`` (:func:`image_figures` then :func:`image_findings`).

    The figures are stored in ``res.info["checks"]`` so that reports can show them.
    ``filtered``, ``noise_sd``, ``background`` and ``foreground``: as in :func:`image_figures`.
    """
    fig = image_figures(res, pipeline, filtered=filtered, noise_sd=noise_sd, background=background,
                        foreground=foreground)
    if isinstance(res.info, dict):
        res.info["checks"] = fig
    return image_findings(fig)
