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
first, then bounded least squares inside the best grid cell.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import least_squares, minimize_scalar

from katimage.ricm.edge import ContactData
from katimage.ricm.optics import first_ring_radius_um, fringe_basis, gap_um
from katimage.ricm.profile import radial_bins, sector_index
from katimage.ricm.radial import binned_pixel_operator, gaussian_blur_operator, n_sub_for, pixel_average

__all__ = ["ForwardModel", "FitResult", "fit_profile"]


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
    """

    def __init__(self, data: ContactData, *, harmonics: int, gap: str, psf_sigma_um: float,
                 dr_um: float, sub_um: float, bin_um: float, n_sectors: int):
        self.data, self.harmonics, self.gap = data, harmonics, gap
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
        reach = data.r_max_um + 0.75 * data.px_um + 6 * psf_sigma_um + 4 * dr_um
        self.n_r = int(math.ceil(reach / dr_um)) + 2
        self.r_um = np.arange(self.n_r) * dr_um
        op = binned_pixel_operator(self.dy, self.dx, self.group, len(keep), data.px_um, dr_um, self.n_r, self.n_sub,
                                   sparse_out=True)
        self.blur = gaussian_blur_operator(self.n_r, dr_um, psf_sigma_um)
        # groups -> blurred fine grid, sparse (each group reaches a band of the grid): one
        # sparse product instead of a dense (n_groups x n_r) x (n_r x n_r) one
        self.op_groups = (op @ self.blur).tocsr()
        # whole-window bins: count-weighted means of the sector groups
        ub, inv = np.unique(self.group_bin, return_inverse=True)
        self.n_bins_used = len(ub)
        S = sparse.csr_matrix((self.counts, (inv, np.arange(len(keep)))), shape=(len(ub), len(keep)))
        self.counts_bins = np.bincount(inv, self.counts, minlength=len(ub))
        self.op_bins = np.ascontiguousarray((S @ self.op_groups).toarray() / self.counts_bins[:, None])
        self.y_bins = np.bincount(inv, self.counts * self.y_group, minlength=len(ub)) / self.counts_bins
        self.prior = self.coef_prior()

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
        return fringe_basis(h, self.optics, self.harmonics)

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
        chi2 = (w * yc * yc).sum() - np.einsum("ap,ap->a", b, c)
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


def fit_profile(model: ForwardModel, *, R_um: float | None, fit_R: bool, a0_lo_um: float, a0_hi_um: float,
                step_um: float, R_range_um: tuple[float, float] = (5.0, 100.0), n_R: int = 9,
                a0_start_um: float | None = None) -> FitResult:
    """Global grid search over a0 (and R), then bounded least squares.

    ``a0_start_um`` is accepted only to show it does not matter: the grid search is
    global and the start never seeds the local optimiser.
    """
    del a0_start_um  # never used as a seed (see the module notes)
    grid = np.arange(a0_lo_um, a0_hi_um + 0.5 * step_um, step_um)
    if fit_R:
        lo, hi = (R_um * 0.6, R_um * 1.6) if R_um else R_range_um
        R_grid = np.geomspace(lo, hi, n_R)
    else:
        R_grid = np.array([R_um], float)
    yb, wb, pr = model.y_bins, model.counts_bins, model.prior
    chi2 = np.empty((len(R_grid), len(grid)))
    for k, R in enumerate(R_grid):
        chi2[k], _ = model.profiled_chi2(model.design(grid, R, model.op_bins), yb, wb, pr)
    kR, ka = np.unravel_index(np.argmin(chi2), chi2.shape)
    a_lo, a_hi = grid[max(ka - 1, 0)], grid[min(ka + 1, len(grid) - 1)]
    if fit_R:
        R_lo, R_hi = R_grid[max(kR - 1, 0)], R_grid[min(kR + 1, len(R_grid) - 1)]
        x0 = np.array([grid[ka], R_grid[kR]])
        lsq = least_squares(lambda t: model.residual(t[0], t[1], model.op_bins, yb, wb, pr)[0], x0,
                            bounds=([a_lo, R_lo], [a_hi, R_hi]), x_scale=[step_um, R_grid[kR] * 0.05],
                            diff_step=1e-5)
        a0, R = float(lsq.x[0]), float(lsq.x[1])
    else:
        R = float(R_grid[0])
        x0 = np.array([grid[ka]])
        lsq = least_squares(lambda t: model.residual(t[0], R, model.op_bins, yb, wb, pr)[0], x0,
                            bounds=([a_lo], [a_hi]), x_scale=[step_um], diff_step=1e-5)
        a0 = float(lsq.x[0])
    res, coef = model.residual(a0, R, model.op_bins, yb, wb, pr)
    # noise from the pixel scatter about the model within each group (radial misfit cancels)
    e = model.values - model.pixel_model(a0, R, coef)
    eg = np.bincount(model.group, e, minlength=len(model.counts)) / model.counts
    dof_in = len(e) - len(model.counts)
    sigma2 = float(((e - eg[model.group]) ** 2).sum() / max(dof_in, 1)) if dof_in > 10 else float((e * e).mean())
    sigma2 = max(sigma2, 1e-300)
    p = coef.size + lsq.x.size
    chi2_red = float((res * res).sum() / sigma2 / max(model.n_bins_used - p, 1))
    J = lsq.jac
    try:
        cov = np.linalg.inv(J.T @ J) * sigma2 * max(1.0, chi2_red)
    except np.linalg.LinAlgError:
        cov = np.full((lsq.x.size, lsq.x.size), np.inf)
    # the best other fringe: lowest local minimum of the a0 profile away from the optimum
    prof = chi2.min(axis=0)
    mins = _local_minima(prof)
    r1 = float(first_ring_radius_um(R, model.optics))
    far = mins[np.abs(grid[mins] - a0) > 0.15 * r1]
    scale = sigma2 * max(1.0, chi2_red)
    d_other = float((prof[far].min() - prof.min()) / scale) if len(far) else float("inf")
    # sector bootstrap: a0 of each sector (R fixed), refined near the optimum
    sectors = []
    if model.n_sectors > 1:
        for s in range(model.n_sectors):
            rows = np.flatnonzero(model.group_sector == s)
            if len(rows) < 3 * p:
                continue
            op, y, w = model.op_groups[rows], model.y_group[rows], model.counts[rows]
            r = minimize_scalar(lambda a: float((model.residual(a, R, op, y, w, pr)[0] ** 2).sum()),
                                bounds=(max(a0 - 0.15 * r1, 1e-3), a0 + 0.15 * r1), method="bounded",
                                options={"xatol": 1e-4 * a0})
            sectors.append(float(r.x))
    amp = float(np.hypot(coef[1], coef[2]))
    return FitResult(a0, R, cov, coef, chi2_red, math.sqrt(sigma2), grid, prof, d_other, np.array(sectors),
                     amp / math.sqrt(sigma2))
