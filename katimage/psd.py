"""Particle size distributions in the vocabulary of ISO 9276-1/-2.

Notation (ISO 9276-1): ``Q_r(x)`` is the cumulative distribution of quantity type r
(r = 0 number, r = 3 volume), ``q_r(x)`` its density, ``x_{p,r}`` the p-quantile
(x10,0, x50,3 ...). Moment-ratio diameters (ISO 9276-2):
``D[3,2] = sum w x^3 / sum w x^2`` (Sauter), ``D[4,3] = sum w x^4 / sum w x^3``.

Which particles count (the trust rules of :mod:`katimage.segment`):

- unresolved particles (``resolved == False``, fewer than ``min_px_per_d`` px per
  diameter) are excluded unless ``include_unresolved=True``;
- edge-touching particles are excluded and every other particle is weighted with its
  Miles-Lantuejoul weight ``ml_weight`` (``weighting="ml"``), which makes the
  distribution and the number density unbiased; ``weighting="none"`` gives plain edge
  exclusion (biased towards small particles, kept for comparison).

A particle of number weight ``w`` carries volume weight ``w x^3``. Quantiles use the
weighted empirical distribution with mid-point plotting positions
``Q_k = (C_k - w_k / 2) / C_n`` and linear interpolation in between. Number density per
mm^2 = sum of ML weights / imaged area (the Miles-Lantuejoul estimator of particles per
area). Fields are pooled by stacking their tables (the area is the sum of field areas);
bootstrap confidence intervals resample whole fields when there are at least 2, else
particles.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from katimage.errors import InputError
from katimage.table import Table

__all__ = [
    "PSD",
    "psd",
    "size_limit",
    "select",
    "weighted_quantile",
    "moment_ratio",
    "class_table",
    "bootstrap_ci",
    "geometric_edges",
]

_STATS = ("x10_0", "x50_0", "x90_0", "x10_3", "x50_3", "x90_3", "D32", "D43")


def weighted_quantile(x, w, p) -> np.ndarray:
    """p-quantiles of x under weights w (mid-point plotting positions, linear interpolation).

    Parameters
    ----------
    x, w : (n,) array-like
        Values and non-negative weights (sum > 0).
    p : float or array-like
        Probabilities in [0, 1].

    Examples
    --------
    >>> float(weighted_quantile([1.0, 2.0, 3.0], [1, 1, 1], 0.5))
    2.0
    """
    x, w = np.asarray(x, float), np.asarray(w, float)
    keep = w > 0
    x, w = x[keep], w[keep]
    if x.size == 0:
        raise InputError("no particles with positive weight: cannot compute a quantile")
    order = np.argsort(x, kind="stable")
    x, w = x[order], w[order]
    c = np.cumsum(w)
    pos = (c - 0.5 * w) / c[-1]
    return np.interp(p, pos, x)


def moment_ratio(x, w, p: int, q: int) -> float:
    """``D[p,q] = (sum w x^p / sum w x^q)^(1 / (p - q))`` (number weights w)."""
    x, w = np.asarray(x, float), np.asarray(w, float)
    return float((np.sum(w * x**p) / np.sum(w * x**q)) ** (1.0 / (p - q)))


def select(table: Table, *, include_unresolved: bool = False, include_edge: bool = False, weighting: str = "ml"):
    """Diameters [um], number weights and exclusion counts of the particles a PSD uses.

    Returns
    -------
    d_um : (n,) ndarray
    w : (n,) ndarray
    counts : dict
        ``n_total, n_edge, n_unresolved, n_used`` (a particle both edge and unresolved
        counts in both).
    """
    if weighting not in ("ml", "none"):
        raise InputError(f"weighting = {weighting!r}; use 'ml' (Miles-Lantuejoul) or 'none' (plain edge exclusion)")
    edge = np.asarray(table["edge"], bool)
    resolved = np.asarray(table["resolved"], bool)
    use = _use_mask(table, include_unresolved=include_unresolved, include_edge=include_edge)
    d = np.asarray(table["d_um"], float)[use]
    if weighting == "ml" and not include_edge:
        w = np.asarray(table["ml_weight"], float)[use]
    else:
        w = np.ones(d.size)
    counts = dict(n_total=len(table), n_edge=int(edge.sum()), n_unresolved=int((~resolved).sum()), n_used=int(use.sum()))
    return d, w, counts


def _field_area_mm2(table: Table) -> float:
    """Sum of the imaged areas of the distinct fields of a particle table [mm^2]."""
    if len(table) == 0:
        return 0.0
    keys = {}
    for img, h, w, px in zip(table["image"], table["image_h_px"], table["image_w_px"], table["px_um"]):
        keys[str(img)] = float(h) * float(w) * float(px) ** 2 * 1e-6
    return float(sum(keys.values()))


def geometric_edges(d_um, n_per_decade: int = 10) -> np.ndarray:
    """Size-class limits [um]: a geometric series (ISO 9276-1 R10 style) covering d_um."""
    d = np.asarray(d_um, float)
    d = d[d > 0]
    if d.size == 0:
        return np.array([1.0, 10.0 ** (1.0 / n_per_decade)])
    lo = np.floor(np.log10(d.min()) * n_per_decade)
    hi = np.ceil(np.log10(d.max()) * n_per_decade + 1e-9)
    hi = max(hi, lo + 1)
    return 10.0 ** (np.arange(lo, hi + 1) / n_per_decade)


@dataclass
class PSD:
    """A number and volume size distribution with its summary statistics.

    Attributes
    ----------
    d_um, w : (n,) ndarray
        Diameters of the particles used and their number weights.
    counts : dict
        Exclusion counts (``n_total, n_edge, n_unresolved, n_used``).
    area_mm2 : float
        Imaged area of the pooled fields [mm^2].
    stats : dict
        ``x10_0, x50_0, x90_0, x10_3, x50_3, x90_3, D32, D43`` [um] and
        ``number_per_mm2``.
    ci : dict
        ``name -> (low, high)`` bootstrap confidence interval of each statistic (empty
        when not computed).
    limit : dict
        The lower size limit (issue 13 item 6): ``min_px_per_d`` (the resolution rule,
        None when not given), ``lower_limit_um`` (rule x pixel size; ``[min, max]``
        over the fields), ``n_below`` and ``share_below`` (non-edge particles under
        the rule, of all non-edge particles), ``excluded`` (whether they were left out).
    methods : dict
        ``d_method -> count`` of the particles used: which diameter their ``d_um`` is
        (``edge``, ``integral``, ``midlevel``, ``count``; the measure stage's notes); empty for a table
        without that column.
    """

    d_um: np.ndarray
    w: np.ndarray
    counts: dict
    area_mm2: float
    stats: dict
    ci: dict = field(default_factory=dict)
    weighting: str = "ml"
    limit: dict = field(default_factory=dict)
    methods: dict = field(default_factory=dict)

    def classes(self, edges_um=None) -> Table:
        """Per-class table (see :func:`class_table`)."""
        return class_table(self.d_um, self.w, edges_um, area_mm2=self.area_mm2)

    def to_csv(self, path: str | os.PathLike, edges_um=None) -> str:
        """Write the class table as CSV (atomic); returns the text."""
        return self.classes(edges_um).to_csv(path)

    def summary(self) -> str:
        """Human-readable lines (ISO 9276 names, um)."""
        c = self.counts
        lines = [
            f"particles: {c['n_total']} measured, {c['n_edge']} edge-touching, "
            f"{c['n_unresolved']} unresolved, {c['n_used']} used (weights: "
            f"{'Miles-Lantuejoul' if self.weighting == 'ml' else 'none'})",
        ]
        lim = self.limit
        if lim:
            rule = lim.get("min_px_per_d")
            lo = lim.get("lower_limit_um")
            where = (f"{rule:g} px per diameter = {lo[0]:.4g} um" + (f"-{lo[1]:.4g} um" if lo[1] > lo[0] else "")
                     if rule and lo else "min_px_per_d (rule not given)")
            share = lim.get("share_below")
            lines.append(f"lower size limit: {where}; {lim.get('n_below', 0)} particle(s) below it"
                         + (f" ({100 * share:.1f} %)" if share is not None else "")
                         + (", excluded" if lim.get("excluded") else ", included"))
        if self.methods:
            n = sum(self.methods.values())
            lines.append("diameters (d_um): " + ", ".join(
                f"{_METHOD_NAMES.get(k, k)} {v} ({100 * v / n:.0f} %)" for k, v in self.methods.items()))
        if not self.stats:
            if lim and lim.get("n_below") and lim.get("share_below") == 1.0 and lim.get("excluded"):
                return "\n".join(lines) + ("\nno distribution: every particle lies below the lower size limit; "
                                           "image at a higher magnification or lower min_px_per_d")
            return "\n".join(lines) + "\nno usable particles: no distribution"
        for name in _STATS + ("number_per_mm2",):
            v = self.stats[name]
            ci = self.ci.get(name)
            tail = f"  [{ci[0]:.4g}, {ci[1]:.4g}]" if ci else ""
            unit = " /mm2" if name == "number_per_mm2" else " um"
            lines.append(f"  {name:<15} {v:.4g}{unit}{tail}")
        return "\n".join(lines)

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {"counts": dict(self.counts), "area_mm2": self.area_mm2, "stats": dict(self.stats),
                "ci": {k: list(v) for k, v in self.ci.items()}, "weighting": self.weighting,
                "lower_limit": dict(self.limit), "d_method": dict(self.methods)}


def size_limit(table: Table, min_px_per_d: float | None = None, *, excluded: bool = True) -> dict:
    """The lower size limit of a particle table and the share of particles under it.

    Parameters
    ----------
    table : Table
        Particle table (``px_um``, ``resolved``, ``edge`` columns).
    min_px_per_d : float, optional
        The resolution rule of the measure stage; None: not stated (the share below still
        comes from the ``resolved`` column).
    excluded : bool
        Whether the PSD leaves the particles under the limit out.

    Returns
    -------
    dict
        See :attr:`PSD.limit`.
    """
    out: dict = {"min_px_per_d": float(min_px_per_d) if min_px_per_d else None, "lower_limit_um": None,
                 "n_below": 0, "share_below": None, "excluded": bool(excluded)}
    if not len(table) or "resolved" not in table:
        return out
    edge = np.asarray(table["edge"], bool) if "edge" in table else np.zeros(len(table), bool)
    below = ~np.asarray(table["resolved"], bool) & ~edge
    n = int(np.count_nonzero(~edge))
    out["n_below"] = int(np.count_nonzero(below))
    out["share_below"] = float(out["n_below"] / n) if n else None
    if min_px_per_d and "px_um" in table:
        px = np.asarray(table["px_um"], float)
        out["lower_limit_um"] = [float(min_px_per_d * px.min()), float(min_px_per_d * px.max())]
    return out


_METHOD_NAMES = {"edge": "edge fit", "integral": "grey-level integral", "midlevel": "mid-level count",
                 "count": "pixel count"}


def _methods(table: Table, **select_kw) -> dict:
    """``d_method -> count`` over the particles the PSD uses (:attr:`PSD.methods`)."""
    if not len(table) or "d_method" not in table:
        return {}
    m = np.asarray(table["d_method"]).astype(str)[_use_mask(table, **select_kw)]
    return {k: int(np.count_nonzero(m == k)) for k in _METHOD_NAMES if np.any(m == k)}


def _stats(d: np.ndarray, w: np.ndarray, area_mm2: float) -> dict:
    if d.size == 0 or np.sum(w) <= 0:
        return {}
    q0 = weighted_quantile(d, w, [0.1, 0.5, 0.9])
    q3 = weighted_quantile(d, w * d**3, [0.1, 0.5, 0.9])
    return {
        "x10_0": float(q0[0]), "x50_0": float(q0[1]), "x90_0": float(q0[2]),
        "x10_3": float(q3[0]), "x50_3": float(q3[1]), "x90_3": float(q3[2]),
        "D32": moment_ratio(d, w, 3, 2), "D43": moment_ratio(d, w, 4, 3),
        "number_per_mm2": float(np.sum(w) / area_mm2) if area_mm2 > 0 else 0.0,
    }


def psd(
    table: Table,
    *,
    include_unresolved: bool = False,
    include_edge: bool = False,
    weighting: str = "ml",
    n_boot: int = 0,
    ci: float = 0.95,
    seed: int = 0,
    min_px_per_d: float | None = None,
) -> PSD:
    """The PSD of a particle table (one field, or several stacked: pooled).

    Parameters
    ----------
    table : Table
        Particle table (``katimage measure``), one or many images.
    include_unresolved, include_edge : bool, optional
        Keep the particles the trust rules exclude.
    weighting : {"ml", "none"}, optional
        Miles-Lantuejoul weights or plain edge exclusion.
    n_boot : int, optional
        Bootstrap resamples for confidence intervals (0 = none; 1000 is typical).
    ci : float, optional
        Confidence level of the intervals.
    seed : int, optional
        Seed of the bootstrap generator.
    min_px_per_d : float, optional
        The measure stage's resolution rule, stated with the lower size limit
        (:func:`size_limit`, ``PSD.limit``).

    Returns
    -------
    PSD
    """
    d, w, counts = select(table, include_unresolved=include_unresolved, include_edge=include_edge, weighting=weighting)
    area = _field_area_mm2(table)
    out = PSD(d, w, counts, area, _stats(d, w, area), weighting=weighting,
              limit=size_limit(table, min_px_per_d, excluded=not include_unresolved),
              methods=_methods(table, include_unresolved=include_unresolved, include_edge=include_edge))
    if n_boot > 0 and out.stats:
        out.ci = bootstrap_ci(table, n_boot=n_boot, ci=ci, seed=seed, include_unresolved=include_unresolved,
                              include_edge=include_edge, weighting=weighting)
    return out


def bootstrap_ci(table: Table, *, n_boot: int = 1000, ci: float = 0.95, seed: int = 0, **select_kw) -> dict:
    """Percentile bootstrap intervals of the PSD statistics.

    Whole fields (``image`` column) are resampled when there are at least 2 (particles
    of one field are not independent); otherwise particles are.

    Returns
    -------
    dict
        ``name -> (low, high)`` for ``x10_0 ... D43, number_per_mm2``.
    """
    if not 0 < ci < 1:
        raise InputError(f"ci = {ci!r} must lie in (0, 1)")
    rng = np.random.default_rng(seed)
    d, w, _ = select(table, **select_kw)
    d_all = np.asarray(table["d_um"], float)
    use = _use_mask(table, **select_kw)
    images = np.asarray(table["image"]).astype(str)
    fields, field_idx = np.unique(images, return_inverse=True)
    area_per_field = _field_area_mm2(table) / max(len(fields), 1)
    w_all = np.zeros(len(table))
    w_all[use] = w
    samples = {k: [] for k in _STATS + ("number_per_mm2",)}
    for _ in range(int(n_boot)):
        if len(fields) >= 2:
            pick = rng.integers(0, len(fields), len(fields))
            rows = np.concatenate([np.flatnonzero((field_idx == f) & use) for f in pick])
            area = area_per_field * len(fields)
        else:
            base = np.flatnonzero(use)
            rows = base[rng.integers(0, base.size, base.size)] if base.size else base
            area = _field_area_mm2(table)
        s = _stats(d_all[rows], w_all[rows], area)
        for k in samples:
            if s:
                samples[k].append(s[k])
    a = (1 - ci) / 2
    return {k: (float(np.quantile(v, a)), float(np.quantile(v, 1 - a))) for k, v in samples.items() if v}


def _use_mask(table: Table, *, include_unresolved=False, include_edge=False, weighting="ml") -> np.ndarray:
    """Rows the trust rules keep (weighting does not change which rows)."""
    use = np.ones(len(table), bool)
    if not include_edge:
        use &= ~np.asarray(table["edge"], bool)
    if not include_unresolved:
        use &= np.asarray(table["resolved"], bool)
    return use


def class_table(d_um, w, edges_um=None, *, area_mm2: float = 0.0) -> Table:
    """Per size class: Q0, Q3 (cumulative at the upper limit), densities, number per mm^2.

    Parameters
    ----------
    d_um, w : (n,) array-like
        Diameters [um] and number weights.
    edges_um : (k+1,) array-like, optional
        Class limits [um] (default :func:`geometric_edges`).
    area_mm2 : float, optional
        Imaged area; 0 leaves ``number_per_mm2`` at 0.

    Returns
    -------
    Table
        ``x_lo_um, x_hi_um, n, dQ0, Q0, q0_per_um, dQ3, Q3, q3_per_um, number_per_mm2``.
    """
    d, w = np.asarray(d_um, float), np.asarray(w, float)
    edges = geometric_edges(d) if edges_um is None else np.asarray(edges_um, float)
    if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
        raise InputError("edges_um must be an increasing list of at least 2 class limits [um]")
    k = np.searchsorted(edges, d, side="right") - 1
    inside = (k >= 0) & (k < edges.size - 1)
    nk = edges.size - 1
    num = np.bincount(k[inside], weights=w[inside], minlength=nk)
    vol = np.bincount(k[inside], weights=(w * d**3)[inside], minlength=nk)
    cnt = np.bincount(k[inside], minlength=nk)
    width = np.diff(edges)
    tn, tv = num.sum(), vol.sum()
    dq0 = num / tn if tn > 0 else np.zeros(nk)
    dq3 = vol / tv if tv > 0 else np.zeros(nk)
    return Table({
        "x_lo_um": edges[:-1], "x_hi_um": edges[1:], "n": cnt,
        "dQ0": dq0, "Q0": np.cumsum(dq0), "q0_per_um": dq0 / width,
        "dQ3": dq3, "Q3": np.cumsum(dq3), "q3_per_um": dq3 / width,
        "number_per_mm2": num / area_mm2 if area_mm2 > 0 else np.zeros(nk),
    })
