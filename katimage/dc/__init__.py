"""The truncation detector: d_C from PSDs before and after, verdicts, Gamma by Eq. 12.

Public API
----------
- :func:`detect` (one impact) and :func:`detect_impacts` (several): particle tables in,
  :class:`DcResult` out (status, d_C and Gamma with intervals, the Gamma distribution
  for ``survival_fit``, diagnostics, warnings).
- :class:`Sample`, :class:`DcData`, :func:`sample_from_table`, :func:`match_fields`:
  the inputs as estimators see them (densities per mm2, optional one-to-one matching).
- :class:`Estimator` (plugin kind ``"estimator"``), :class:`Estimate`, :class:`NoCut`:
  for writing estimators; built-ins in :mod:`katimage.plugins.estimators`.
- :func:`plot_dc`: retention curve and Q0/Q3 curves with d_C marked.
"""

from katimage.dc.base import Estimate, Estimator, NoCut
from katimage.dc.detect import detect, detect_impacts, make_data, resolve_estimator
from katimage.dc.model import RetentionCurve
from katimage.dc.result import STATUSES, DcResult, gamma_distribution
from katimage.dc.sample import DcData, Sample, area_from_table_mm2, match_fields, sample_from_table

__all__ = [
    "STATUSES",
    "DcData",
    "DcResult",
    "Estimate",
    "Estimator",
    "NoCut",
    "RetentionCurve",
    "Sample",
    "area_from_table_mm2",
    "detect",
    "detect_impacts",
    "gamma_distribution",
    "make_data",
    "match_fields",
    "plot_dc",
    "resolve_estimator",
    "sample_from_table",
]


def __getattr__(name):  # matplotlib only when a plot is asked for
    if name == "plot_dc":
        from katimage.dc.plot import plot_dc

        return plot_dc
    raise AttributeError(name)
