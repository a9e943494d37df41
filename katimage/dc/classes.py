"""Size classes and the retention ratio per class, r_k = density after / density before."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from katimage.dc.sample import DcData

__all__ = ["RetentionClasses", "class_edges_um", "retention_classes"]


def class_edges_um(d_um: np.ndarray, width_log: float | None = None, *, fd_fraction: float = 1.0) -> np.ndarray:
    """Log-spaced class edges covering ``d_um`` [um].

    Parameters
    ----------
    d_um : (n,) ndarray
    width_log : float, optional
        Class width in ln d. Default: ``fd_fraction`` times the Freedman-Diaconis width
        of ln d, at least 0.02.
    fd_fraction : float
        Scale of the default width.

    Returns
    -------
    (k + 1,) ndarray
    """
    x = np.log(np.asarray(d_um, dtype=np.float64))
    lo, hi = float(x.min()), float(x.max())
    if width_log is None:
        q75, q25 = np.quantile(x, [0.75, 0.25])
        width_log = max(fd_fraction * 2.0 * (q75 - q25) / max(len(x), 1) ** (1 / 3), 0.02)
    n = max(int(math.ceil((hi - lo) / width_log - 1e-9)), 1)
    pad = 1e-9 * max(abs(lo), abs(hi), 1.0)
    return np.exp(np.linspace(lo - pad, lo + n * width_log + pad, n + 1))


@dataclass(frozen=True)
class RetentionClasses:
    """Per size class: edges, weighted counts before/after and densities.

    Attributes
    ----------
    edges_um : (k + 1,) ndarray
    n_before, n_after : (k,) ndarray
        Weighted counts (after: kept particles when matched).
    density_before, density_after : (k,) ndarray
        Per mm2 (matched: both relative to the before area).
    log_d_mean : (k,) ndarray, optional
        Weighted mean ln(d / 1 um) of the before particles in each class (NaN where
        empty): where the class's retention belongs on the size axis. Inside a class
        the particles are not spread evenly (a PSD falling with size puts more of them
        in its lower part), so the class centre would misplace r_k.
    """

    edges_um: np.ndarray
    n_before: np.ndarray
    n_after: np.ndarray
    density_before: np.ndarray
    density_after: np.ndarray
    log_d_mean: np.ndarray | None = None

    @property
    def centers_um(self) -> np.ndarray:
        return np.sqrt(self.edges_um[:-1] * self.edges_um[1:])

    @property
    def retention(self) -> np.ndarray:
        """r_k (NaN where the class is empty before)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.n_before > 0, self.density_after / np.where(self.density_before > 0, self.density_before, 1), np.nan)


def retention_classes(data: DcData, edges_um: np.ndarray) -> RetentionClasses:
    """Weighted counts and densities of before and after particles in each class."""
    b = data.before
    nb = np.histogram(b.d_um, edges_um, weights=b.weight)[0]
    sx = np.histogram(b.d_um, edges_um, weights=b.weight * np.log(b.d_um))[0]
    d_a, w_a = data.after_sizes()
    na = np.histogram(d_a, edges_um, weights=w_a)[0]
    area_after = b.area_mm2 if data.matched else data.after.area_mm2
    with np.errstate(invalid="ignore", divide="ignore"):
        log_d_mean = np.where(nb > 0, sx / np.where(nb > 0, nb, 1.0), np.nan)
    return RetentionClasses(edges_um, nb, na, nb / b.area_mm2, na / area_after, log_d_mean)
