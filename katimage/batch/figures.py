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

__all__ = ["new_figure", "save_figure", "plot_gamma_vs_velocity", "plot_gamma_routes"]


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


def plot_gamma_routes(impacts: Sequence[dict[str, Any]], ricm: dict[str, Any] | None, combined: dict[str, Any] | None,
                      path: str | os.PathLike, *, truth_J_m2: float | None = None) -> bool:
    """Gamma with its intervals per impact velocity (KAT) and per route (RICM), and the combined value.

    Parameters
    ----------
    impacts : sequence of dict
        Report rows of one estimator (``velocity_m_s``, ``gamma_J_m2``,
        ``gamma_interval_J_m2`` (expanded), ``gamma_interval_stat_J_m2``).
    ricm : dict or None
        The RICM summary (``gamma_mean_J_m2``, ``gamma_expanded_interval_J_m2`` or
        ``gamma_interval_J_m2``): a band across the plot.
    combined : dict or None
        :meth:`katimage.dc.combine.Combined.to_dict`: a dashed line and its interval.
    path : path-like
    truth_J_m2 : float, optional
        A synthetic scene's true Gamma.

    Returns
    -------
    bool
        False (nothing written) without any impact with a Gamma.
    """
    rows = sorted((r for r in impacts if r.get("gamma_J_m2") is not None), key=lambda r: r["velocity_m_s"])
    if not rows:
        return False
    fig = new_figure()
    ax = fig.add_subplot(1, 1, 1)
    for r in rows:
        v, g = r["velocity_m_s"], r["gamma_J_m2"]
        lo, hi = r.get("gamma_interval_J_m2") or (g, g)
        ax.errorbar([v], [g], yerr=[[g - lo], [hi - g]], xerr=[r.get("sigma_velocity_m_s") or 0.0], fmt="o", color="C0",
                    capsize=4, label="KAT (Eq. 12), expanded interval" if r is rows[0] else None)
        st = r.get("gamma_interval_stat_J_m2")
        if st and st[0] is not None and st[1] is not None:
            ax.plot([v, v], st, color="C1", lw=5, alpha=0.7, solid_capstyle="butt",
                    label="d_C statistics only" if r is rows[0] else None)
        ax.annotate(str(r.get("name", "")), (v, g), textcoords="offset points", xytext=(6, 4), fontsize=8)
    vmin, vmax = rows[0]["velocity_m_s"], rows[-1]["velocity_m_s"]
    pad = max(0.15 * (vmax - vmin), 0.2)
    x = [vmin - pad, vmax + pad]
    if combined:
        ax.plot(x, [combined["gamma_J_m2"]] * 2, "--", color="C0", lw=1,
                label=f"combined KAT {combined['gamma_J_m2']:.4g} J/m$^2$ ({combined['status']})")
        ax.fill_between(x, [combined["interval_J_m2"][0]] * 2, [combined["interval_J_m2"][1]] * 2, color="C0", alpha=0.08)
    if ricm and ricm.get("gamma_mean_J_m2") is not None:
        iv = ricm.get("gamma_expanded_interval_J_m2") or ricm.get("gamma_interval_J_m2")
        ax.plot(x, [ricm["gamma_mean_J_m2"]] * 2, "-.", color="C2", lw=1,
                label=f"RICM (Eq. 14) {ricm['gamma_mean_J_m2']:.4g} J/m$^2$")
        if iv:
            ax.fill_between(x, [iv[0]] * 2, [iv[1]] * 2, color="C2", alpha=0.12)
    if truth_J_m2 is not None:
        ax.axhline(truth_J_m2, ls=":", color="0.3", label=f"synthetic truth {truth_J_m2:.4g} J/m$^2$")
    ax.set_xlim(*x)
    ax.set_xlabel("impact velocity $v_i$ [m/s]")
    ax.set_ylabel(r"$\Gamma$ [J/m$^2$]")
    ax.set_title("Adhesive energy per impact and per route (90 % intervals)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path)
    return True
