"""QA overlay of one segmented field: particle contours coloured by flag (napari and the batch).

Flags: accepted (green), unresolved (fewer than ``min_px_per_d`` px per diameter,
orange) and edge-touching (magenta). Big images are downsampled (block mean for the
grey image, nearest sampling for the labels) so the PNG stays light; the title says so.
"""

from __future__ import annotations

import os

import numpy as np

__all__ = ["FLAG_COLOURS", "flag_of", "render_overlay"]

#: flag -> RGB in [0, 1]
FLAG_COLOURS = {
    "accepted": (0.10, 0.85, 0.20),
    "unresolved": (1.00, 0.60, 0.00),
    "edge": (0.95, 0.10, 0.85),
}


def flag_of(edge: np.ndarray, resolved: np.ndarray) -> np.ndarray:
    """Per-particle flag: "edge" wins over "unresolved", else "accepted".

    Parameters
    ----------
    edge, resolved : (P,) bool ndarray

    Returns
    -------
    (P,) ndarray of str
    """
    edge = np.asarray(edge, dtype=bool)
    resolved = np.asarray(resolved, dtype=bool)
    return np.where(edge, "edge", np.where(resolved, "accepted", "unresolved"))


def _grey01(image: np.ndarray, factor: int) -> np.ndarray:
    img = np.asarray(image, dtype=np.float64)
    if factor > 1:
        h, w = (img.shape[0] // factor) * factor, (img.shape[1] // factor) * factor
        img = img[:h, :w].reshape(h // factor, factor, w // factor, factor).mean(axis=(1, 3))
    finite = np.isfinite(img)
    if not finite.any():
        return np.zeros(img.shape)
    lo, hi = np.percentile(img[finite], [0.5, 99.5])
    if hi <= lo:
        return np.zeros(img.shape)
    return np.clip((np.where(finite, img, lo) - lo) / (hi - lo), 0.0, 1.0)


def render_overlay(
    path: str | os.PathLike,
    image: np.ndarray,
    labels: np.ndarray,
    label_ids: np.ndarray,
    flags: np.ndarray,
    *,
    title: str = "",
    max_px: int = 1024,
) -> None:
    """Write the QA overlay PNG of one field (atomically).

    Parameters
    ----------
    path : path-like
        Output PNG.
    image : (M, N) ndarray
        The grey micrograph.
    labels : (M, N) int ndarray
        Label image of the segmentation (0 = background).
    label_ids : (P,) int ndarray
        Label id of each particle-table row.
    flags : (P,) ndarray of str
        :func:`flag_of` of each row.
    title : str, optional
    max_px : int, optional
        Longest side of the drawn image [px]; larger images are downsampled.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch
    from scipy import ndimage
    from skimage.segmentation import find_boundaries

    from katimage.imageio import atomic_path

    labels = np.asarray(labels)
    factor = max(1, int(np.ceil(max(labels.shape) / max_px)))
    grey = _grey01(image, factor)
    lab = labels[: grey.shape[0] * factor : factor, : grey.shape[1] * factor : factor]
    rgb = np.repeat(grey[..., None], 3, axis=2)
    # 2-px contours: the particle's own outer pixel row and the background row outside it
    grown = np.where(lab == 0, ndimage.grey_dilation(lab, size=3), lab)
    bounds = find_boundaries(lab, mode="inner") | find_boundaries(grown, mode="inner")
    lab = np.where(bounds, np.maximum(lab, grown), lab)
    label_ids = np.asarray(label_ids, dtype=np.int64)
    flags = np.asarray(flags)
    counts = {}
    top = int(max(lab.max(initial=0), label_ids.max(initial=0))) + 1
    for flag, colour in FLAG_COLOURS.items():
        ids = label_ids[flags == flag]
        counts[flag] = len(ids)
        member = np.zeros(top, dtype=bool)
        member[ids[(ids > 0) & (ids < top)]] = True
        rgb[bounds & member[lab]] = colour
    h, w = grey.shape
    dpi = 100
    fig = Figure(figsize=(max(w, 400) / dpi, max(h, 300) / dpi + 0.6), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, max(h, 300) / (max(h, 300) + 0.6 * dpi)))
    ax.imshow(rgb, interpolation="nearest")
    ax.set_axis_off()
    note = f" (downsampled 1:{factor})" if factor > 1 else ""
    sup = fig.suptitle(f"{title}{note}", fontsize=9, y=0.995, va="top")
    width = sup.get_window_extent(fig.canvas.get_renderer()).width
    if width > 0.98 * fig.bbox.width:  # a long title is set smaller to fit the figure (down to 5 pt)
        sup.set_fontsize(max(5.0, 9.0 * 0.98 * fig.bbox.width / width))
    handles = [Patch(color=FLAG_COLOURS[f], label=f"{f} ({counts[f]})") for f in FLAG_COLOURS]
    fig.legend(handles=handles, loc="upper center", ncol=3, fontsize=8, frameon=False, bbox_to_anchor=(0.5, 0.965))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
