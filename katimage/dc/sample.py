"""Particle sets before and after an impact, as the d_C estimators see them.

A :class:`Sample` is one set of fields (before, or after one impact): the resolved
particles' diameters with their Miles-Lantuejoul weights and the imaged area, so that
every comparison is made in number density per mm2 and size class, never in raw counts.
:class:`DcData` pairs a before and an after sample, optionally with the one-to-one
match of the same particles (when the after fields are the before fields).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from katimage._validate import positive
from katimage.errors import InputError
from katimage.table import Table

__all__ = ["Sample", "DcData", "sample_from_table", "area_from_table_mm2", "area_from_images_csv",
           "match_fields"]


@dataclass(frozen=True)
class Sample:
    """Resolved particles of one set of fields and the imaged area.

    Parameters
    ----------
    d_um : (n,) ndarray
        Diameters [um].
    weight : (n,) ndarray
        Counting weights (Miles-Lantuejoul: 1 for an interior particle far from the
        border, > 1 near it; edge particles are already removed).
    area_mm2 : float
        Imaged area of the fields [mm2].
    image : (n,) ndarray of str, optional
        Source image of each particle (for matching).
    y_um, x_um : (n,) ndarray, optional
        Centroids [um] (for matching).
    name : str
        "before", "after" or an impact label (for messages).
    area_source : str
        Where the area came from ("image sizes" or "given").
    """

    d_um: np.ndarray
    weight: np.ndarray
    area_mm2: float
    image: np.ndarray | None = None
    y_um: np.ndarray | None = None
    x_um: np.ndarray | None = None
    name: str = ""
    area_source: str = "given"
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        d = np.asarray(self.d_um, dtype=np.float64).reshape(-1)
        w = np.asarray(self.weight, dtype=np.float64).reshape(-1)
        if d.shape != w.shape:
            raise InputError(f"{self.name or 'sample'}: {len(d)} diameters but {len(w)} weights")
        if len(d):
            positive(f"{self.name or 'sample'} d_um", d)
            positive(f"{self.name or 'sample'} weight", w)
        positive(f"{self.name or 'sample'} area_mm2", self.area_mm2, fix="give the imaged area in mm2")
        object.__setattr__(self, "d_um", d)
        object.__setattr__(self, "weight", w)
        object.__setattr__(self, "area_mm2", float(self.area_mm2))

    @property
    def n(self) -> int:
        """Number of particles."""
        return len(self.d_um)

    @property
    def n_weighted(self) -> float:
        """Sum of the counting weights (edge-corrected number of particles)."""
        return float(self.weight.sum())

    @property
    def density_per_mm2(self) -> float:
        """Edge-corrected number density [1/mm2]."""
        return self.n_weighted / self.area_mm2

    def take(self, idx) -> "Sample":
        """The particles at ``idx`` (index array or mask), same area."""
        pick = (lambda a: None if a is None else a[idx])
        return replace(self, d_um=self.d_um[idx], weight=self.weight[idx], image=pick(self.image),
                       y_um=pick(self.y_um), x_um=pick(self.x_um))


@dataclass(frozen=True)
class DcData:
    """Before and after samples of one impact.

    Parameters
    ----------
    before, after : Sample
    retained : (before.n,) bool ndarray, optional
        Per before particle: found again after the impact (one-to-one matching of the
        same fields). When given, estimators use these exact labels instead of
        comparing densities.
    n_unmatched_after : int
        After particles with no before counterpart (dust, moved particles), when matched.
    """

    before: Sample
    after: Sample
    retained: np.ndarray | None = None
    n_unmatched_after: int = 0
    notes: tuple[str, ...] = field(default=())

    @property
    def matched(self) -> bool:
        return self.retained is not None

    def after_sizes(self) -> tuple[np.ndarray, np.ndarray]:
        """Diameters [um] and weights of the particles that stayed."""
        if self.retained is not None:
            return self.before.d_um[self.retained], self.before.weight[self.retained]
        return self.after.d_um, self.after.weight

    def retention_ratio(self) -> float:
        """Overall retention: density after / density before (matched: weighted fraction kept)."""
        if self.before.n_weighted == 0:
            return float("nan")
        if self.retained is not None:
            return float(self.before.weight[self.retained].sum() / self.before.n_weighted)
        return self.after.density_per_mm2 / self.before.density_per_mm2

    def resample(self, rng: np.random.Generator) -> "DcData":
        """A bootstrap replicate (particles drawn with replacement, each set separately)."""
        ib = rng.integers(0, self.before.n, self.before.n)
        if self.retained is not None:
            return replace(self, before=self.before.take(ib), retained=self.retained[ib])
        ia = rng.integers(0, self.after.n, self.after.n) if self.after.n else np.zeros(0, dtype=int)
        return replace(self, before=self.before.take(ib), after=self.after.take(ia))


def area_from_table_mm2(table: Table, where: str = "table") -> float | None:
    """Imaged area [mm2] from the ``image``, ``px_um``, ``image_h_px``, ``image_w_px`` columns.

    Each distinct image counts once. Returns None when the columns are absent.

    Notes
    -----
    An image with no particle row at all (for instance an after field where everything
    detached) does not appear in a particle table; give the area explicitly then.
    """
    need = ("px_um", "image_h_px", "image_w_px")
    if not all(c in table for c in need) or len(table) == 0:
        return None
    images = table["image"] if "image" in table else np.zeros(len(table), dtype=object)
    area_um2 = 0.0
    seen: dict = {}
    for img, px, h, w in zip(images, table["px_um"], table["image_h_px"], table["image_w_px"]):
        a = float(h) * float(w) * float(px) ** 2
        if img in seen:
            if not np.isclose(seen[img], a, rtol=1e-6):
                raise InputError(f"{where}: image {img!r} has rows with different sizes or pixel sizes")
            continue
        seen[img] = a
        area_um2 += a
    return positive(f"{where} image area", area_um2) * 1e-6


def area_from_images_csv(path) -> tuple[float, dict]:
    """Imaged area [mm2] of every measured image (with or without particles) from an images sidecar.

    Parameters
    ----------
    path : path-like
        ``OUT.images.csv`` (columns ``image, image_h_px, image_w_px, px_um, status``).

    Returns
    -------
    area_mm2 : float
        Sum over the images with status ``ok`` or ``empty`` (failed ones were not measured).
    counts : dict
        ``{"ok": n, "empty": n, "failed": n}``.

    Raises
    ------
    InputError
        No measured image, or a non-positive size.
    """
    from katimage.table import read_csv

    t = read_csv(path, required=("image", "image_h_px", "image_w_px", "px_um", "status"))
    status = np.asarray(t["status"]).astype(str)
    use = np.isin(status, ("ok", "empty"))
    counts = {k: int(np.sum(status == k)) for k in ("ok", "empty", "failed")}
    if not use.any():
        raise InputError(f"{path}: no measured image (statuses {counts}); give the imaged area explicitly")
    a_um2 = (np.asarray(t["image_h_px"], float) * np.asarray(t["image_w_px"], float)
             * np.asarray(t["px_um"], float) ** 2)[use]
    if not np.all(np.isfinite(a_um2) & (a_um2 > 0)):
        raise InputError(f"{path}: an image row has a non-positive size or pixel size; fix the file or give the area")
    return float(a_um2.sum()) * 1e-6, counts


def sample_from_table(
    table: Table,
    *,
    area_mm2: float | None = None,
    name: str = "before",
    resolved_only: bool = True,
    area_source: str = "given",
) -> Sample:
    """Build a :class:`Sample` from a particle table (``katimage measure`` schema).

    Parameters
    ----------
    table : Table
        Needs ``d_um``; uses ``resolved`` (unresolved particles dropped, in both sets),
        ``edge``/``ml_weight`` (edge particles dropped, others weighted), ``image``,
        ``y_um``, ``x_um`` and the image-size columns when present.
    area_mm2 : float, optional
        Imaged area [mm2]. Required when the table has no image-size columns; when both
        exist, the given value wins and a note records any disagreement.
    name : str
        Label for messages.
    resolved_only : bool
        Drop rows with ``resolved == False``.
    area_source : str
        Where a given ``area_mm2`` comes from (recorded in the Sample and the notes).

    Returns
    -------
    Sample

    Raises
    ------
    InputError
        No ``d_um`` column, or no way to know the imaged area.
    """
    if "d_um" not in table:
        raise InputError(f"{name}: particle table has no 'd_um' column (is it a 'katimage measure' CSV?)")
    notes = []
    from_images = area_from_table_mm2(table, where=name)
    if area_mm2 is None:
        if from_images is None:
            raise InputError(
                f"{name}: the imaged area is unknown (no px_um/image_h_px/image_w_px columns"
                f"{' and no rows' if len(table) == 0 else ''}); give it explicitly "
                f"(area_{name}_mm2=..., CLI --area-{name}-mm2)"
            )
        area, source = from_images, "image sizes"
    else:
        area, source = positive(f"area_{name}_mm2", area_mm2), area_source
        if from_images is not None and not np.isclose(area, from_images, rtol=0.01):
            notes.append(f"{name}: area {area:.4g} mm2 ({source}) differs from the {from_images:.4g} mm2 of the images "
                         f"with particle rows ({source} used)")
    keep = np.ones(len(table), dtype=bool)
    if resolved_only and "resolved" in table:
        keep &= np.asarray(table["resolved"], dtype=bool)
    if "ml_weight" in table:
        w = np.asarray(table["ml_weight"], dtype=np.float64)
    else:
        w = np.ones(len(table))
        notes.append(f"{name}: no ml_weight column, particles counted with weight 1")
    if "edge" in table:
        keep &= ~np.asarray(table["edge"], dtype=bool)
    keep &= w > 0
    cols = {c: (np.asarray(table[c])[keep] if c in table else None) for c in ("image", "y_um", "x_um")}
    return Sample(
        d_um=np.asarray(table["d_um"], dtype=np.float64)[keep],
        weight=w[keep],
        area_mm2=area,
        image=cols["image"],
        y_um=None if cols["y_um"] is None else cols["y_um"].astype(np.float64),
        x_um=None if cols["x_um"] is None else cols["x_um"].astype(np.float64),
        name=name,
        area_source=source,
        notes=tuple(notes),
    )


def match_fields(
    before: Sample,
    after: Sample,
    *,
    tol_um: float | None = None,
    image_pairs: dict | None = None,
    max_size_change: float = 0.25,
) -> DcData:
    """Match particles one to one when the after fields are the before fields.

    Parameters
    ----------
    before, after : Sample
        Both need ``image``, ``y_um``, ``x_um``.
    tol_um : float, optional
        Largest centroid distance of a match after drift correction [um]; default
        ``0.25 * d`` of the before particle (at least 2 um).
    image_pairs : dict, optional
        Before image name -> after image name. Default: the same names when both sets
        use the same names, otherwise the sorted names paired in order (recorded in the
        notes).
    max_size_change : float
        Largest relative diameter change of a match.

    Returns
    -------
    DcData
        With ``retained`` per before particle and ``n_unmatched_after``.

    Notes
    -----
    A constant stage drift between the two acquisitions is estimated per image pair
    as the median displacement of mutual nearest neighbours, then removed before
    matching. Conflicts (two after particles on one before particle) keep the closest.
    """
    from scipy.spatial import cKDTree

    for s in (before, after):
        if s.image is None or s.y_um is None or s.x_um is None:
            raise InputError(f"{s.name}: matching needs image, y_um and x_um columns")
    notes = []
    b_imgs, a_imgs = sorted(set(before.image.tolist())), sorted(set(after.image.tolist()))
    if image_pairs is None:
        if set(a_imgs) <= set(b_imgs):
            image_pairs = {i: i for i in a_imgs}
        elif len(a_imgs) == len(b_imgs):
            image_pairs = dict(zip(b_imgs, a_imgs))
            notes.append("matching: before/after images paired by sorted name: "
                         + ", ".join(f"{b}->{a}" for b, a in image_pairs.items()))
        else:
            raise InputError(
                f"matching: {len(b_imgs)} before images and {len(a_imgs)} after images with different "
                "names; pass image_pairs={before_name: after_name} or do not match"
            )
    retained = np.zeros(before.n, dtype=bool)
    used_after = np.zeros(after.n, dtype=bool)
    for b_name, a_name in image_pairs.items():
        ib = np.flatnonzero(before.image == b_name)
        ia = np.flatnonzero(after.image == a_name)
        if len(ib) == 0 or len(ia) == 0:
            continue
        pb = np.column_stack([before.y_um[ib], before.x_um[ib]])
        pa = np.column_stack([after.y_um[ia], after.x_um[ia]])
        # drift: median displacement of mutual nearest neighbours
        tb, ta = cKDTree(pb), cKDTree(pa)
        _, nn_ab = tb.query(pa)
        _, nn_ba = ta.query(pb)
        mutual = nn_ba[nn_ab] == np.arange(len(ia))
        drift = np.median(pa[mutual] - pb[nn_ab[mutual]], axis=0) if mutual.any() else np.zeros(2)
        dist, j = tb.query(pa - drift)
        d_b = before.d_um[ib][j]
        tol = np.maximum(0.25 * d_b, 2.0) if tol_um is None else np.full(len(ia), float(tol_um))
        ok = (dist <= tol) & (np.abs(after.d_um[ia] / d_b - 1.0) <= max_size_change)
        order = np.argsort(dist)
        taken = set()
        for k in order:
            if ok[k] and j[k] not in taken:
                taken.add(j[k])
                retained[ib[j[k]]] = True
                used_after[ia[k]] = True
    return DcData(before=before, after=after, retained=retained,
                  n_unmatched_after=int((~used_after).sum()), notes=tuple(notes))
