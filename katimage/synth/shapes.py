"""Particle shapes and their exact rasterisation (per-pixel area coverage).

A particle is a star-shaped outline around its reference centre ``(y_px, x_px)``:

    r(theta) = r0 * e(theta - angle) * (1 + Re sum_k c_k exp(i k theta)),

with ``e`` the unit-area ellipse of axis ratio ``aspect`` (semi-axes sqrt(aspect) and
1/sqrt(aspect)) and ``c_k`` the complex roughness harmonics. ``r0`` is chosen so that
the drawn area is exactly pi d^2 / 4: ``d_px`` is always the *area-equivalent* diameter
of the drawn outline (the truth a particle sizer should find).

Coverage is exact where it can be and adaptively supersampled elsewhere:

- circles (aspect 1, no harmonics): analytic area of the disc inside every pixel,
  from the closed-form area of a disc inside a quadrant, combined at pixel corners;
- other outlines: pixels whose centre is provably inside (outside) are 1 (0); only the
  boundary pixels are supersampled on an ``n x n`` grid.

Every particle is rendered in its own window. Pixel ``(i, j)`` covers
``[i, i+1) x [j, j+1)`` in px (its centre is at ``i + 0.5``, as in ImageJ).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["ParticleSet", "rasterize", "disc_coverage", "random_harmonics"]

#: Angular grid used for the area normalisation, bounds and centroids (spectrally exact
#: for the smooth periodic outlines used here).
_N_THETA = 512
_THETA = np.linspace(0.0, 2.0 * np.pi, _N_THETA, endpoint=False)


@dataclass
class ParticleSet:
    """Particles in pixel units (one row per particle).

    Attributes
    ----------
    y_px, x_px : (n,) ndarray
        Reference centres [px] (continuous coordinates, pixel i spans [i, i+1)).
    d_px : (n,) ndarray
        Area-equivalent diameters [px] of the drawn outlines.
    aspect : (n,) ndarray
        Ellipse axis ratio (major / minor) >= 1; 1 for a circle.
    angle_rad : (n,) ndarray
        Orientation of the major axis [rad], from the x axis towards +y.
    harm_c : (n, K) complex ndarray
        Roughness harmonics ``c_k`` (relative radius modulation).
    harm_k : (K,) int ndarray
        Their orders ``k`` (>= 2, so the centre is not shifted to first order).
    """

    y_px: np.ndarray
    x_px: np.ndarray
    d_px: np.ndarray
    aspect: np.ndarray | None = None
    angle_rad: np.ndarray | None = None
    harm_c: np.ndarray | None = None
    harm_k: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    def __post_init__(self) -> None:
        self.d_px = np.asarray(self.d_px, dtype=np.float64).reshape(-1)
        n = self.d_px.size
        self.y_px = np.broadcast_to(np.asarray(self.y_px, dtype=np.float64), (n,)).copy()
        self.x_px = np.broadcast_to(np.asarray(self.x_px, dtype=np.float64), (n,)).copy()
        self.aspect = np.ones(n) if self.aspect is None else np.asarray(self.aspect, dtype=np.float64).reshape(n)
        self.angle_rad = np.zeros(n) if self.angle_rad is None else np.asarray(self.angle_rad, dtype=np.float64).reshape(n)
        self.harm_k = np.asarray(self.harm_k, dtype=np.int64).reshape(-1)
        if self.harm_c is None:
            self.harm_c = np.zeros((n, self.harm_k.size), dtype=np.complex128)
        self.harm_c = np.asarray(self.harm_c, dtype=np.complex128).reshape(n, self.harm_k.size)
        if np.any(~np.isfinite(self.d_px)) or np.any(self.d_px <= 0):
            raise ValueError("particle diameters must be finite and > 0")
        if np.any(self.aspect < 1.0):
            raise ValueError("particle aspect ratios must be >= 1")

    def __len__(self) -> int:
        return self.d_px.size

    def take(self, idx) -> "ParticleSet":
        """The particles at ``idx`` (indices or boolean mask)."""
        idx = np.asarray(idx)
        return ParticleSet(self.y_px[idx], self.x_px[idx], self.d_px[idx], self.aspect[idx],
                           self.angle_rad[idx], self.harm_c[idx], self.harm_k)

    def moved(self, y_px, x_px) -> "ParticleSet":
        """The same particles at new reference centres."""
        return replace(self, y_px=np.asarray(y_px, float), x_px=np.asarray(x_px, float))

    @staticmethod
    def concat(sets: list["ParticleSet"]) -> "ParticleSet":
        """Stack particle sets (harmonic orders are merged, missing ones are zero)."""
        ks = np.unique(np.concatenate([s.harm_k for s in sets])) if sets else np.zeros(0, np.int64)
        cs = []
        for s in sets:
            c = np.zeros((len(s), ks.size), dtype=np.complex128)
            c[:, np.searchsorted(ks, s.harm_k)] = s.harm_c
            cs.append(c)
        cat = lambda name: np.concatenate([getattr(s, name) for s in sets]) if sets else np.zeros(0)  # noqa: E731
        return ParticleSet(cat("y_px"), cat("x_px"), cat("d_px"), cat("aspect"), cat("angle_rad"),
                           np.concatenate(cs) if cs else np.zeros((0, ks.size)), ks)

    # outline ----------------------------------------------------------------
    @property
    def is_round(self) -> np.ndarray:
        """(n,) bool: exact circles (analytic coverage)."""
        return (self.aspect == 1.0) & ~np.any(self.harm_c != 0, axis=1)

    def unit_profile(self, theta: np.ndarray, i: int | None = None) -> np.ndarray:
        """Outline r(theta) / r0.

        With ``i`` (a particle index): ``theta`` of any shape, same-shaped result. Without:
        ``theta`` of shape (M,) and an (n, M) result for all particles.
        """
        return self.profile_z(np.exp(1j * np.asarray(theta, dtype=np.float64)), i)

    def profile_z(self, z: np.ndarray, i: int | None = None) -> np.ndarray:
        """Outline r / r0 in the directions of the unit complex numbers ``z = exp(i theta)``.

        No trigonometric function is evaluated: the ellipse uses the rotated direction
        cosines and the harmonics the powers z^k (the inner loop of the rasteriser).
        """
        if i is None:
            aspect, c = self.aspect[:, None], self.harm_c.T[:, :, None]
            rot = np.exp(-1j * self.angle_rad)[:, None]
        else:
            aspect, c = self.aspect[i], self.harm_c[i]
            rot = np.exp(-1j * self.angle_rad[i])
        w = z * rot
        e = 1.0 / np.sqrt(w.real**2 / aspect + w.imag**2 * aspect)
        if self.harm_k.size:
            mod = np.zeros(np.broadcast_shapes(np.shape(z), np.shape(e)))
            zk, k_prev = np.ones_like(z), 0
            for j, k in enumerate(self.harm_k):
                zk = zk * z ** int(k - k_prev) if k - k_prev > 1 else zk * z
                k_prev = k
                mod += (c[j] * zk).real
            e = e * (1.0 + mod)
        return e

    def _grid(self) -> np.ndarray:
        return self.unit_profile(_THETA)  # (n, M)

    @property
    def r0_px(self) -> np.ndarray:
        """(n,) scale of the outline such that its area is pi d^2 / 4."""
        s = self._grid()
        return 0.5 * self.d_px / np.sqrt(np.mean(s**2, axis=1))

    @property
    def bound_px(self) -> np.ndarray:
        """(n,) radius of a circle around the reference centre that contains the outline."""
        r = self.r0_px[:, None] * self._grid()
        # the grid maximum plus the largest change between grid nodes
        return r.max(axis=1) + np.abs(np.diff(r, axis=1, append=r[:, :1])).max(axis=1)

    def centroid_px(self) -> tuple[np.ndarray, np.ndarray]:
        """(n,) area centroids (y, x) [px] of the drawn outlines."""
        r = self.r0_px[:, None] * self._grid()
        area = 0.5 * np.mean(r**2, axis=1) * 2 * np.pi
        dy = np.mean(r**3 / 3.0 * np.sin(_THETA), axis=1) * 2 * np.pi / area
        dx = np.mean(r**3 / 3.0 * np.cos(_THETA), axis=1) * 2 * np.pi / area
        return self.y_px + dy, self.x_px + dx


def random_harmonics(n: int, rms: float, orders, slope: float, rng: np.random.Generator) -> np.ndarray:
    """(n, K) complex roughness harmonics with random phases and a k^-slope spectrum.

    The relative rms radius deviation of each outline is exactly ``rms``
    (rms = sqrt(sum |c_k|^2 / 2)).
    """
    k = np.asarray(orders, dtype=np.float64)
    amp = k**-slope * np.abs(rng.normal(1.0, 0.3, size=(n, k.size)))
    amp *= rms * np.sqrt(2.0) / np.sqrt(np.sum(amp**2, axis=1, keepdims=True))
    return amp * np.exp(2j * np.pi * rng.random((n, k.size)))


def _quadrant_area(a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Area of the disc of radius r (at the origin) inside [0, a] x [0, b], a, b >= 0."""
    a = np.minimum(a, r)
    b = np.minimum(b, r)
    xc = np.sqrt(np.maximum(r * r - b * b, 0.0))
    m = np.minimum(a, xc)

    def prim(x):  # integral of sqrt(r^2 - x^2)
        return 0.5 * (x * np.sqrt(np.maximum(r * r - x * x, 0.0)) + r * r * np.arcsin(np.clip(x / r, -1.0, 1.0)))

    return b * m + prim(a) - prim(m)


def disc_coverage(yc: float, xc: float, r: float, y0: int, x0: int, h: int, w: int) -> np.ndarray:
    """Exact area of a disc inside each pixel of the window ``[y0, y0+h) x [x0, x0+w)``.

    Parameters
    ----------
    yc, xc, r : float
        Disc centre and radius [px].
    y0, x0, h, w : int
        Window origin and size [px].

    Returns
    -------
    (h, w) ndarray
        Covered fraction of each pixel, in [0, 1].
    """
    Y = (np.arange(y0, y0 + h + 1) - yc)[:, None]
    X = (np.arange(x0, x0 + w + 1) - xc)[None, :]
    F = np.sign(Y) * np.sign(X) * _quadrant_area(np.abs(X), np.abs(Y), r)
    cov = np.clip(F[1:, 1:] - F[:-1, 1:] - F[1:, :-1] + F[:-1, :-1], 0.0, 1.0)
    # exact 1 inside and 0 outside (no rounding residue of the corner differences)
    far_y = np.maximum(Y[:-1] ** 2, Y[1:] ** 2)
    far_x = np.maximum(X[:, :-1] ** 2, X[:, 1:] ** 2)
    near_y = np.where(Y[:-1] * Y[1:] <= 0, 0.0, np.minimum(Y[:-1] ** 2, Y[1:] ** 2))
    near_x = np.where(X[:, :-1] * X[:, 1:] <= 0, 0.0, np.minimum(X[:, :-1] ** 2, X[:, 1:] ** 2))
    cov[far_y + far_x <= r * r] = 1.0
    cov[near_y + near_x >= r * r] = 0.0
    return cov


def _unit(dx: np.ndarray, dy: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """exp(i theta) of the points (dx, dy) at distance rho (1 at the centre)."""
    safe = np.where(rho > 0, rho, 1.0)
    return np.where(rho > 0, (dx + 1j * dy) / safe, 1.0 + 0j)


def _outline_coverage(ps: ParticleSet, i: int, r0: float, y0: int, x0: int, h: int, w: int, n_ss: int) -> np.ndarray:
    """Adaptively supersampled coverage of outline ``i`` in a window."""
    yy = np.arange(y0, y0 + h) + 0.5 - ps.y_px[i]
    xx = np.arange(x0, x0 + w) + 0.5 - ps.x_px[i]
    dy, dx = np.meshgrid(yy, xx, indexing="ij")
    rho = np.hypot(dy, dx)
    r = r0 * ps.profile_z(_unit(dx, dy, rho), i)
    rg = r0 * ps.unit_profile(_THETA, i)
    slope = np.abs(np.gradient(np.concatenate([rg[-2:], rg, rg[:2]]), _THETA[1]))[2:-2].max()
    # a pixel is entirely on one side when its centre is farther from the outline than
    # its half-diagonal can reach (in rho and, through the slope, in r(theta))
    margin = np.sqrt(0.5) * (1.0 + 1.05 * slope / np.maximum(rho, 1e-9)) + 1e-9
    cov = (rho < r).astype(np.float64)
    edge = np.abs(rho - r) <= margin
    if np.any(edge):
        off = (np.arange(n_ss) + 0.5) / n_ss - 0.5
        sy, sx = np.meshgrid(off, off, indexing="ij")
        py = dy[edge][:, None] + sy.reshape(1, -1)
        px = dx[edge][:, None] + sx.reshape(1, -1)
        prho = np.hypot(py, px)
        pr = r0 * ps.profile_z(_unit(px, py, prho), i)
        cov[edge] = np.mean(prho < pr, axis=1)
    return cov


def rasterize(ps: ParticleSet, shape_px: tuple[int, int], *, supersample: int = 16):
    """Coverage map of a particle set.

    Parameters
    ----------
    ps : ParticleSet
    shape_px : (int, int)
        Image height and width [px].
    supersample : int, optional
        Sub-pixel grid (per axis) of the boundary pixels of non-circular outlines.

    Returns
    -------
    coverage : (M, N) ndarray
        Covered fraction of every pixel (particles do not overlap; touching ones add).
    area_in_frame_px : (n,) ndarray
        Each particle's coverage sum inside the frame [px^2].
    edge : (n,) bool ndarray
        The particle is cut by the frame (part of its drawn area lies outside).
    """
    H, W = int(shape_px[0]), int(shape_px[1])
    cov = np.zeros((H, W), dtype=np.float64)
    n = len(ps)
    inside = np.zeros(n)
    edge = np.zeros(n, dtype=bool)
    if n == 0:
        return cov, inside, edge
    r0 = ps.r0_px
    bound = ps.bound_px
    rnd = ps.is_round
    for i in range(n):
        y0 = int(np.floor(ps.y_px[i] - bound[i])) - 1
        x0 = int(np.floor(ps.x_px[i] - bound[i])) - 1
        y1 = int(np.ceil(ps.y_px[i] + bound[i])) + 1
        x1 = int(np.ceil(ps.x_px[i] + bound[i])) + 1
        if y1 <= 0 or x1 <= 0 or y0 >= H or x0 >= W:
            edge[i] = True
            continue
        h, w = y1 - y0, x1 - x0
        if rnd[i]:
            c = disc_coverage(ps.y_px[i], ps.x_px[i], 0.5 * ps.d_px[i], y0, x0, h, w)
        else:
            c = _outline_coverage(ps, i, r0[i], y0, x0, h, w, supersample)
        cy0, cx0 = max(y0, 0), max(x0, 0)
        cy1, cx1 = min(y1, H), min(x1, W)
        part = c[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0]
        cov[cy0:cy1, cx0:cx1] += part
        inside[i] = part.sum()
        edge[i] = (cy0, cx0, cy1, cx1) != (y0, x0, y1, x1) and inside[i] < c.sum() - 1e-9
    np.minimum(cov, 1.0, out=cov)
    return cov, inside, edge
