"""Forward-model fit of a contact's radial profile (the engine of ``jkr_fit``).

Model of the intensity at distance r from the centre::

    I(r) = c0 + sum_m sinc(m y(h)) [a_m cos(m psi(h)) + b_m sin(m psi(h))],  h = h0(r; a0, R)

(:func:`katimage.ricm.optics.fringe_basis`: two-beam ``m = 1``, Airy ``m <= 3``), blurred
by a Gaussian PSF, averaged over each pixel by supersampling and over the pixels of each
fine radial bin, exactly like the data (:mod:`katimage.ricm.radial`). The model is linear
in (c0, a_m, b_m) -- free fringe amplitude and phase, hence also the unknown reflection
coefficient of a metal -- and non-linear only in a0 (and optionally R): the linear
coefficients are solved for every trial (variable projection).

chi^2 in a0 has a local minimum at every fringe, so the fit never starts a local
optimiser from a guess: a global grid search over a0 (and R) on the profiled chi^2 comes
first, then a refinement inside the best grid cell.

The PSF is estimated from the contact when it is not given (the fringes' contrast falls
with their order and the first fringes' shape sets the width): profile likelihood over
the PSF sigma on fixed nodes (:data:`PSF_GRID_UM`, blur kernels cached per session), the
fringe order followed from node to node, a parabola through the best three nodes for a
start, then an iterated parabola on a stencil of +-1 standard error about the estimate
(off the nodes; usually one stencil) for the minimum, its standard error and the slope da0/dpsf, and the final
fit at the estimate. The a0 uncertainty adds |da0/dpsf| sigma_psf in quadrature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares

from katimage.ricm.edge import ContactData
from katimage.ricm.optics import first_ring_radius_um, fringe_basis, gap_um
from katimage.ricm.profile import radial_bins, sector_index
from katimage.ricm.radial import binned_pixel_operator, gaussian_blur_operator, n_sub_for, pixel_average

__all__ = ["ForwardModel", "FitResult", "fit_profile", "PSF_GRID_UM"]

#: Coarse radial grid of the global a0 search: every COARSE-th node of the fine grid.
COARSE = 4

#: PSF sigmas [um] of the profile likelihood when the PSF is estimated (fixed nodes: the
#: blur kernels are cached and shared by every contact of a session).
PSF_GRID_UM = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.36, 0.43, 0.5, 0.6, 0.72, 0.86, 1.0)


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`fit_profile` (lengths in um)."""

    a0_um: float
    R_um: float
    cov: np.ndarray  # covariance of (a0[, R])
    coef: np.ndarray
    chi2_red: float
    sigma_noise: float
    grid_a0_um: np.ndarray
    grid_chi2: np.ndarray  # profiled chi^2 on the grid (min over R when R is fitted)
    delta_chi2_other_fringe: float
    a0_sectors_um: np.ndarray
    fringe_snr: float
    psf_sigma_um: float = 0.0
    psf_err_um: float = 0.0  # standard error of the PSF sigma (estimated, or as given)
    psf_estimated: bool = False
    da0_dpsf: float = 0.0  # slope of a0 in the PSF sigma (profile likelihood)
    psf_profile: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (psf, chi2/noise) nodes
    psf_at_bound: bool = False
    centre_shift_px: tuple = (0.0, 0.0)  # (row, col) shift applied by the centre refinement
    a0_zone_err_um: float = 0.0  # model consistency: half the a0 difference of the inner and outer zones

    @property
    def a0_err_psf_um(self) -> float:
        """Part of the a0 uncertainty due to the PSF's: |da0/dpsf| sigma_psf."""
        return abs(self.da0_dpsf) * self.psf_err_um


class ForwardModel:
    """Precomputed linear maps of one contact window (see the module notes).

    Parameters
    ----------
    data : ContactData
    harmonics : int
        Fringe harmonics (1: two-beam, 3: Airy).
    gap : str
        Gap model ("jkr", "hertz", "rigid").
    psf_sigma_um : float
        Gaussian PSF sigma of the forward model [um].
    dr_um, sub_um, bin_um : float
        Fine radial step, pixel sub-sample pitch, radial bin width [um].
    n_sectors : int
        Angular sectors kept separately (sector bootstrap); 1 = none.
    fresnel : {"normal", "oblique"}
        Fresnel coefficients of the aperture average (:func:`katimage.ricm.optics.fringe_basis`).
    """

    def __init__(self, data: ContactData, *, harmonics: int, gap: str, psf_sigma_um: float,
                 dr_um: float, sub_um: float, bin_um: float, n_sectors: int, psf_max_um: float | None = None,
                 fresnel: str = "normal"):
        self.data, self.harmonics, self.gap, self.fresnel = data, harmonics, gap, fresnel
        self.optics = data.optics
        img = np.asarray(data.image, dtype=np.float64)
        yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
        dy, dx = yy - data.centre_px[0], xx - data.centre_px[1]
        bidx, n_bins = radial_bins(dy, dx, data.px_um, bin_um, data.r_max_um)
        sel = (bidx >= 0) & np.asarray(data.mask, bool)
        self.dy, self.dx, self.values = dy[sel], dx[sel], img[sel]
        self.n_sectors = max(1, int(n_sectors))
        sec = sector_index(self.dy, self.dx, self.n_sectors)
        group = sec * n_bins + bidx[sel]
        n_groups = self.n_sectors * n_bins
        counts = np.bincount(group, minlength=n_groups)
        keep = np.flatnonzero(counts > 0)
        remap = np.full(n_groups, -1)
        remap[keep] = np.arange(len(keep))
        self.group = remap[group]
        self.group_sector = keep // n_bins
        self.group_bin = keep % n_bins
        self.counts = counts[keep].astype(np.float64)
        self.y_group = np.bincount(self.group, self.values, minlength=len(keep)) / self.counts
        self.dr_um = dr_um
        self.n_sub = n_sub_for(data.px_um, sub_um)
        psf_reach = max(psf_sigma_um, psf_max_um or 0.0)
        reach = data.r_max_um + 0.75 * data.px_um + 6 * psf_reach + 4 * dr_um
        self.n_r = int(math.ceil(reach / dr_um)) + 2
        self.r_um = np.arange(self.n_r) * dr_um
        self.op_pix = binned_pixel_operator(self.dy, self.dx, self.group, len(keep), data.px_um, dr_um, self.n_r,
                                            self.n_sub, sparse_out=True)
        # whole-window bins: count-weighted means of the sector groups
        ub, inv = np.unique(self.group_bin, return_inverse=True)
        self.n_bins_used = len(ub)
        self.S = sparse.csr_matrix((self.counts, (inv, np.arange(len(keep)))), shape=(len(ub), len(keep)))
        self.counts_bins = np.bincount(inv, self.counts, minlength=len(ub))
        self.y_bins = np.bincount(inv, self.counts * self.y_group, minlength=len(ub)) / self.counts_bins
        # bins <- fine grid (no PSF), sparse: the PSF is applied on its right
        self.P_bins = (sparse.diags(1.0 / self.counts_bins) @ self.S @ self.op_pix).tocsr()
        # coarse radial grid (every COARSE-th node, linear interpolation) for the global a0 search
        nc = (self.n_r - 1) // COARSE + 2
        j = np.arange(self.n_r)
        jc, t = j // COARSE, (j % COARSE) / COARSE
        self.H_coarse = sparse.csr_matrix((np.concatenate([1 - t, t]), (np.concatenate([j, j]),
                                           np.concatenate([jc, jc + 1]))), shape=(self.n_r, nc))
        self.r_coarse_um = np.arange(nc) * COARSE * dr_um
        self._ops: dict[float, tuple] = {}
        self._R_fixed: float | None = None  # R of a fit with R fixed (set by fit_profile)
        self.set_psf(psf_sigma_um)
        self.prior = self.coef_prior()

    def operators(self, psf_sigma_um: float):
        """(blur, op_bins) of one PSF sigma (cached on the model; the blur kernel of a node of
        :data:`PSF_GRID_UM` or of a given PSF also for the session)."""
        key = round(float(psf_sigma_um), 9)
        if key not in self._ops:
            node = any(abs(key - g) < 1e-9 for g in PSF_GRID_UM) or not self._ops
            blur = gaussian_blur_operator(self.n_r, self.dr_um, key, cache=node)
            op_bins = np.ascontiguousarray((self.P_bins @ blur).toarray())
            op_bins_coarse = np.ascontiguousarray((self.H_coarse.T @ op_bins.T).T)
            self._ops[key] = (blur, op_bins, op_bins_coarse)
        return self._ops[key]

    def set_psf(self, psf_sigma_um: float) -> None:
        """Use the PSF sigma ``psf_sigma_um`` [um] in :attr:`blur`, :attr:`op_bins` and :attr:`op_groups`."""
        self.psf_sigma_um = float(psf_sigma_um)
        self.blur, self.op_bins, self.op_bins_coarse = self.operators(psf_sigma_um)
        self._op_groups = None

    @property
    def op_groups(self):
        """Sparse (n_groups, n_r): fine grid -> blurred -> pixel-averaged sector-bin means."""
        if self._op_groups is None:
            # groups -> blurred fine grid, sparse (each group reaches a band of the grid)
            self._op_groups = (self.op_pix @ self.blur).tocsr()
        return self._op_groups

    def coef_prior(self) -> np.ndarray:
        """(p,) ridge weights (prior precision in chi^2 units) of the linear coefficients.

        A physical bound, not a tuning knob: a non-negative intensity with mean c0 has
        Fourier amplitudes ``|A_m| <= 2 c0``, and the Airy series falls as ``|r01 r12|^(m-1)``
        (allowed twice the nominal value). The prior ``A_m ~ N(0, sd_m^2)`` with
        ``sd_m = 2 c0 (2 |r01 r12|)^(m-1)`` changes nothing while the data constrain the
        fringes, and stops the coefficients of fringe terms the PSF and the pixels wipe out
        from blowing up (which otherwise lets a wrong a0 fit as well as the true one).
        The noise variance is the pixel scatter about the mean of each radial group.
        """
        e = self.values - self.y_group[self.group]
        dof = len(e) - len(self.counts)
        sigma2 = float((e * e).sum() / dof) if dof > 10 else float(np.var(self.values))
        c0 = max(abs(float(np.average(self.y_bins, weights=self.counts_bins))), 1e-12)
        q = min(2.0 * abs(self.optics.r01 * self.optics.r12), 1.0)
        sd = [np.inf] + [2.0 * c0 * q ** (m - 1) for m in range(1, self.harmonics + 1) for _ in (0, 1)]
        return max(sigma2, 1e-300) / np.square(np.asarray(sd))

    # ------------------------------------------------------------- model pieces
    def fine_basis(self, a0_um, R_um) -> np.ndarray:
        """(n_a, n_r, p) basis on the fine grid for an array of a0 (one R)."""
        a0 = np.atleast_1d(np.asarray(a0_um, dtype=np.float64))
        h = gap_um(self.r_um[None, :], a0[:, None], R_um, self.gap)
        return fringe_basis(h, self.optics, self.harmonics, self.fresnel)

    def design(self, a0_um, R_um, op) -> np.ndarray:
        """(n_a, n_rows, p) design matrices of ``op`` (bins or one sector's groups)."""
        F = self.fine_basis(a0_um, R_um)
        n_a, n_r, p = F.shape
        A = op @ F.transpose(1, 0, 2).reshape(n_r, n_a * p)
        return A.reshape(op.shape[0], n_a, p).transpose(1, 0, 2)

    @staticmethod
    def profiled_chi2(A, y, w, prior=None):
        """Weighted linear least squares for every design in ``A`` (n_a, n, p): chi^2 and coefficients.

        ``prior`` (p,): ridge weights of the coefficients (0 for the constant, first column);
        the returned chi^2 then includes the penalty.
        """
        ym = (w * y).sum() / w.sum()
        yc = y - ym
        AW = A * w[None, :, None]
        G = np.einsum("anp,anq->apq", AW, A)
        b = np.einsum("anp,n->ap", AW, yc)
        ridge = 1e-12 * np.trace(G, axis1=1, axis2=2)[:, None, None] * np.eye(G.shape[1])
        if prior is not None:
            ridge = ridge + np.diag(prior)
        c = np.linalg.solve(G + ridge, b[..., None])[..., 0]
        # explicit residual (the shortcut sum(w yc^2) - b.c cancels badly when G is ill-conditioned)
        r = yc[None, :] - np.einsum("anp,ap->an", A, c)
        chi2 = np.einsum("an,n,an->a", r, w, r)
        if prior is not None:
            pr = np.where(np.isfinite(prior), prior, 0.0)
            chi2 = chi2 + np.einsum("ap,p,ap->a", c, pr, c)
        c[:, 0] += ym  # the first column is the constant
        return chi2, c

    def residual(self, a0_um, R_um, op, y, w, prior=None):
        """Weighted residual vector and coefficients at one (a0, R).

        With ``prior`` (see :meth:`profiled_chi2`) the penalty rows ``sqrt(prior) c`` are
        appended to the residual.
        """
        A = self.design(a0_um, R_um, op)[0]
        sw = np.sqrt(w)
        if prior is None:
            c, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
            return sw * (y - A @ c), c
        ym = (w * y).sum() / w.sum()
        sp = np.sqrt(prior)
        M = np.vstack([A * sw[:, None], np.diag(sp)])
        c, *_ = np.linalg.lstsq(M, np.concatenate([(y - ym) * sw, np.zeros(len(sp))]), rcond=None)
        c[0] += ym
        d = c.copy()
        d[0] = 0.0
        return np.concatenate([sw * (y - A @ c), sp * d]), c

    def pixel_model(self, a0_um, R_um, coef) -> np.ndarray:
        """Model intensity of every analysed pixel (blurred, pixel-averaged)."""
        f = self.fine_basis(a0_um, R_um)[0] @ coef
        return pixel_average(self.blur @ f, self.dr_um, self.dy, self.dx, self.data.px_um, self.n_sub)


def _local_minima(chi2: np.ndarray) -> np.ndarray:
    c = np.concatenate(([np.inf], chi2, [np.inf]))
    return np.flatnonzero((c[1:-1] <= c[:-2]) & (c[1:-1] < c[2:]))


def _grid_chi2(model: ForwardModel, grid: np.ndarray, R_grid: np.ndarray, coarse: bool = False) -> np.ndarray:
    """Profiled chi^2 (n_R, n_a) on the a0 x R grid at the model's current PSF.

    ``coarse``: the basis on the coarse radial grid (global search; the refinement that
    follows is on the fine grid). Over several R only the first harmonic is used: with free
    coefficients, harmonic m at radius m R draws the same far rings as the fundamental at R
    (the phase is m r^2 / (2 m R)), so a grid over R with all harmonics can pick 2 R.
    """
    n_cols = 3 if len(R_grid) > 1 else None
    chi2 = np.empty((len(R_grid), len(grid)))
    for k, R in enumerate(R_grid):
        if coarse:
            a0 = np.asarray(grid, float)
            h = gap_um(model.r_coarse_um[None, :], a0[:, None], R, model.gap)
            F = fringe_basis(h, model.optics, model.harmonics, model.fresnel)
            n_a, n_r, p = F.shape
            A = (model.op_bins_coarse @ F.transpose(1, 0, 2).reshape(n_r, n_a * p)).reshape(-1, n_a, p)
            A = A.transpose(1, 0, 2)
        else:
            A = model.design(grid, R, model.op_bins)
        chi2[k], _ = model.profiled_chi2(A[..., :n_cols], model.y_bins, model.counts_bins, model.prior[:n_cols])
    return chi2


@dataclass
class _Cell:
    """A refined minimum: parameters ``x`` (a0[, R]), ``chi2`` (profiled, intensity units) and
    ``hess`` (d2 chi2 / dx2, same units), from which the covariance follows."""

    x: np.ndarray
    chi2: float
    hess: np.ndarray


def _refine(model: ForwardModel, x0, lo, hi, x_scale):
    """Minimum of the profiled chi^2 inside the box ``[lo, hi]``.

    Fixed R: one batched evaluation on 9 points across the cell and a parabola through the
    best three (vertex and curvature). Fitted R: bounded least squares in (a0, R)
    (Gauss-Newton Hessian).
    """
    yb, wb, pr = model.y_bins, model.counts_bins, model.prior
    if len(x0) == 1:
        R = model._R_fixed
        a = np.linspace(lo[0], hi[0], 9)
        chi2, _ = model.profiled_chi2(model.design(a, R, model.op_bins), yb, wb, pr)
        k = int(np.clip(np.argmin(chi2), 1, len(a) - 2))
        c2, c1 = _parabola(a[k - 1 : k + 2], chi2[k - 1 : k + 2])
        if c2 > 0:
            v = float(np.clip(-c1 / (2 * c2), a[k - 1], a[k + 1]))
            val = _lagrange(a[k - 1 : k + 2], chi2[k - 1 : k + 2], v)[0]
        else:
            v, val = float(a[int(np.argmin(chi2))]), float(chi2.min())
        return _Cell(np.array([v]), float(min(val, chi2.min())), np.array([[2 * max(c2, 1e-300)]]))
    fun = lambda t: model.residual(t[0], t[1], model.op_bins, yb, wb, pr)[0]  # noqa: E731
    x0 = np.clip(np.asarray(x0, float), lo, hi)
    lsq = least_squares(fun, x0, bounds=(lo, hi), x_scale=x_scale, diff_step=1e-5)
    return _Cell(lsq.x, 2 * float(lsq.cost), 2 * lsq.jac.T @ lsq.jac)


def _global_fit(model: ForwardModel, grid, R_grid, fit_R: bool, step_um: float):
    """Grid search over a0 (x R) at the current PSF, then least squares in the best cell."""
    chi2 = _grid_chi2(model, grid, R_grid, coarse=True)
    kR, ka = np.unravel_index(np.argmin(chi2), chi2.shape)
    a_lo, a_hi = grid[max(ka - 1, 0)], grid[min(ka + 1, len(grid) - 1)]
    if fit_R:
        R_lo, R_hi = R_grid[max(kR - 1, 0)], R_grid[min(kR + 1, len(R_grid) - 1)]
        lsq = _refine(model, [grid[ka], R_grid[kR]], [a_lo, R_lo], [a_hi, R_hi], [step_um, R_grid[kR] * 0.05])
    else:
        lsq = _refine(model, [grid[ka]], [a_lo], [a_hi], [step_um])
    return lsq, chi2


def _local_fit(model: ForwardModel, a0_um: float, R_um: float, fit_R: bool, step_um: float, half_um: float,
               a_range: tuple[float, float]):
    """Continuation in the PSF: the chi^2 minimum in a0 nearest to ``a0_um`` (same fringe), refined."""
    # the guess may be extrapolated along the PSF profile beyond the search range: start inside it
    a0_um = float(np.clip(a0_um, a_range[0], a_range[1]))
    loc = np.arange(max(a0_um - half_um, a_range[0]), min(a0_um + half_um, a_range[1]) + 0.5 * step_um, step_um)
    if loc.size < 3:  # a range narrower than three steps: the steps about the guess
        loc = a0_um + step_um * np.array([-1.0, 0.0, 1.0])
    chi2 = _grid_chi2(model, loc, np.array([R_um]))[0]
    mins = _local_minima(chi2)
    ka = int(mins[np.argmin(np.abs(loc[mins] - a0_um))]) if len(mins) else int(np.argmin(chi2))
    a_lo, a_hi = loc[max(ka - 1, 0)], loc[min(ka + 1, len(loc) - 1)]
    if fit_R:
        return _refine(model, [loc[ka], R_um], [a_lo, 0.85 * R_um], [a_hi, 1.15 * R_um], [step_um, 0.05 * R_um])
    return _refine(model, [loc[ka]], [a_lo], [a_hi], [step_um])


def _parabola(x3, y3):
    """Vertex, curvature (y = c2 (x - v)^2 + ...) and the Lagrange weights' derivative of 3 points."""
    x0, x1, x2 = x3
    y0, y1, y2 = y3
    d0, d1, d2 = (x0 - x1) * (x0 - x2), (x1 - x0) * (x1 - x2), (x2 - x0) * (x2 - x1)
    c2 = y0 / d0 + y1 / d1 + y2 / d2
    c1 = -(y0 * (x1 + x2) / d0 + y1 * (x0 + x2) / d1 + y2 * (x0 + x1) / d2)
    return c2, c1


def _lagrange(x3, y3, x):
    """Value and derivative at ``x`` of the parabola through 3 points."""
    c2, c1 = _parabola(x3, y3)
    x0, x1, x2 = x3
    y0, y1, y2 = y3
    d0, d1, d2 = (x0 - x1) * (x0 - x2), (x1 - x0) * (x1 - x2), (x2 - x0) * (x2 - x1)
    val = y0 * (x - x1) * (x - x2) / d0 + y1 * (x - x0) * (x - x2) / d1 + y2 * (x - x0) * (x - x1) / d2
    return float(val), float(2 * c2 * x + c1)


def _noise_var(model: ForwardModel) -> float:
    """Model-free pixel noise variance: scatter of the pixels about the mean of their radial group."""
    e = model.values - model.y_group[model.group]
    dof = len(e) - len(model.counts)
    return max(float((e * e).sum() / dof) if dof > 10 else float(np.var(model.values)), 1e-300)


def _estimate_psf(model: ForwardModel, grid, R_grid, fit_R: bool, step_um: float, r1_um: float,
                  psf_grid_um: Sequence[float]):
    """Profile likelihood over the PSF sigma.

    Returns ``(psf, psf_err, da0/dpsf, dR/dpsf, profile (psf, chi2/noise) rows, at_bound,
    the refined minimum at the PSF evaluated nearest to the estimate, the profile's
    minimum, the coarse a0 x R chi^2 grid, that PSF)``.

    The profiled chi^2(psf) = min over a0 (and R) is evaluated on fixed nodes (their blur
    kernels are cached for the session), walking downhill from one global grid search at
    PSF 0.15 um (a second one at 0.4 um cost a fifth of the time and changed two a0 of
    40 unseen contacts, both away from the truth); a parabola through the best node and its
    neighbours gives a start, refined by parabolas on a stencil psf +- d (d = 1 standard
    error, 3 to 30 nm) until the vertex lies inside the stencil. The
    stencil's curvature gives the standard error (delta chi^2 = 1; scaled by the reduced
    chi^2 in :func:`fit_profile`) and its a0 values the slope da0/dpsf.
    """
    nodes = np.asarray(psf_grid_um, float)
    k0 = int(np.argmin(np.abs(nodes - 0.15)))
    model.set_psf(nodes[k0])
    lsq0, chi2_0 = _global_fit(model, grid, R_grid, fit_R, step_um)
    R_fixed = None if fit_R else float(R_grid[0])
    res = {k0: lsq0}

    def at(k, seed):
        if k not in res:
            model.set_psf(nodes[k])
            R = float(seed.x[1]) if fit_R else R_fixed
            res[k] = _local_fit(model, float(seed.x[0]), R, fit_R, step_um, 0.15 * r1_um, (grid[0], grid[-1]))
        return res[k].chi2

    k = k0
    while True:  # walk downhill along the nodes
        cands = [j for j in (k - 1, k + 1) if 0 <= j < len(nodes)]
        vals = {j: at(j, res[k]) for j in cands}
        j = min(vals, key=vals.get)
        if vals[j] >= res[k].chi2:
            break
        k = j
    kb = min(max(k, 1), len(nodes) - 2)
    for j in (kb - 1, kb, kb + 1):
        at(j, res[min(res, key=lambda i: abs(i - j))])
    scale = _noise_var(model)
    # the profile off the nodes: (psf, refined minimum) of every PSF evaluated
    pts = {float(nodes[j]): res[j] for j in res}

    def at_psf(p):
        p = float(p)
        if p not in pts:
            near = sorted(pts, key=lambda q: abs(q - p))[:3]
            a_guess = float(pts[near[0]].x[0])
            if len(near) == 3:  # follow the fringe: a0 interpolated along the profile
                a_guess = _lagrange(np.array(near), [float(pts[q].x[0]) for q in near], p)[0]
            model.set_psf(p)
            seed = pts[near[0]]
            R = float(seed.x[1]) if fit_R else R_fixed
            pts[p] = _local_fit(model, a_guess, R, fit_R, step_um, 0.15 * r1_um, (grid[0], grid[-1]))
        return pts[p].chi2 / scale

    def parabola_of(xs):
        xs = np.array(sorted(xs))
        return xs, (*_parabola(xs, [at_psf(x) for x in xs]),)

    lo_b, hi_b = float(nodes[kb - 1]), float(nodes[kb + 1])
    xs, (c2, c1) = parabola_of(nodes[[kb - 1, kb, kb + 1]])
    at_bound = False
    if c2 > 0:
        # iterated parabola on a stencil about the current estimate: the node spacing
        # (0.05-0.14 um) is too coarse for a parabola through the nodes to find the minimum
        # of a profile that is not a parabola over that range (measured bias up to 2 % of
        # sigma, several standard errors, at 0.1 um/px)
        psf = float(-c1 / (2 * c2))
        if psf < lo_b or psf > hi_b:
            at_bound = True
            psf = float(np.clip(psf, lo_b, hi_b))
        err = 1 / math.sqrt(c2)
        for _ in range(6):
            if at_bound:
                break
            d = float(np.clip(err, 3e-3, 3e-2))  # +-1 sd, 3 to 30 nm
            psf = max(psf, d)
            xs, (c2, c1) = parabola_of([psf - d, psf, psf + d])
            if c2 > 0:
                v = float(-c1 / (2 * c2))
                err = 1 / math.sqrt(c2)
                if abs(v - psf) <= d:  # inside the stencil: the parabola there is the profile's
                    psf = v
                    break
                psf = float(np.clip(v, psf - 3 * d, psf + 3 * d))
            else:  # not convex here: move to the lowest point of the stencil
                psf = float(xs[int(np.argmin([at_psf(x) for x in xs]))])
            if psf < lo_b or psf > hi_b:
                at_bound = True
                psf = float(np.clip(psf, lo_b, hi_b))
        if c2 > 0:
            psf_err = float(1 / math.sqrt(c2))
        else:
            psf_err, at_bound = float(nodes[-1]), True
    else:
        psf, psf_err, at_bound = float(nodes[k]), float(nodes[-1]), True
        xs = nodes[[kb - 1, kb, kb + 1]]
    psf = max(psf, 0.0)
    x3 = np.asarray(xs, float)
    y3 = np.array([at_psf(x) for x in x3])
    a3 = [float(pts[float(x)].x[0]) for x in x3]
    _, da0 = _lagrange(x3, a3, psf)
    y_min = _lagrange(x3, y3, psf)[0]
    dR = 0.0
    if fit_R:
        _, dR = _lagrange(x3, [float(pts[float(x)].x[1]) for x in x3], psf)
    prof = np.array([(q, pts[q].chi2 / scale) for q in sorted(pts)])
    seed = pts[min(pts, key=lambda q: abs(q - psf))]
    seed_psf = min(pts, key=lambda q: abs(q - psf))
    return psf, psf_err, da0, dR, prof, at_bound, seed, y_min, chi2_0, seed_psf


def fit_profile(model: ForwardModel, *, R_um: float | None, fit_R: bool, a0_lo_um: float, a0_hi_um: float,
                step_um: float, R_range_um: tuple[float, float] = (5.0, 100.0), n_R: int = 9,
                psf_grid_um: Sequence[float] | None = None, psf_err_um: float = 0.0) -> FitResult:
    """Global grid search over a0 (and R), then bounded least squares; optionally the PSF too.

    Parameters
    ----------
    model : ForwardModel
        At the given PSF (``psf_grid_um`` None) or any PSF (estimated on ``psf_grid_um``).
    R_um : float or None
    fit_R : bool
    a0_lo_um, a0_hi_um, step_um : float
        Global a0 grid.
    R_range_um, n_R
        R grid when R is fitted and unknown.
    psf_grid_um : sequence of float, optional
        Estimate the PSF sigma by profile likelihood on these nodes [um].
    psf_err_um : float
        Standard uncertainty of a given PSF sigma [um], propagated to a0.
    """
    grid = np.arange(a0_lo_um, a0_hi_um + 0.5 * step_um, step_um)
    if fit_R:
        lo, hi = (R_um * 0.6, R_um * 1.6) if R_um else R_range_um
        R_grid = np.geomspace(lo, hi, n_R)
    else:
        R_grid = np.array([R_um], float)
    model._R_fixed = None if fit_R else float(R_grid[0])
    yb, wb, pr = model.y_bins, model.counts_bins, model.prior
    R_ref = float(R_um) if R_um else float(np.sqrt(R_range_um[0] * R_range_um[1]))
    r1_ref = float(first_ring_radius_um(R_ref, model.optics))
    psf_est = psf_grid_um is not None
    da0_dpsf = 0.0
    psf_prof = np.zeros((0, 2))
    psf_bound = False
    if psf_est:
        psf, psf_err, da0_dpsf, dR_dpsf, psf_prof, psf_bound, seed, _, chi2, seed_psf = _estimate_psf(
            model, grid, R_grid, fit_R, step_um, r1_ref, psf_grid_um)
        if abs(seed_psf - psf) <= psf_err and not psf_bound:
            # the minimum lies inside the stencil: a0 (and R) along the profile to it; the model
            # stays at the stencil point nearest to it (within 1 sd of the PSF: the residual
            # diagnostics do not change) -- one blur kernel fewer per contact
            model.set_psf(seed_psf)
            x = np.array(seed.x, float)
            x[0] += da0_dpsf * (psf - seed_psf)
            if fit_R:
                x[1] += dR_dpsf * (psf - seed_psf)
            cell = _Cell(x, seed.chi2, seed.hess)
        else:  # final fit at the estimated PSF itself, on the fringe followed along the profile
            model.set_psf(psf)
            a_start = float(seed.x[0]) + da0_dpsf * (psf - seed_psf)
            cell = _local_fit(model, a_start, float(seed.x[1]) if fit_R else model._R_fixed, fit_R, step_um,
                              0.1 * r1_ref, (grid[0], grid[-1]))
        # the other fringes are searched at this PSF (at a wrong PSF they fit nearly as well)
        chi2 = _grid_chi2(model, grid, R_grid, coarse=True)
    else:
        psf, psf_err = model.psf_sigma_um, float(psf_err_um)
        cell, chi2 = _global_fit(model, grid, R_grid, fit_R, step_um)
    a0 = float(cell.x[0])
    R = float(cell.x[1]) if fit_R else float(R_grid[0])
    if not psf_est and psf_err > 0:  # slope of a0 in the PSF by two local fits
        pts = []
        for sgn in (-1, 1):
            model.set_psf(max(psf + sgn * psf_err, 0.0))
            f = _local_fit(model, a0, R, fit_R, step_um, 0.1 * r1_ref, (grid[0], grid[-1]))
            pts.append((float(f.x[0]), model.psf_sigma_um))
        model.set_psf(psf)
        da0_dpsf = (pts[1][0] - pts[0][0]) / max(pts[1][1] - pts[0][1], 1e-12)
    res, coef = model.residual(a0, R, model.op_bins, yb, wb, pr)
    # noise from the pixel scatter about the model within each group (radial misfit cancels)
    e = model.values - model.pixel_model(a0, R, coef)
    eg = np.bincount(model.group, e, minlength=len(model.counts)) / model.counts
    dof_in = len(e) - len(model.counts)
    sigma2 = float(((e - eg[model.group]) ** 2).sum() / max(dof_in, 1)) if dof_in > 10 else float((e * e).mean())
    sigma2 = max(sigma2, 1e-300)
    p = coef.size + cell.x.size + int(psf_est)
    chi2_red = float((res * res).sum() / sigma2 / max(model.n_bins_used - p, 1))
    if psf_est:
        # the PSF profile is in units of the model-free pixel scatter about the radial group
        # means, which also holds the pattern's variation across a bin (large at coarse
        # pixels: bins px/4 wide); the noise is sigma2, the scatter about the model (their
        # ratio measured 0.2 to 1, median 0.75-0.8: the PSF's +-1 sd covered 72-78 % of the truth)
        psf_err *= math.sqrt(sigma2 / _noise_var(model))
        # like the a0 covariance, the PSF's error is inflated by a poor fit
        psf_err *= math.sqrt(max(1.0, chi2_red))
    try:
        cov = np.linalg.inv(0.5 * cell.hess) * sigma2 * max(1.0, chi2_red)
    except np.linalg.LinAlgError:
        cov = np.full((cell.x.size, cell.x.size), np.inf)
    # the best other fringe: lowest local minimum of the a0 profile away from the optimum
    prof = chi2.min(axis=0)
    mins = _local_minima(prof)
    r1 = float(first_ring_radius_um(R, model.optics))
    far = mins[np.abs(grid[mins] - a0) > 0.15 * r1]
    scale = sigma2 * max(1.0, chi2_red)
    d_other = float((prof[far].min() - prof.min()) / scale) if len(far) else float("inf")
    # sector bootstrap: a0 of each sector (R fixed) on one local grid shared by the sectors
    sectors = []
    if model.n_sectors > 1:
        loc = np.linspace(max(a0 - 0.1 * r1, 1e-3), a0 + 0.1 * r1, 13)
        F = model.fine_basis(loc, R)
        n_a, n_r, n_p = F.shape
        G = (model.op_groups @ F.transpose(1, 0, 2).reshape(n_r, n_a * n_p)).reshape(-1, n_a, n_p).transpose(1, 0, 2)
        for s in range(model.n_sectors):
            rows = np.flatnonzero(model.group_sector == s)
            if len(rows) < 3 * p:
                continue
            c2s, _ = model.profiled_chi2(G[:, rows], model.y_group[rows], model.counts[rows], pr)
            k = int(np.clip(np.argmin(c2s), 1, n_a - 2))
            c2, c1 = _parabola(loc[k - 1 : k + 2], c2s[k - 1 : k + 2])
            sectors.append(float(np.clip(-c1 / (2 * c2), loc[k - 1], loc[k + 1])) if c2 > 0 else float(loc[k]))
    a0_zone = _zone_discrepancy(model, a0, R, r1, coef)
    amp = float(np.hypot(coef[1], coef[2]))
    return FitResult(a0, R, cov, coef, chi2_red, math.sqrt(sigma2), grid, prof, d_other, np.array(sectors),
                     amp / math.sqrt(sigma2), psf, psf_err, psf_est, da0_dpsf, psf_prof, psf_bound,
                     a0_zone_err_um=a0_zone)



def _zone_discrepancy(model: ForwardModel, a0_um: float, R_um: float, r1_um: float, coef) -> float:
    """Half the difference of a0 fitted to the inner and to the outer radial zone [um], beyond noise.

    Inner zone: the contact and its first fringe (gap below one fringe period); outer zone:
    the higher orders. A right model gives the same a0 from both (within noise); an
    approximate one (optics, aperture, gap) does not: this is the model part of the a0
    uncertainty, measured on the contact itself. 0 when a zone has too few bins.
    """
    r_b = model.P_bins @ model.r_um
    h = gap_um(r_b, a0_um, R_um, model.gap)
    inner = h < model.optics.wavelength_um / (2 * model.optics.n_medium)
    p = 1 + 2 * model.harmonics
    loc = np.linspace(max(a0_um - 0.1 * r1_um, 1e-3), a0_um + 0.1 * r1_um, 17)
    A = model.design(loc, R_um, model.op_bins)
    noise = _noise_var(model)
    out, var = [], []
    for rows in (np.flatnonzero(inner), np.flatnonzero(~inner)):
        if len(rows) < 3 * p:
            return 0.0
        # the fringe amplitudes and phase of the full fit, only a0 free: a zone alone cannot
        # tell a0 from the fringe phase
        r = model.y_bins[rows][None, :] - A[:, rows] @ coef
        c2s = (r * r * model.counts_bins[rows][None, :]).sum(axis=1)
        k = int(np.clip(np.argmin(c2s), 1, len(loc) - 2))
        c2, c1 = _parabola(loc[k - 1 : k + 2], c2s[k - 1 : k + 2])
        if not c2 > 0:
            return 0.0
        out.append(float(np.clip(-c1 / (2 * c2), loc[k - 1], loc[k + 1])))
        var.append(noise / c2)  # chi2 = c2 (a - a*)^2 + ...: var(a*) = noise / c2
    # the noise of the two zone fits explains part of their difference; the rest is the model's
    return 0.5 * math.sqrt(max((out[0] - out[1]) ** 2 - var[0] - var[1], 0.0))
