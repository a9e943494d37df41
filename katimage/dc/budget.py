"""The uncertainty budget of one impact's Gamma (Eq. 12), attached to its DcResult.

:func:`attach_budget` turns the estimator's d_C interval into a standard uncertainty
(``(hi - lo) / (2 z)``, the statistics entering as they did), adds the pixel size, the
residual sizing bias at the particles' px/d, the velocity and the materials
(:func:`katimage.physics.uncertainty.eq12_budget`), and replaces
``gamma_interval_J_m2`` by the expanded interval, keeping the d_C-only one as
``gamma_interval_stat_J_m2``.
"""

from __future__ import annotations

import numpy as np

from katimage.dc.result import DcResult

__all__ = ["attach_budget", "budget_rows", "px_per_d_near"]


def px_per_d_near(d_um, px_um, d_c_um: float, *, rel_window: float = 0.2) -> float | None:
    """Pixels per diameter of the particles within ``rel_window`` of d_C.

    Parameters
    ----------
    d_um, px_um : (n,) array_like
        Diameters [um] and pixel sizes [um/px] of the particles (``katimage measure``
        columns).
    d_c_um : float
    rel_window : float
        Particles with ``|d / d_C - 1| <= rel_window`` count; when none do, the 10 nearest.

    Returns
    -------
    float or None
        ``d_C / median(px_um)`` of those particles; None without pixel sizes.
    """
    if px_um is None or d_um is None:
        return None
    d = np.asarray(d_um, dtype=np.float64)
    px = np.asarray(px_um, dtype=np.float64)
    ok = np.isfinite(d) & np.isfinite(px) & (px > 0)
    d, px = d[ok], px[ok]
    if not len(d):
        return None
    near = np.abs(d / d_c_um - 1.0) <= rel_window
    if not near.any():
        near = np.argsort(np.abs(d - d_c_um))[:10]
    return float(d_c_um / np.median(px[near]))


def attach_budget(
    res: DcResult,
    pair,
    *,
    u_px_rel: float | None = None,
    px_per_d: float | None = None,
    u_sizing_rel: float | None = None,
    n_mc: int = 20_000,
    seed: int = 0,
    calibration_key: str = "kat",
) -> DcResult:
    """Add the Eq. 12 budget to ``res`` (in place; also returned).

    Nothing is added when ``res`` has no Gamma or its d_C interval is open on a side (the
    statistics are then not a standard uncertainty); a note in ``res.uncertainty`` says so.

    Parameters
    ----------
    res : DcResult
    pair : ContactPair
        Materials, with their declared uncertainties.
    u_px_rel : float, optional
        Relative standard uncertainty of the pixel size.
    px_per_d : float, optional
        Pixels per diameter near d_C (:func:`px_per_d_near`), for the sizing bias.
    u_sizing_rel : float, optional
        Override of the sizing-bias uncertainty.
    n_mc : int
        Monte Carlo draws of the check.
    seed : int
    calibration_key : str
        Budgets that share a calibration share this key (for :mod:`katimage.dc.combine`).
    """
    from scipy.special import ndtri

    from katimage.physics.uncertainty import eq12_budget

    if not res.ok or res.gamma_J_m2 is None:
        return res
    iv = res.d_c_interval_um
    if not iv or iv[0] is None or iv[1] is None:
        res.uncertainty = {"notes": ["no budget: the d_C interval is open on a side, so its statistics are not "
                                     "a standard uncertainty"]}
        return res
    z = float(ndtri(0.5 + res.confidence / 2.0))
    u_dc = (iv[1] - iv[0]) / (2.0 * z)
    b = eq12_budget(pair, d_c_um=res.d_c_um, u_d_c_um=u_dc, v_m_s=res.v_m_s, u_v_m_s=res.sigma_v_m_s,
                    u_px_rel=u_px_rel, px_per_d=px_per_d, u_sizing_rel=u_sizing_rel, label=res.label,
                    calibration_key=calibration_key, confidence=res.confidence, n_mc=n_mc, seed=seed)
    d = b.to_dict()
    res.gamma_interval_stat_J_m2 = res.gamma_interval_J_m2
    res.gamma_interval_J_m2 = tuple(b.interval_J_m2)
    res.budget = d.pop("budget")
    d["px_per_d"] = px_per_d
    res.uncertainty = d
    return res


def budget_rows(res: DcResult) -> list[dict]:
    """The budget of a DcResult as table rows (for napari and other viewers); [] without a budget.

    See :func:`katimage.physics.uncertainty.budget_table` for the keys; the last row is the
    combined uncertainty with the expanded interval and the dominant term.
    """
    from katimage.physics.uncertainty import budget_table

    if not res.budget or not res.uncertainty:
        return []
    return budget_table({**res.uncertainty, "budget": res.budget})
