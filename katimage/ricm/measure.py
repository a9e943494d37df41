"""RICM contacts of an image -> a0 per contact -> Gamma by Eq. 14 (the Python API).

Contact-table columns (``katimage contact`` writes them as CSV, one row per contact):

===================  ===================================================================
image                source image name
contact              contact number in that image (best detection score first)
y_um, x_um           centre [um] (ImageJ convention: (row + 0.5) px_um)
a0_um, a0_err_um     contact radius and standard uncertainty [um]
a0_p05_um, a0_p95_um the 90 % interval of a0: a0 -/+ 1.645 a0_err_um (:data:`A0_INTERVAL_LEVEL`;
                     its coverage on independently rendered contacts is in the README) [um]
R_um, R_err_um       sphere radius used (given, from the focus image, or fitted) [um]
gamma_J_m2           Eq. 14, Gamma = a0^3 K / (6 pi R^2)
gamma_err_J_m2       sqrt((3 sa0/a0)^2 + (2 sR/R)^2) Gamma
a0_over_r1           a0 / sqrt(R lambda / (2 n1)) (the decision rule)
chi2_red             reduced chi^2 of the model fit (0 for other methods)
psf_sigma_um         PSF sigma of the model fit (estimated from the contact, or as given) [um]
psf_err_um           its standard uncertainty [um] (0 when given without one)
a0_err_psf_um        part of a0_err_um due to the PSF's uncertainty [um]
da0_dR               sensitivity of the fitted a0 to the sphere radius (propagated into gamma_err)
method               edge method
status               ``ok``, ``flagged: <why>`` or ``not resolvable: <why>``
wavelength_um, ina, n_substrate, n_medium, n_sphere   the optics used
px_um                pixel size [um/px]
===================  ===================================================================

Convention for contacts that are not resolvable: every numeric column stays finite;
a0, its error, Gamma and its error are 0 and the status says why. Use only ``ok`` rows
(and, with judgement, ``flagged`` ones) for statistics: :func:`summarize`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Any, Sequence

import numpy as np

from katimage._validate import positive
from katimage.errors import ConfigError, InputError
from katimage.ricm.detect import Candidate, detect_contacts, saturation_mask
from katimage.ricm.edge import ContactData, EdgeMethod, EdgeResult, combine_status
from katimage.ricm.optics import Optics, first_ring_radius_um
from katimage.table import Table

__all__ = ["ContactResult", "window_radius_um", "measure_contact", "measure_contacts", "summarize", "results_table",
           "status_reasons", "REASON_CODES", "A0_INTERVAL_LEVEL", "calibrate_psf", "gamma_rel_uncertainty",
           "summary_line"]

#: Level of the a0 interval of the contact table (columns ``a0_p05_um``, ``a0_p95_um``). The
#: errors are not Gaussian over contacts: on independently rendered contacts (PSF estimated,
#: benchmarks/bench_ricm.py, 100 contacts a seed set) a0 +- 1 sd covered 77-78 % of the
#: truths (68 % for a Gaussian) and +- 1.96 sd 96-99 %; the table states an interval with its
#: level (covered: 91 % on an unseen seed set, README) rather than leave ``a0_err_um`` to be
#: read as a Gaussian sd.
A0_INTERVAL_LEVEL = 0.90

#: Gap at the edge of the analysed window [um]: about 3.5 fringe orders in air.
H_WINDOW_UM = 1.0


@dataclass(frozen=True)
class ContactResult:
    """One measured contact (lengths in um, centre in the ImageJ convention)."""

    image: str
    contact: int
    y_um: float
    x_um: float
    a0_um: float
    a0_err_um: float
    R_um: float
    R_err_um: float
    gamma_J_m2: float
    gamma_err_J_m2: float
    method: str
    status: str
    a0_over_r1: float = 0.0
    chi2_red: float = 0.0
    extras: dict[str, Any] = field(default_factory=dict)


def window_radius_um(R_um: float, a0_max_um: float) -> float:
    """Radius of the analysed disc: out to where the gap reaches 1 um for the largest a0."""
    return math.sqrt(2 * R_um * H_WINDOW_UM + a0_max_um**2)


def _method(method) -> EdgeMethod:
    from katimage.registry import create

    if isinstance(method, EdgeMethod):
        return method
    return create("edge_method", method, where="method")  # type: ignore[return-value]


def measure_contact(image, centre_px, px_um: float, *, R_um: float | None, optics: Optics = Optics(),
                    method="jkr_fit", mask=None, neighbours_px: Sequence = (), a0_max_um: float = 8.0,
                    R_window_um: float = 50.0, R_err_um: float = 0.0) -> tuple[EdgeResult, list[str], list[str]]:
    """a0 of one contact at a known centre.

    Parameters
    ----------
    image : (M, N) ndarray
    centre_px : (float, float)
        Centre (row, col) [px] in ``image``.
    px_um : float
    R_um : float or None
        Sphere radius [um]; None only with a method that fits R.
    optics : Optics
    method : str, dict or EdgeMethod
    mask : (M, N) bool ndarray, optional
        Valid (unsaturated) pixels.
    neighbours_px : sequence of (float, float)
        Other contacts' centres: pixels nearer to them are masked (Voronoi sectors).
    a0_max_um : float
        Largest a0 searched [um].
    R_window_um : float
        R used to size the window when R is unknown.
    R_err_um : float
        Standard uncertainty of the given R [um] (a fitted R is checked against it).

    Returns
    -------
    result : EdgeResult
    flags, verdicts : list of str
        Window-level findings (border, neighbours, saturation), merged into
        ``result.status`` already.
    """
    meth = _method(method)
    img = np.asarray(image, dtype=np.float64)
    H, W = img.shape
    r_um = window_radius_um(R_um if R_um is not None else R_window_um, a0_max_um)
    r_px = r_um / px_um
    cy, cx = centre_px
    y0, y1 = max(0, int(math.floor(cy - r_px))), min(H, int(math.ceil(cy + r_px)) + 1)
    x0, x1 = max(0, int(math.floor(cx - r_px))), min(W, int(math.ceil(cx + r_px)) + 1)
    win = img[y0:y1, x0:x1]
    valid = np.ones(win.shape, bool) if mask is None else np.asarray(mask, bool)[y0:y1, x0:x1].copy()
    yy, xx = np.mgrid[y0:y1, x0:x1]
    d2 = (yy - cy) ** 2 + (xx - cx) ** 2
    flags: list[str] = []
    verdicts: list[str] = []
    r_core_px = (first_ring_radius_um(R_um, optics) * 1.5 if R_um is not None else 0.3 * r_um) / px_um
    for ny, nx in neighbours_px:
        dn2 = (yy - ny) ** 2 + (xx - nx) ** 2
        valid &= d2 <= dn2
        if math.hypot(ny - cy, nx - cx) < 2 * r_core_px:
            flags.append("overlapping neighbour")
    inside_disc = d2 <= r_px * r_px
    # window coverage: fraction of the analysed disc inside the image
    n_full = math.pi * r_px * r_px
    coverage = inside_disc.sum() / n_full
    core_cut = (cy - r_core_px < -0.5 or cx - r_core_px < -0.5 or cy + r_core_px > H - 0.5 or cx + r_core_px > W - 0.5)
    if core_cut:
        verdicts.append("contact cut by the image border")
    elif coverage < 0.75:
        flags.append(f"window cut by the image border ({coverage:.0%} inside)")
    if mask is not None:
        sat_core = (~np.asarray(mask, bool)[y0:y1, x0:x1] & (d2 <= r_core_px**2)).sum() / max((d2 <= r_core_px**2).sum(), 1)
        sat_all = (~np.asarray(mask, bool)[y0:y1, x0:x1] & inside_disc).sum() / max(inside_disc.sum(), 1)
        if sat_core > 0.3:
            verdicts.append(f"saturated ({sat_core:.0%} of the contact zone)")
        elif sat_all > 0.01:
            flags.append(f"saturated pixels masked ({sat_all:.0%})")
    if verdicts:
        return EdgeResult(0.0, 0.0, combine_status([], verdicts), meth.name, R_um), flags, verdicts
    data = ContactData(win, valid, (cy - y0, cx - x0), px_um, r_um, optics, R_um=R_um, a0_max_um=a0_max_um,
                       R_err_um=float(R_err_um) if R_um is not None else 0.0)
    res = meth.measure(data)
    if res.status.startswith("not resolvable"):
        return res, flags, verdicts
    all_flags = flags + ([res.status[len("flagged: "):]] if res.status.startswith("flagged") else [])
    return EdgeResult(res.a0_um, res.a0_err_um, combine_status(all_flags, []), res.method, res.R_um, res.R_err_um,
                      res.extras), flags, verdicts


def _pair_R(i: int, cand: Candidate, px_um: float, R_um, focus: Table | None) -> float | None:
    if focus is not None:
        y, x = (cand.y_px + 0.5) * px_um, (cand.x_px + 0.5) * px_um
        d = np.hypot(focus["y_um"] - y, focus["x_um"] - x)
        k = int(np.argmin(d)) if len(d) else -1
        if k < 0 or d[k] > 0.5 * focus["d_um"][k]:
            return None
        return float(focus["d_um"][k]) / 2
    if R_um is None:
        return None
    R = np.atleast_1d(np.asarray(R_um, dtype=np.float64))
    if len(R) == 1:
        return float(R[0])
    return float(R[i]) if i < len(R) else None


def measure_contacts(image, px_um: float, *, R_um=None, R_err_um: float = 0.0, focus: Table | None = None,
                     pair=None, optics: Optics = Optics(), method="jkr_fit", centres_px=None, image_name: str = "",
                     flat=None, saturation: float | None = None, a0_max_um: float = 8.0,
                     max_contacts: int | None = None, threshold_rel: float = 0.3) -> Table:
    """Detect and measure every RICM contact of an image; Gamma per contact by Eq. 14.

    Parameters
    ----------
    image : (M, N) ndarray
        RICM image (any dtype).
    px_um : float
        Pixel size [um/px].
    R_um : float or sequence, optional
        Sphere radius [um]: one for all contacts, or one per contact in detection order
        (or in ``centres_px`` order).
    R_err_um : float
        Standard uncertainty of R [um].
    focus : Table, optional
        Particle table of the focused image of the same field (``y_um, x_um, d_um``, from
        the sizing chain): each contact takes R = d / 2 of the nearest particle.
    pair : ContactPair, optional
        Materials (K of Eq. 4) for Gamma; without it Gamma columns are 0.
    optics : Optics
    method : str, dict or EdgeMethod
        Edge method (default ``jkr_fit``).
    centres_px : sequence of (row, col), optional
        Known centres (skip detection); refined by nothing (used as given).
    image_name : str
    flat : (M, N) ndarray, optional
        Flat-field image to divide by.
    saturation : float, optional
        Saturation level (default: automatic, see :func:`saturation_mask`).
    a0_max_um : float
        Largest a0 searched [um].
    max_contacts : int, optional
    threshold_rel : float
        Detection threshold relative to the strongest contact.

    Returns
    -------
    Table
        The contact table (columns in the module docstring).
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim != 2:
        raise InputError(f"{image_name or 'image'}: RICM image must be 2-D, got shape {img.shape}")
    px_um = positive("px_um", px_um, fix="give the pixel size in um/px (--px-um)")
    mask = saturation_mask(image, saturation)
    if flat is not None:
        fl = np.asarray(flat, dtype=np.float64)
        if fl.shape != img.shape or not np.all(fl > 0):
            raise InputError(f"flat field must have the image's shape {img.shape} and be > 0 everywhere")
        img = img / fl
    meth = _method(method)
    R_scale = R_um if R_um is not None and np.ndim(R_um) == 0 else (
        float(np.median(R_um)) if R_um is not None else (float(np.median(focus["d_um"])) / 2 if focus is not None and len(focus) else 25.0))
    if R_um is None and focus is None and not getattr(meth, "fit_R", False):
        raise ConfigError("no sphere radius for Eq. 14: give R_um (--diameter-um), a focus image, or a method with fit_R = true")
    if centres_px is None:
        cands = detect_contacts(img, px_um, window_um=window_radius_um(R_scale, min(a0_max_um, 4.0)), mask=mask,
                                threshold_rel=threshold_rel, max_contacts=max_contacts)
    else:
        cands = [Candidate(float(c[0]), float(c[1]), 1.0) for c in centres_px]
    results = []
    for i, c in enumerate(cands):
        R = _pair_R(i, c, px_um, R_um, focus)
        others = [(o.y_px, o.x_px) for j, o in enumerate(cands) if j != i]
        if R is None and not getattr(meth, "fit_R", False):
            res = EdgeResult(0.0, 0.0, "not resolvable: no sphere radius for this contact (no particle in the focus image)", meth.name)
        else:
            res, _, _ = measure_contact(img, (c.y_px, c.x_px), px_um, R_um=R, optics=optics, method=meth, mask=mask,
                                        neighbours_px=others, a0_max_um=a0_max_um, R_err_um=R_err_um)
        results.append(_result(image_name, i, c, px_um, res, R_err_um, pair))
    return results_table(results, optics, px_um)


def gamma_rel_uncertainty(res: EdgeResult, R_um: float, R_err_um: float) -> float:
    """Relative uncertainty of Eq. 14 for one contact, with the dependence of a0 on R.

    Gamma ~ a0^3 / R^2. A fitted a0 depends on the R it was fitted with (``da0_dR`` in the
    extras): then d ln Gamma / d ln R = 3 (R / a0) da0/dR - 2, not -2. With R fitted too,
    the covariance of (a0, R) (``a0_R_cov_um2``) is used. Otherwise a0 and R are taken as
    independent: sqrt((3 sa0/a0)^2 + (2 sR/R)^2).
    """
    from katimage.physics import gamma_a0_rel_uncertainty

    a0, sa, ex = res.a0_um, res.a0_err_um, res.extras
    if "a0_R_cov_um2" in ex:
        var = 9 * (sa / a0) ** 2 + 4 * (R_err_um / R_um) ** 2 - 12 * ex["a0_R_cov_um2"] / (a0 * R_um)
        return float(math.sqrt(max(var, 0.0)))
    if "da0_dR" in ex and R_err_um > 0:
        slope = 3 * (R_um / a0) * float(ex["da0_dR"]) - 2
        return float(math.hypot(3 * sa / a0, slope * R_err_um / R_um))
    return float(gamma_a0_rel_uncertainty(a0, sa, R_um, R_err_um))


def _result(image_name, i, c, px_um, res: EdgeResult, R_err_um, pair) -> ContactResult:
    R = res.R_um or 0.0
    R_err = max(res.R_err_um, R_err_um if R else 0.0)
    gamma = gerr = 0.0
    if res.resolved and pair is not None and R > 0 and res.a0_um > 0:
        gamma = float(pair.gamma_from_a0(res.a0_um * 1e-6, R * 1e-6))
        gerr = gamma * gamma_rel_uncertainty(res, R, R_err)
    return ContactResult(image_name, i, (c.y_px + 0.5) * px_um, (c.x_px + 0.5) * px_um, res.a0_um, res.a0_err_um, R,
                         R_err, gamma, gerr, res.method, res.status, float(res.extras.get("a0_over_r1", 0.0)),
                         float(res.extras.get("chi2_red", 0.0)), res.extras)


#: Diagnostic columns of the contact table taken from the edge method's extras.
EXTRA_COLUMNS = ("psf_sigma_um", "psf_err_um", "a0_err_psf_um", "da0_dR")


def results_table(results: Sequence[ContactResult], optics: Optics, px_um: float) -> Table:
    """The contact table of a list of results (optics and pixel size as columns)."""
    names = ("image", "contact", "y_um", "x_um", "a0_um", "a0_err_um", "R_um", "R_err_um", "gamma_J_m2",
             "gamma_err_J_m2", "a0_over_r1", "chi2_red", "method", "status")
    n = len(results)
    cols: dict[str, Any] = {k: np.array([getattr(r, k) for r in results], dtype=object if k in ("image", "method", "status") else None)
                            for k in names}
    if n == 0:
        cols = {k: np.array([], dtype=object if k in ("image", "method", "status") else float) for k in names}
    # the interval right after a0 and its standard uncertainty
    half = NormalDist().inv_cdf(0.5 + 0.5 * A0_INTERVAL_LEVEL) * np.asarray(cols["a0_err_um"], float)
    a0 = np.asarray(cols["a0_um"], float)
    interval = {"a0_p05_um": np.maximum(a0 - half, 0.0), "a0_p95_um": a0 + half}
    at = names.index("a0_err_um") + 1
    cols = {**{k: cols[k] for k in names[:at]}, **interval, **{k: cols[k] for k in names[at:]}}
    for k in EXTRA_COLUMNS:  # diagnostics of the model fit (0 for the other methods)
        cols[k] = np.array([float(r.extras.get(k, 0.0)) for r in results], dtype=float)
    for k, v in optics.to_dict().items():
        cols[k] = np.array([str(v) if k == "n_sphere" else v] * n, dtype=object if k == "n_sphere" else float)
    cols["px_um"] = np.full(n, float(px_um))
    for k in ("image", "method", "status", "n_sphere"):
        cols[k] = cols[k].astype(str) if n else np.array([], dtype=str)
    return Table(cols)


#: Reason codes of contact statuses (katimage.verdict vocabulary): (code, text seen in the status).
REASON_CODES = (
    ("no_fringes", "no fringes beyond the first ring"),
    ("low_contrast", "fringe contrast too low"),
    ("no_first_ring", "no first ring found"),
    ("ambiguous_fringe", "ambiguous fringe order"),
    ("a0_at_range_end", "end of the searched range"),
    ("smaller_than_ring", "smaller than the first Newton ring"),
    ("no_edge", "no contact edge found"),
    ("no_radius", "no sphere radius"),
    ("cut_by_border", "contact cut by the image border"),
    ("window_cut", "window cut by the image border"),
    ("saturated", "saturat"),
    ("neighbour", "overlapping neighbour"),
    ("poor_fit", "poor fit"),
    ("uncertain_a0", "uncertain a0"),
    ("anisotropic", "anisotropic contact"),
    ("irregular", "irregular contact"),
    ("model_only", "only the model fit is reliable"),
    ("r_mismatch", "disagrees with the given"),
    ("wide_psf", "wide PSF"),
    ("psf_unidentified", "PSF not identified"),
    ("patch_not_found", "contact patch"),
)


def status_reasons(status: str) -> list[str]:
    """Reason codes (:data:`REASON_CODES`) of one contact status; ``[]`` for ``"ok"``."""
    status = str(status)
    if status == "ok":
        return []
    body = status.split(": ", 1)[1] if ": " in status else status
    codes = []
    for part in body.split("; "):
        code = next((c for c, text in REASON_CODES if text in part), "other")
        if code not in codes:
            codes.append(code)
    return codes


def summarize(table: Table, *, column: str = "gamma_J_m2", include_flagged: bool = False, level: float = 0.95) -> dict:
    """Mean, sd, median, n and the Student-t interval of the mean over the accepted contacts, with the verdicts.

    Accepted contacts are the ``ok`` ones (and the flagged ones with ``include_flagged``,
    e.g. after a user accepted them one by one). The summary always says how many
    contacts were flagged or not resolvable, and why.

    Returns
    -------
    dict
        ``n, mean, sd, median, sem, ci_low, ci_high, level`` over the accepted contacts
        (zeros when n = 0 -- then ``status`` is ``"refused"``: a verdict, not a number; sd,
        sem and the interval are None for n = 1: one contact has no spread), ``u_one``
        (for n = 1, the contact's own standard uncertainty from the ``_err_`` column of
        ``column``, e.g. ``gamma_err_J_m2``, when the table has it; else None), and

        - ``n_total, n_ok, n_flagged, n_not_resolvable``;
        - ``flag_reasons``, ``not_resolvable_reasons``: ``{reason code: count}``
          (:data:`REASON_CODES`);
        - ``status`` (``ok | warning | refused``, :func:`katimage.verdict.worst_status`),
          ``findings`` (list of :func:`katimage.verdict.as_dict`) and ``verdict`` (their
          one-line renderings joined, ``""`` when ok).
    """
    from collections import Counter

    from scipy import stats

    from katimage.verdict import Finding, as_dict, worst_status

    status = np.asarray(table["status"]).astype(str) if len(table) else np.array([], dtype=str)
    flagged = np.char.startswith(status, "flagged") if len(status) else np.zeros(0, bool)
    unres = np.char.startswith(status, "not resolvable") if len(status) else np.zeros(0, bool)
    ok = status == "ok"
    use = ok | (include_flagged & flagged)
    v = np.asarray(table[column], dtype=np.float64)[use] if len(table) else np.zeros(0)
    n = int(len(v))
    n_total = int(len(status))
    flag_reasons = Counter(c for s in status[flagged] for c in status_reasons(s))
    unres_reasons = Counter(c for s in status[unres] for c in status_reasons(s))
    findings = []

    def counts(c: Counter) -> str:
        return ", ".join(f"{k} {m}" for k, m in c.most_common())

    no_fringe_codes = {"no_fringes", "low_contrast", "no_first_ring"}
    n_no_fringes = sum(1 for st in status if no_fringe_codes & set(status_reasons(st)))
    if n_total == 0:
        findings.append(Finding("refused", "no_contacts", "no contact was detected: no Gamma",
                                "check that the images are RICM contact images and the pixel size"))
    elif not include_flagged and n_no_fringes >= 0.5 * n_total:
        # measured: candidates on particle micrographs (blobs, metal powder SEM) lack the
        # outer fringes in 7-9 of 10 cases; real contacts have them (tests/test_ricm_truth.py)
        findings.append(Finding("refused", "not_ricm",
                                f"{n_no_fringes} of {n_total} candidates show no RICM fringes (no fringes beyond the "
                                "first ring, or too little contrast): this does not look like an RICM contact image; "
                                "no Gamma", "check the image (RICM, in focus on the contacts) and the optics "
                                "(--n-sphere, --wavelength-nm, --px-um)"))
        n, v = 0, v[:0]
    elif n == 0:
        findings.append(Finding("refused", "no_accepted_contacts",
                                f"none of the {n_total} contacts is accepted: no Gamma",
                                "look at the status column of the contact table"))
    if flagged.any():
        findings.append(Finding("warning", "flagged_contacts",
                                f"{int(flagged.sum())} of {n_total} contacts flagged ({counts(flag_reasons)}); "
                                + (f"{n} accepted contacts (flagged included) are summarised" if include_flagged
                                   else f"the summary uses the {int(ok.sum())} ok contacts only"),
                                "look at the flagged contacts (status column) and accept them one by one if right"))
    if unres.any():
        findings.append(Finding("warning", "not_resolvable_contacts",
                                f"{int(unres.sum())} of {n_total} contacts not resolvable ({counts(unres_reasons)})",
                                "see the status column; small contacts need finer pixels or a larger a0"))
    extra = {"n_total": n_total, "n_ok": int(ok.sum()), "n_flagged": int(flagged.sum()),
             "n_not_resolvable": int(unres.sum()), "flag_reasons": dict(flag_reasons),
             "not_resolvable_reasons": dict(unres_reasons), "status": worst_status(findings),
             "findings": [as_dict(f) for f in findings], "verdict": "; ".join(f.line() for f in findings)}
    if n == 0:
        return {"n": 0, "mean": 0.0, "sd": 0.0, "median": 0.0, "sem": 0.0, "ci_low": 0.0, "ci_high": 0.0,
                "level": level, "u_one": None, **extra}
    mean, med = float(v.mean()), float(np.median(v))
    if n == 1:  # no spread between contacts to measure: no sd, no interval of the mean
        head, _, tail = column.partition("_")
        err = f"{head}_err_{tail}"
        u = float(np.asarray(table[err], np.float64)[use][0]) if err in table.columns else None
        return {"n": 1, "mean": mean, "sd": None, "median": med, "sem": None, "ci_low": None, "ci_high": None,
                "level": level, "u_one": u if u is not None and math.isfinite(u) else None, **extra}
    sd = float(v.std(ddof=1))
    sem = sd / math.sqrt(n)
    t = float(stats.t.ppf(0.5 + level / 2, n - 1))
    return {"n": n, "mean": mean, "sd": sd, "median": med, "sem": sem, "ci_low": mean - t * sem,
            "ci_high": mean + t * sem, "level": level, "u_one": None, **extra}


def summary_line(s: dict, *, name: str = "Gamma", unit: str = "J/m2") -> str:
    """One line for a :func:`summarize` result with ``n >= 1`` (CLI, napari).

    ``n >= 2``: the mean, the sd between contacts, the median and the interval of the mean.
    ``n = 1``: the value and that contact's own standard uncertainty, saying that one
    contact gives no spread and no interval of the mean (never a "+- 0").
    """
    if s["n"] == 1:
        u = f" +- {s['u_one']:.3g} {unit} (its own standard uncertainty)" if s.get("u_one") is not None \
            else f" {unit} (no uncertainty: the table has none for it)"
        return (f"{name} = {s['mean']:.4g}{u} from one contact, n = 1: no spread between contacts, no interval "
                f"of the mean; measure more contacts for one")
    return (f"{name} = {s['mean']:.4g} +- {s['sd']:.3g} {unit} (sd between contacts), median {s['median']:.4g} {unit}, "
            f"n = {s['n']}, {s['level']:.0%} interval of the mean [{s['ci_low']:.4g}, {s['ci_high']:.4g}] {unit}")


def calibrate_psf(table: Table, *, where: str = "reference image") -> tuple[float, float, int]:
    """PSF sigma of a session from the ``ok`` contacts of a reference image (``--psf-from``).

    Inverse-variance weighted mean of the per-contact estimates; its uncertainty is the
    larger of the weighted standard error and the scatter between contacts / sqrt(n).

    Returns
    -------
    sigma_um, err_um : float
    n : int
        Contacts used.
    """
    if not len(table) or "psf_sigma_um" not in table.columns:
        raise InputError(f"{where}: no contact measured; cannot calibrate the PSF (give --psf-sigma-um instead)")
    status = np.asarray(table["status"]).astype(str)
    use = status == "ok"
    s = np.asarray(table["psf_sigma_um"], float)[use]
    e = np.asarray(table["psf_err_um"], float)[use]
    keep = e > 0
    s, e = s[keep], e[keep]
    if len(s) == 0:
        raise InputError(f"{where}: no ok contact with an estimated PSF ({len(table)} contacts, statuses: "
                         f"{', '.join(sorted(set(status)))[:200]}); give --psf-sigma-um instead")
    w = 1 / np.maximum(e, 1e-6) ** 2
    mean = float((w * s).sum() / w.sum())
    err = float(1 / math.sqrt(w.sum()))
    if len(s) > 1:
        err = max(err, float(np.std(s, ddof=1) / math.sqrt(len(s))))
    return mean, err, int(len(s))
