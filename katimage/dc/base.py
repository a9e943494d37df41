"""The estimator plugin base class (kind ``"estimator"``) and its result.

An estimator turns a :class:`~katimage.dc.sample.DcData` into a critical diameter with
a confidence interval. Subclasses implement :meth:`Estimator.point`; the default
:meth:`Estimator.estimate` adds a bootstrap percentile interval (before and after sets
resampled separately; matched pairs resampled as pairs). Estimators with a likelihood
interval override :meth:`Estimator.estimate`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from katimage.dc.sample import DcData
from katimage.registry import Plugin, param

__all__ = ["Estimator", "Estimate", "NoCut"]


class NoCut(Exception):
    """Raised by :meth:`Estimator.point` when the data show no cut (a verdict, not a bug).

    Parameters
    ----------
    status : str
        ``"no_truncation"`` or ``"all_detached"``.
    reason : str
    """

    def __init__(self, status: str, reason: str) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason


@dataclass
class Estimate:
    """What an estimator returns.

    Attributes
    ----------
    d_c_um : float or None
        Critical diameter [um] (None with a verdict status).
    interval_um : (lo, hi) or None
        Confidence interval of d_c_um [um]; a side is None when unbounded by the data.
    status : str
        ``"ok"`` or a verdict (``"no_truncation"``, ``"all_detached"``).
    reason : str
    spread_log : float or None
        Log-sd ``s`` of the critical diameter across particles (survival fits), i.e.
        the log-sd of Gamma by Eq. 12.
    spread_interval_log : (lo, hi) or None
    curve : object or None
        A callable r(d_um) (for plots), when the estimator has one.
    diagnostics : dict
    warnings : list of str
    """

    d_c_um: float | None
    interval_um: tuple | None = None
    status: str = "ok"
    reason: str = ""
    spread_log: float | None = None
    spread_interval_log: tuple | None = None
    curve: Any = None
    diagnostics: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


@dataclass(frozen=True)
class Estimator(Plugin):
    """Base of the d_C estimators (plugins of kind ``"estimator"``)."""

    kind = "estimator"
    name = ""

    n_boot: int = param(200, min=0, max=100000, help="Bootstrap replicates for the interval (0: no interval).")

    def point(self, data: DcData) -> tuple[float, dict]:
        """Point estimate of d_C [um] and diagnostics; raise :class:`NoCut` for a verdict."""
        raise NotImplementedError

    def estimate(self, data: DcData, *, confidence: float = 0.9, rng: np.random.Generator | None = None) -> Estimate:
        """Point estimate with a bootstrap percentile interval.

        Parameters
        ----------
        data : DcData
        confidence : float
            Coverage of the interval, in (0, 1).
        rng : numpy.random.Generator, optional
            Source of the bootstrap resampling (seeded by the caller for reproducibility).
        """
        try:
            d_c, diag = self.point(data)
        except NoCut as cut:
            return Estimate(None, status=cut.status, reason=cut.reason)
        est = Estimate(d_c, diagnostics=dict(diag))
        est.interval_um, n_failed = bootstrap_interval(self.point, data, self.n_boot, confidence, rng)
        if n_failed:
            est.diagnostics["bootstrap_failed"] = n_failed
            if n_failed > 0.1 * self.n_boot:
                est.warnings.append(f"{n_failed} of {self.n_boot} bootstrap replicates found no cut: the interval is unreliable")
        return est


def bootstrap_interval(point, data: DcData, n_boot: int, confidence: float, rng) -> tuple[tuple | None, int]:
    """Percentile interval of ``point(replicate)[0]`` over ``n_boot`` bootstrap replicates."""
    if n_boot <= 0:
        return None, 0
    rng = np.random.default_rng() if rng is None else rng
    vals, failed = [], 0
    for _ in range(n_boot):
        try:
            vals.append(point(data.resample(rng))[0])
        except NoCut:
            failed += 1
    if len(vals) < 2:
        return None, failed
    a = (1.0 - confidence) / 2.0
    lo, hi = np.quantile(vals, [a, 1.0 - a])
    return (float(lo), float(hi)), failed
