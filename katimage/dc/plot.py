"""Figures of a d_C detection: Q0/Q3 before and after, and the retention curve, d_C marked.

matplotlib's object API only (``matplotlib.figure.Figure`` with the Agg canvas): no
pyplot, no global state, safe in threads and in the batch.
"""

from __future__ import annotations

import os

import numpy as np

from katimage.dc.classes import class_edges_um, retention_classes
from katimage.dc.result import DcResult
from katimage.dc.sample import DcData
from katimage.table import Table

__all__ = ["plot_dc", "draw_psd", "draw_retention", "dc_figure"]


def _data(before, after) -> DcData:
    if isinstance(before, DcData):
        return before
    from katimage.dc.detect import make_data

    if isinstance(before, Table) or isinstance(after, Table):
        # areas only matter for the retention panel; tables carry them (or raise clearly)
        return make_data(before, after)
    return DcData(before, after)


def _mark(ax, result: DcResult) -> None:
    if not result.ok:
        return
    ax.axvline(result.d_c_um, color="k", ls="--", lw=1, label=f"d_C = {result.d_c_um:.3g} um")
    iv = result.d_c_interval_um
    if iv and iv[0] is not None and iv[1] is not None:
        ax.axvspan(iv[0], iv[1], color="0.8", alpha=0.5, lw=0, label=f"{100 * result.confidence:.0f} % interval")


def draw_psd(ax, data: DcData, result: DcResult | None = None) -> None:
    """Cumulative Q0 (number) and Q3 (volume) of the particles before and after (ISO 9276-1)."""
    from katimage.psd import class_table, geometric_edges

    d_a, w_a = data.after_sizes()
    all_d = np.concatenate([data.before.d_um, d_a])
    if all_d.size == 0:
        ax.text(0.5, 0.5, "no particles", ha="center", transform=ax.transAxes)
        return
    edges = geometric_edges(all_d, n_per_decade=40)
    for d, w, name, color in ((data.before.d_um, data.before.weight, "before", "C0"), (d_a, w_a, "after", "C3")):
        if len(d) == 0:
            continue
        ct = class_table(d, w, edges)
        x = np.concatenate([[edges[0]], ct["x_hi_um"]])
        ax.plot(x, np.concatenate([[0.0], ct["Q3"]]), color=color, label=f"Q3 {name}")
        ax.plot(x, np.concatenate([[0.0], ct["Q0"]]), color=color, ls=":", label=f"Q0 {name}")
    if result is not None:
        _mark(ax, result)
    ax.set_xscale("log")
    ax.set_xlabel("d [um]")
    ax.set_ylabel("cumulative fraction")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7, loc="lower right")


def draw_retention(ax, data: DcData, result: DcResult | None = None) -> None:
    """Retention per size class r = density after / density before, fitted curve, d_C."""
    if data.before.n < 2:
        ax.text(0.5, 0.5, "too few particles", ha="center", transform=ax.transAxes)
        return
    rc = retention_classes(data, class_edges_um(data.before.d_um, fd_fraction=0.5))
    ok = rc.n_before > 0
    c, r = rc.centers_um[ok], rc.retention[ok]
    # Poisson errors of the after count (and the before count, when not matched)
    rel = np.sqrt(1.0 / np.maximum(rc.n_after[ok], 1) + (0 if data.matched else 1.0 / rc.n_before[ok]))
    ax.errorbar(c, r, yerr=r * rel, fmt="o", ms=3, color="C0", label="r per class")
    if result is not None and result.curve is not None:
        x = np.geomspace(rc.edges_um[0], rc.edges_um[-1], 300)
        ax.plot(x, result.curve(x), color="C3", label="fitted r(d)")
    if result is not None:
        _mark(ax, result)
    ax.set_xscale("log")
    ax.set_xlabel("d [um]")
    ax.set_ylabel("retention (after / before per mm2)")
    ax.set_ylim(bottom=0)
    title = "retention" if result is None else f"{result.estimator}: {result.status}"
    if result is not None and result.ok and result.gamma_J_m2 is not None:
        title += f", Gamma = {result.gamma_J_m2:.3g} J/m2"
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right")


def dc_figure(result: DcResult | None, before, after=None):
    """A two-panel ``matplotlib.figure.Figure`` (PSD left, retention right).

    Parameters
    ----------
    result : DcResult or None
    before, after : Table, Sample, or a DcData as ``before`` with ``after`` None
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    data = _data(before, after)
    fig = Figure(figsize=(10, 4), layout="constrained")
    FigureCanvasAgg(fig)
    ax1, ax2 = fig.subplots(1, 2)
    draw_psd(ax1, data, result)
    draw_retention(ax2, data, result)
    if result is not None and result.label:
        fig.suptitle(result.label, fontsize=10)
    return fig


def plot_dc(result: DcResult | None, before, after, path: str | os.PathLike, *, dpi: int = 120) -> str:
    """Write the d_C figure (Q0/Q3 before and after, retention, d_C marked) to ``path``.

    Parameters
    ----------
    result : DcResult or None
        Marks d_C and its interval, and draws the fitted curve when there is one.
    before, after : Table, Sample, or a DcData as ``before`` with ``after`` None
    path : path-like
        Output image (format from the extension), written atomically.
    dpi : int

    Returns
    -------
    str
        The path written.
    """
    from katimage.imageio import atomic_path

    fig = dc_figure(result, before, after)
    fmt = os.path.splitext(str(path))[1].lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format=fmt)
    return str(path)
