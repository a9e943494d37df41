"""Independent truth renderer of RICM contact images (numpy/scipy only).

Shares NOTHING with ``katimage.ricm`` or ``katimage.synth``: the gap, the reflectance,
the aperture average, the PSF and the pixel binning are written out again here, in a
different way (trackpy's ``artificial`` style), so that tests and benchmarks check the
estimator against physics rather than against its own forward model.

Differences from the forward model of ``jkr_fit`` (on purpose -- they are physics the
model simplifies):

- the field is rendered on a 2-D supersampled grid, not on a radial grid;
- the illumination cone is integrated by Gauss-Legendre quadrature in the angle theta
  (uniform radiance, weight sin theta), with the s- and p-polarised Fresnel coefficients
  of each angle (the model uses the normal-incidence coefficients);
- the PSF is a 2-D convolution (FFT) of the supersampled field with a sampled Gaussian,
  before the pixel binning;
- noise: Poisson photon noise, Gaussian read noise, an offset, 12-bit quantisation and a
  faint illumination gradient;
- the 316L index is not the one katimage assumes (a user knows "316L", not its index).

Layers seen from below: substrate n0, gap n1, sphere n2 (complex for a metal).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import fftconvolve

__all__ = ["SPHERES", "reflectance_table", "jkr_gap", "render_contact", "random_contact"]

#: Sphere indices of the truth (316L: inside the 2.4-3.0 + 3.3-4.0i range, not katimage's value).
SPHERES = {"glass": 1.51 + 0j, "316L": 2.55 + 3.45j}


def _cos_t(n_i, sin_i, n_t):
    """cos of the refraction angle in medium n_t (complex branch with Im >= 0)."""
    s = n_i * sin_i / n_t
    c = np.sqrt(1 - s * s + 0j)
    return np.where(c.imag < 0, -c, c)


def reflectance_table(h_um, *, n0, n1, n2, wavelength_um, ina, n_theta=32):
    """Unpolarised Airy reflectance of substrate/gap/sphere, averaged over the illumination cone.

    Parameters
    ----------
    h_um : (n,) ndarray
        Gap thickness [um].
    n0, n1 : float
        Substrate and gap indices.
    n2 : complex
        Sphere index.
    wavelength_um : float
    ina : float
        Illumination NA, n1 sin(alpha) (alpha: half-angle in the gap medium).
    n_theta : int
        Gauss-Legendre nodes in theta over [0, alpha].

    Returns
    -------
    (n,) ndarray
    """
    h = np.asarray(h_um, float)
    alpha = math.asin(ina / n1)
    x, w = np.polynomial.legendre.leggauss(n_theta)
    th = (x + 1) * alpha / 2
    w = w * np.sin(th)
    w = w / w.sum()
    s1 = np.sin(th)
    c1 = np.cos(th)
    c0 = _cos_t(n1, s1, n0)
    c2 = _cos_t(n1, s1, n2)
    out = np.zeros(h.shape)
    for j in range(n_theta):
        rs01 = (n0 * c0[j] - n1 * c1[j]) / (n0 * c0[j] + n1 * c1[j])
        rs12 = (n1 * c1[j] - n2 * c2[j]) / (n1 * c1[j] + n2 * c2[j])
        rp01 = (n1 * c0[j] - n0 * c1[j]) / (n1 * c0[j] + n0 * c1[j])
        rp12 = (n2 * c1[j] - n1 * c2[j]) / (n2 * c1[j] + n1 * c2[j])
        ph = np.exp(4j * math.pi * n1 * h * c1[j] / wavelength_um)
        Rs = (rs01 + rs12 * ph) / (1 + rs01 * rs12 * ph)
        Rp = (rp01 + rp12 * ph) / (1 + rp01 * rp12 * ph)
        out += w[j] * 0.5 * (np.abs(Rs) ** 2 + np.abs(Rp) ** 2)
    return out


def jkr_gap(r_um, a0_um, R_um):
    """JKR zero-load gap h0(r) (KAT-method.md): 0 inside a0, neck with a vertical tangent outside."""
    r = np.asarray(r_um, float)
    m = np.maximum(r / a0_um, 1.0)
    h = (a0_um**2 / (math.pi * R_um)) * (np.sqrt(m * m - 1) + (m * m - 2.0 / 3.0) * np.arccos(1.0 / m))
    return np.where(r > a0_um, h, 0.0)


def render_contact(px_um, a0_um, R_um, psf_sigma_um, *, sphere="glass", n_substrate=1.52, n_medium=1.0,
                   wavelength_um=0.546, ina=0.5, centre_frac=(0.0, 0.0), field_um=None, pitch_um=0.025,
                   photons=3000.0, read_noise_e=3.0, offset_adu=100.0, gain_e_adu=1.0, bits=12,
                   gradient=0.01, seed=0):
    """One RICM contact image with its truth.

    Parameters
    ----------
    px_um : float
        Pixel size [um/px].
    a0_um, R_um : float
        Contact radius and sphere radius [um].
    psf_sigma_um : float
        Gaussian PSF sigma of the optics [um] (0: none).
    sphere : {"glass", "316L"} or complex
    n_substrate, n_medium, wavelength_um, ina : float
    centre_frac : (float, float)
        Sub-pixel offset of the centre from the central pixel's centre, in px (-0.5..0.5).
    field_um : float, optional
        Side of the square field [um]; default: out to a gap of about 1.6 um plus margin.
    pitch_um : float
        Supersampling pitch at most this [um] (an integer number of samples per pixel).
    photons : float
        Photo-electrons of the brightest pixel (below the 12-bit full scale: no clipping).
    read_noise_e, offset_adu, gain_e_adu : float
    bits : int
        Quantisation (output uint16, clipped at 2**bits - 1).
    gradient : float
        Relative illumination change across the field (linear, random direction).
    seed : int

    Returns
    -------
    image : (N, N) uint16 ndarray
    truth : dict
        ``y_px, x_px`` (centre, array-index convention), ``a0_um, R_um, psf_sigma_um, px_um``,
        ``n_sphere``.
    """
    rng = np.random.default_rng(seed)
    n2 = SPHERES[sphere] if isinstance(sphere, str) else complex(sphere)
    if field_um is None:
        field_um = 2 * (math.sqrt(2 * R_um * 1.6 + 8.0**2) + 3.0)
    n_px = int(math.ceil(field_um / px_um)) | 1  # odd: a central pixel
    s = max(1, int(math.ceil(px_um / pitch_um)))
    s += (s + 1) % 2  # odd supersampling: sample centres symmetric in each pixel
    fine = px_um / s
    pad = int(math.ceil(5 * psf_sigma_um / fine)) if psf_sigma_um > 0 else 0
    n_f = n_px * s + 2 * pad
    c_px = (n_px - 1) / 2 + np.asarray(centre_frac, float)
    # fine sample k of pixel i sits at i - 0.5 + (k + 0.5) / s  (pixel i covers [i - 0.5, i + 0.5])
    coord = (np.arange(n_f) - pad + 0.5) / s - 0.5
    dy = (coord - c_px[0]) * px_um
    dx = (coord - c_px[1]) * px_um
    r = np.sqrt(dy[:, None] ** 2 + dx[None, :] ** 2)
    h = jkr_gap(r, a0_um, R_um)
    h_tab = np.arange(0.0, float(h.max()) + 1e-3, 5e-4)
    I_tab = reflectance_table(h_tab, n0=n_substrate, n1=n_medium, n2=n2, wavelength_um=wavelength_um, ina=ina)
    field = np.interp(h, h_tab, I_tab)
    if psf_sigma_um > 0:
        k = np.arange(-pad, pad + 1) * fine
        g = np.exp(-0.5 * (k / psf_sigma_um) ** 2)
        kern = np.outer(g, g)
        kern /= kern.sum()
        field = fftconvolve(np.pad(field, pad, mode="reflect"), kern, mode="same")[pad:-pad, pad:-pad]
    if pad:
        field = field[pad:-pad, pad:-pad]
    img = field.reshape(n_px, s, n_px, s).mean(axis=(1, 3))
    ang = rng.uniform(0, 2 * np.pi)
    yy, xx = np.mgrid[0:n_px, 0:n_px] / max(n_px - 1, 1) - 0.5
    illum = 1 + gradient * (np.cos(ang) * yy + np.sin(ang) * xx)
    e = rng.poisson(photons * illum * img / img.max()) + rng.normal(0.0, read_noise_e, img.shape)
    adu = np.clip(np.round(e / gain_e_adu + offset_adu), 0, 2**bits - 1)
    truth = {"y_px": float(c_px[0]), "x_px": float(c_px[1]), "a0_um": float(a0_um), "R_um": float(R_um),
             "psf_sigma_um": float(psf_sigma_um), "px_um": float(px_um), "n_sphere": n2}
    return adu.astype(np.uint16), truth


def random_contact(rng, *, px_um, a0_um=(1.5, 6.0), R_um=(15.0, 35.0), psf_um=(0.15, 0.5), sphere="glass", **kw):
    """A contact with a0, R, PSF and the sub-pixel centre drawn uniformly from the ranges."""
    a0 = float(rng.uniform(*a0_um)) if np.ndim(a0_um) else float(a0_um)
    R = float(rng.uniform(*R_um)) if np.ndim(R_um) else float(R_um)
    psf = float(rng.uniform(*psf_um)) if np.ndim(psf_um) else float(psf_um)
    off = tuple(rng.uniform(-0.5, 0.5, 2))
    n_sub = {"n_substrate": 1.54} if sphere == "316L" else {}
    return render_contact(px_um, a0, R, psf, sphere=sphere, centre_frac=off, seed=int(rng.integers(2**31)),
                          **{**n_sub, **kw})
