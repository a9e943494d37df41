"""Summary figures of the batch that no single-step module draws.

The PSD (Q3/Q0 with d_C marked) and retention figures come from :mod:`katimage.dc`'s
plot helpers; the per-image QA overlays from :mod:`katimage.overlay`. This module
adds Gamma against impact velocity (the paper's Fig. 11 trend) for several impacts.
All figures use :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot state)
and are written atomically.
"""

from __future__ import annotations

import os
from typing import Any, Sequence

__all__ = ["new_figure", "save_figure", "plot_gamma_vs_velocity"]


def new_figure(width_in: float = 6.4, height_in: float = 4.2):
    """A Figure bound to an Agg canvas (no pyplot global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=110)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path: str | os.PathLike) -> None:
    """Write a Figure as PNG, atomically."""
    from katimage.imageio import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")


def plot_gamma_vs_velocity(impacts: Sequence[dict[str, Any]], path: str | os.PathLike, *, truth_J_m2: float | None = None) -> bool:
    """Gamma (Eq. 12) with its interval against the impact velocity, one series per estimator.

    Parameters
    ----------
    impacts : sequence of dict
        Report rows (``name, velocity_m_s, sigma_velocity_m_s, estimator, gamma_J_m2,
        gamma_interval_J_m2``); rows without a Gamma are left out.
    path : path-like
        Output PNG.
    truth_J_m2 : float, optional
        A synthetic scene's true Gamma, drawn as a dashed line.

    Returns
    -------
    bool
        False (nothing written) when fewer than two impacts have a Gamma.
    """
    import numpy as np

    rows = [r for r in impacts if r.get("gamma_J_m2") is not None]
    if len({r["name"] for r in rows}) < 2:
        return False
    fig = new_figure()
    ax = fig.add_subplot(1, 1, 1)
    estimators = list(dict.fromkeys(r["estimator"] for r in rows))
    offsets = np.linspace(-0.01, 0.01, len(estimators)) if len(estimators) > 1 else [0.0]
    for est, off in zip(estimators, offsets):
        rs = sorted((r for r in rows if r["estimator"] == est), key=lambda r: r["velocity_m_s"])
        v = np.array([r["velocity_m_s"] for r in rs])
        g = np.array([r["gamma_J_m2"] for r in rs])
        lo = np.array([(r.get("gamma_interval_J_m2") or [gi, gi])[0] for r, gi in zip(rs, g)])
        hi = np.array([(r.get("gamma_interval_J_m2") or [gi, gi])[1] for r, gi in zip(rs, g)])
        xerr = np.array([r.get("sigma_velocity_m_s") or 0.0 for r in rs])
        ax.errorbar(v * (1 + off), g, yerr=[g - lo, hi - g], xerr=xerr, marker="o", capsize=3, label=est)
        for r, vi, gi in zip(rs, v, g) if est == estimators[0] else ():
            ax.annotate(r["name"], (vi, gi), textcoords="offset points", xytext=(5, 5), fontsize=8)
    if truth_J_m2 is not None:
        ax.axhline(truth_J_m2, ls="--", color="0.4", label=f"synthetic truth {truth_J_m2:.4g} J/m$^2$")
    ax.set_xlabel("impact velocity $v_i$ [m/s]")
    ax.set_ylabel(r"$\Gamma$ (Eq. 12) [J/m$^2$]")
    ax.set_title("Adhesive energy against impact velocity")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)
    return True
