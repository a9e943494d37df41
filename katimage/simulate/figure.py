"""Fig. 14 of the paper: residual velocity against diameter, with d_C marked.

Built on :class:`matplotlib.figure.Figure` with the Agg canvas (no pyplot state, no GUI).
"""

from __future__ import annotations

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from katimage.imageio import atomic_path

__all__ = ["residual_velocity_figure", "save_figure"]


def residual_velocity_figure(result) -> Figure:
    """Residual velocity of each simulated particle vs its diameter (the paper's Fig. 14).

    Parameters
    ----------
    result : ImpactResult
        From :meth:`katimage.simulate.ImpactModel.run`.

    Returns
    -------
    matplotlib.figure.Figure
        Detached particles (filled) and captured ones (open, at 0); vertical lines at the
        simulated d_C (solid) and at Eq. 12 (dashed); the impact velocity (dotted) is the
        asymptote of the residual velocity.
    """
    t, s = result.table, result.settings
    fig = Figure(figsize=(6.4, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    det = t["detached"]
    ax.plot(t["d_um"][det], t["v_res_m_s"][det], "o", ms=4, color="tab:red", label="detached")
    ax.plot(t["d_um"][~det], t["v_res_m_s"][~det], "o", ms=4, mfc="none", color="tab:blue", label="captured")
    ax.axvline(result.d_c_um, color="k", lw=1.2, label=f"simulated d_C = {result.d_c_um:.2f} um")
    ax.axvline(result.d_c_eq12_um, color="0.4", ls="--", lw=1.0, label=f"Eq. 12 d_C = {result.d_c_eq12_um:.2f} um")
    ax.axhline(s["v_m_s"], color="0.6", ls=":", lw=1.0, label=f"impact velocity {s['v_m_s']:g} m/s")
    ax.set_xlabel("particle diameter d [um]")
    ax.set_ylabel("residual velocity [m/s]")
    ax.set_title(
        f"{s['particle']} on {s['substrate']}, Gamma = {s['gamma_J_m2']:g} J/m2, "
        f"break at {s['break_at']}, e = {s['restitution']:g}",
        fontsize=9,
    )
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return fig


def save_figure(fig: Figure, path) -> None:
    """Write ``fig`` atomically (format from the suffix, e.g. ``.png``, ``.pdf``, ``.svg``)."""
    from pathlib import Path

    fmt = Path(path).suffix.lstrip(".").lower() or "png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=fmt, dpi=150)
