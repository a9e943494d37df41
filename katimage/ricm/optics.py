"""RICM optics of a sphere resting on a flat: gap h0(r), reflectance, fringe fading.

This is the ONE optics module of katimage: the synthetic renderer
(:mod:`katimage.synth.ricm`) and the forward model of the ``jkr_fit`` edge method both
use it, so what is fitted is what is rendered. Lengths are in micrometres (image-side
quantities; the physics package works in SI).

Layers, seen from below: substrate ``n0`` (real), gap medium ``n1`` (real), sphere
``n2`` (real for a dielectric, complex ``n + i kappa`` for a metal).

Notes
-----
Reflectance with multiple reflections (Airy) at normal incidence::

    R(h) = (r01 + r12 e^{2 i beta}) / (1 + r01 r12 e^{2 i beta}),  beta = 2 pi n1 h / lambda

with ``r_ij = (n_i - n_j) / (n_i + n_j)`` and ``I = |R|^2``. The two-beam limit keeps
the first two reflected waves: ``I = I1 + I2 + 2 sqrt(I1 I2) cos(2 k h + phi)``,
``k = 2 pi n1 / lambda``, ``phi = arg(r01* r12)`` (pi for a glass sphere: the contact is
the dark zero-order fringe; about 200 deg for steel).

Finite illumination aperture (half-angle ``alpha`` in the medium, ``n1 sin alpha =
INA``): the round-trip phase is ``2 k h cos(theta)``; averaging over an illumination
cone of uniform radiance, i.e. uniform in ``u = cos(theta)`` on ``[cos alpha, 1]``, turns
each harmonic ``m`` of the (periodic in ``2 k h``) reflectance into::

    sinc(m y) cos(m psi + phi_m),  y = 2 k h sin^2(alpha/2),  psi = 2 k h (1 - sin^2(alpha/2))

so fringes fade with h and their period stretches by ``1 / (1 - sin^2(alpha/2))``
(air, INA 0.5: +7 %). With ``fresnel="normal"`` the angular dependence of the Fresnel
coefficients is neglected; ``fresnel="oblique"`` keeps it: each harmonic's amplitude
``c_m(u)`` (the Fourier coefficient of the unpolarised Airy reflectance with the s- and
p-coefficients of the angle ``theta``, ``u = cos theta``) weights the cone average, which
turns the real fade ``sinc(m y)`` into a complex envelope::

    E_m(h) = sum_u w(u) c_m(u) exp(2 i m k h (u - u_mid)) / sum_u w(u) c_m(u),  u_mid = 1 - sin^2(alpha/2)

(``E_m = sinc(m y)`` when ``c_m`` does not depend on the angle), tabulated in h.

Gap outside the contact, JKR at zero load (``m = r / a0 > 1``)::

    h0(r) = a0^2 / (pi R) [sqrt(m^2 - 1) + (m^2 - 2/3) arccos(1/m)],  h0 = 0 for r <= a0

(vertical-tangent neck at the edge). Hertz: ``(m^2 - 2)`` instead of ``(m^2 - 2/3)``;
rigid sphere: ``r^2 / (2 R)``.

References
----------
.. [1] J. Raedler, E. Sackmann, "Imaging optical thicknesses and separation distances
   of phospholipid vesicles at solid surfaces", J. Phys. II France 3 (1993) 727-748.
.. [2] L. Limozin, K. Sengupta, "Quantitative reflection interference contrast
   microscopy (RICM) in soft matter and cell adhesion", ChemPhysChem 10 (2009) 2752.
.. [3] K. L. Johnson, K. Kendall, A. D. Roberts, "Surface energy and the contact of
   elastic solids", Proc. R. Soc. Lond. A 324 (1971) 301-313.

Examples
--------
>>> from katimage.ricm.optics import Optics, first_ring_radius_um
>>> round(first_ring_radius_um(23.0, Optics()), 2)
2.5
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from katimage._validate import positive
from katimage.errors import ConfigError

__all__ = [
    "REFRACTIVE_INDEX",
    "GAPS",
    "Optics",
    "refractive_index",
    "fresnel_r",
    "first_ring_radius_um",
    "gap_um",
    "reflectance",
    "fringe_basis",
    "fringe_envelope",
    "FRESNEL",
    "n_harmonics",
]

#: Fresnel coefficients of the aperture average: at normal incidence, or of each angle (s and p).
FRESNEL = ("normal", "oblique")

#: Refractive indices at 546 nm (assumptions; a metal's is rough and should be fitted).
REFRACTIVE_INDEX: dict[str, complex] = {
    "air": 1.0,
    "water": 1.333,
    "borosilicate": 1.52,
    "glass": 1.52,
    "upvc": 1.54,
    "pvc": 1.54,
    "pet": 1.64,
    "316l": 2.7 + 3.7j,
    "steel": 2.7 + 3.7j,
}

#: Gap models of a sphere on a flat.
GAPS = ("jkr", "hertz", "rigid")


def refractive_index(name_or_value: Any) -> complex:
    """A refractive index from a material name (``"316L"``, ``"UPVC"``) or a number.

    Parameters
    ----------
    name_or_value : str or complex or float
        Name (case-insensitive, see :data:`REFRACTIVE_INDEX`), a number, or a string such
        as ``"2.7+3.7j"``.

    Returns
    -------
    complex
    """
    if isinstance(name_or_value, str):
        key = name_or_value.strip().lower()
        if key in REFRACTIVE_INDEX:
            return complex(REFRACTIVE_INDEX[key])
        try:
            return complex(key.replace("i", "j"))
        except ValueError:
            raise ConfigError(
                f"unknown refractive index {name_or_value!r}: give a number (1.52, 2.7+3.7j) "
                f"or one of {', '.join(REFRACTIVE_INDEX)}"
            ) from None
    try:
        value = complex(name_or_value)
    except (TypeError, ValueError):
        raise ConfigError(f"refractive index {name_or_value!r} is not a number") from None
    if not (math.isfinite(value.real) and math.isfinite(value.imag)) or value.real <= 0 or value.imag < 0:
        raise ConfigError(f"refractive index {name_or_value!r} must have a real part > 0 and an imaginary part >= 0")
    return value


@dataclass(frozen=True)
class Optics:
    """Optical parameters of an RICM contact image (documented defaults).

    Parameters
    ----------
    wavelength_um : float
        Vacuum wavelength [um]; default 0.546 (mercury green line).
    n_substrate : float
        Substrate index n0 (default 1.52, glass; UPVC 1.54, PET 1.64).
    n_medium : float
        Gap medium index n1 (default 1.0, air; water 1.333).
    n_sphere : complex
        Sphere index N2 (default 1.51, glass bead; 316L about 2.7 + 3.7i).
    ina : float
        Illumination numerical aperture INA = n1 sin(alpha) (default 0.5); 0 = plane wave.
    """

    wavelength_um: float = 0.546
    n_substrate: float = 1.52
    n_medium: float = 1.0
    n_sphere: complex = 1.51
    ina: float = 0.5

    def __post_init__(self) -> None:
        positive("wavelength_um", self.wavelength_um)
        positive("ina", self.ina, allow_zero=True)
        for name in ("n_substrate", "n_medium"):
            v = refractive_index(getattr(self, name))
            if v.imag != 0:
                raise ConfigError(f"Optics.{name} = {v!r} must be real (a transparent layer)")
            object.__setattr__(self, name, float(v.real))
        object.__setattr__(self, "n_sphere", refractive_index(self.n_sphere))
        if self.ina >= self.n_medium:
            raise ConfigError(
                f"Optics.ina = {self.ina} must be below the medium index {self.n_medium} (n1 sin alpha < n1)"
            )

    @property
    def k_per_um(self) -> float:
        """Wavenumber in the gap medium, k = 2 pi n1 / lambda [1/um]."""
        return 2 * math.pi * self.n_medium / self.wavelength_um

    @property
    def sin2_half_alpha(self) -> float:
        """sin^2(alpha / 2) of the illumination half-angle alpha in the medium."""
        alpha = math.asin(self.ina / self.n_medium)
        return math.sin(alpha / 2) ** 2

    @property
    def r01(self) -> complex:
        return fresnel_r(self.n_substrate, self.n_medium)

    @property
    def r12(self) -> complex:
        return fresnel_r(self.n_medium, self.n_sphere)

    def to_dict(self) -> dict[str, Any]:
        """JSON/TOML-ready parameters (a complex index as its string)."""
        d = asdict(self)
        n2 = complex(self.n_sphere)
        d["n_sphere"] = float(n2.real) if n2.imag == 0 else f"{n2.real:g}+{n2.imag:g}j"
        return d


def fresnel_r(n_i: complex, n_j: complex) -> complex:
    """Normal-incidence amplitude reflection coefficient r_ij = (n_i - n_j) / (n_i + n_j)."""
    return complex((n_i - n_j) / (n_i + n_j))


def first_ring_radius_um(R_um, optics: Optics):
    """Radius of the first bright ring of a rigid sphere, r1 = sqrt(R lambda / (2 n1)) [um]."""
    R = positive("R_um", R_um)
    return np.sqrt(R * optics.wavelength_um / (2 * optics.n_medium))


def gap_um(r_um, a0_um, R_um, model: str = "jkr") -> np.ndarray:
    """Gap h(r) [um] between a sphere of radius R and the flat, broadcasting r and a0.

    Parameters
    ----------
    r_um : array_like
        Distances from the contact centre [um].
    a0_um : array_like
        Contact radius [um] (ignored by ``"rigid"``); broadcast against ``r_um``.
    R_um : float or array_like
        Sphere radius [um].
    model : {"jkr", "hertz", "rigid"}
        JKR zero-load gap with its neck (default), Hertz gap, or rigid sphere r^2/(2R).

    Returns
    -------
    ndarray
        h >= 0 [um], broadcast shape of the inputs.
    """
    r = np.abs(np.asarray(r_um, dtype=np.float64))
    R = np.asarray(R_um, dtype=np.float64)
    if model == "rigid":
        return np.broadcast_to(r * r / (2 * R), np.broadcast_shapes(r.shape, np.shape(a0_um), R.shape)).copy()
    if model not in GAPS:
        raise ConfigError(f"gap model {model!r}: choose one of {', '.join(GAPS)}")
    a0 = np.asarray(a0_um, dtype=np.float64)
    c = 2.0 / 3.0 if model == "jkr" else 2.0
    m = np.maximum(r / np.maximum(a0, 1e-300), 1.0)
    h = a0 * a0 / (np.pi * R) * (np.sqrt(m * m - 1.0) + (m * m - c) * np.arccos(1.0 / m))
    return np.where(r <= a0, 0.0, h)


def n_harmonics(model: str) -> int:
    """Harmonics of the fringe series a reflectance model needs (two_beam 1, airy 3)."""
    if model == "two_beam":
        return 1
    if model == "airy":
        return 3
    raise ConfigError(f"reflectance model {model!r}: choose 'airy' or 'two_beam'")


def reflectance(h_um, optics: Optics, model: str = "airy", n_angles: int = 64) -> np.ndarray:
    """Reflected intensity |R|^2 of the layer stack at gap h, averaged over the aperture.

    Parameters
    ----------
    h_um : array_like
        Gap [um], >= 0.
    optics : Optics
    model : {"airy", "two_beam"}
        Multiple reflections (Airy) or the two-beam limit.
    n_angles : int
        Gauss-Legendre nodes in u = cos(theta) for the aperture average of the Airy
        model (the two-beam average is analytic).

    Returns
    -------
    ndarray
        Intensity relative to the incident one (the reflectance), shape of ``h_um``.
    """
    h = np.asarray(h_um, dtype=np.float64)
    r01, r12 = optics.r01, optics.r12
    k = optics.k_per_um
    s2 = optics.sin2_half_alpha
    if model == "two_beam":
        t = 1.0 - r01 * r01
        i1 = abs(r01) ** 2
        i2 = abs(t * r12) ** 2
        amp = 2 * abs(np.conj(r01) * t * r12)
        phi = np.angle(np.conj(r01) * t * r12)
        y = 2 * k * h * s2
        return i1 + i2 + amp * np.sinc(y / np.pi) * np.cos(2 * k * h * (1 - s2) + phi)
    n_harmonics(model)  # validates the name
    if optics.ina == 0:
        u = np.ones(1)
        w = np.ones(1)
    else:
        cos_a = 1 - 2 * s2
        x, w = np.polynomial.legendre.leggauss(int(n_angles))
        u = cos_a + (x + 1) * (1 - cos_a) / 2
        w = w / w.sum()
    e = np.exp(2j * k * h[..., None] * u)
    R = (r01 + r12 * e) / (1 + r01 * r12 * e)
    return (np.abs(R) ** 2) @ w



def _oblique_fresnel(n_i, n_j, cos_i, cos_j):
    """s- and p-polarised amplitude reflection coefficients of the interface i -> j."""
    rs = (n_i * cos_i - n_j * cos_j) / (n_i * cos_i + n_j * cos_j)
    rp = (n_j * cos_i - n_i * cos_j) / (n_j * cos_i + n_i * cos_j)
    return rs, rp


def _cos_refracted(n_i, sin_i, n_j):
    """cos of the refraction angle in medium ``n_j`` (the branch with Im >= 0 for a metal)."""
    s = n_i * sin_i / n_j
    c = np.sqrt(1 - s * s + 0j)
    return np.where(c.imag < 0, -c, c)


#: (optics, harmonics) -> (h step, envelope table (n_h, harmonics) complex): grown on demand.
_ENVELOPES: dict = {}
_ENV_STEP_UM = 0.002
_ENV_ANGLES = 48
_ENV_PHASES = 64


def _harmonic_amplitudes(optics: Optics, harmonics: int):
    """Gauss-Legendre nodes ``u = cos theta`` of the cone, their weights, and ``c_m(u)`` (n_u, harmonics).

    ``c_m(u)``: m-th Fourier coefficient, in the round-trip phase, of the unpolarised Airy
    reflectance with the oblique s/p Fresnel coefficients of the angle theta (in the gap).
    """
    if optics.ina == 0:
        u, w = np.ones(1), np.ones(1)
    else:
        cos_a = 1 - 2 * optics.sin2_half_alpha
        x, w = np.polynomial.legendre.leggauss(_ENV_ANGLES)
        u = cos_a + (x + 1) * (1 - cos_a) / 2
        w = w / w.sum()
    n0, n1, n2 = optics.n_substrate, optics.n_medium, complex(optics.n_sphere)
    sin1 = np.sqrt(np.maximum(1 - u * u, 0.0))
    cos0, cos2 = _cos_refracted(n1, sin1, n0), _cos_refracted(n1, sin1, n2)
    phi = 2 * np.pi * np.arange(_ENV_PHASES) / _ENV_PHASES
    e = np.exp(1j * phi)[None, :]
    c = np.zeros((len(u), harmonics), complex)
    for pol in (0, 1):
        r01 = _oblique_fresnel(n0, n1, cos0, u)[pol][:, None]
        r12 = _oblique_fresnel(n1, n2, u, cos2)[pol][:, None]
        I = np.abs((r01 + r12 * e) / (1 + r01 * r12 * e)) ** 2
        F = np.fft.fft(I, axis=1) / _ENV_PHASES
        c += 0.5 * F[:, 1 : harmonics + 1]
    return u, w, c


def fringe_envelope(h_um, optics: Optics, harmonics: int) -> np.ndarray:
    """Complex envelopes ``E_m(h)`` of the oblique-Fresnel cone average (module notes).

    Parameters
    ----------
    h_um : array_like
        Gap [um], >= 0.
    optics : Optics
    harmonics : int

    Returns
    -------
    ndarray, shape (..., harmonics), complex
        ``E_m(h)``; 1 at h = 0. Linear interpolation in a table of 2 nm steps (the
        envelope varies on the scale of a fringe period over the aperture's spread).
    """
    h = np.asarray(h_um, dtype=np.float64)
    h_max = float(h.max()) if h.size else 0.0
    key = (optics, int(harmonics))
    tab = _ENVELOPES.get(key)
    if tab is None or (len(tab) - 2) * _ENV_STEP_UM < h_max:
        n = int(math.ceil(max(h_max, 4.0) * 1.5 / _ENV_STEP_UM)) + 2
        u, w, c = _harmonic_amplitudes(optics, harmonics)
        hh = np.arange(n) * _ENV_STEP_UM
        u_mid = 1 - optics.sin2_half_alpha
        m = np.arange(1, harmonics + 1)
        wc = w[:, None] * c  # (n_u, harmonics)
        norm = wc.sum(axis=0)
        tab = np.empty((n, harmonics), complex)
        for k0 in range(0, n, 4096):  # chunks: (chunk, n_u, harmonics)
            ph = np.exp(2j * optics.k_per_um * hh[k0 : k0 + 4096, None, None] * (u - u_mid)[None, :, None] * m)
            tab[k0 : k0 + 4096] = (ph * wc[None]).sum(axis=1) / norm
        _ENVELOPES[key] = tab
    x = h / _ENV_STEP_UM
    i = np.minimum(x.astype(np.int64), len(tab) - 2)
    t = (x - i)[..., None]
    return tab[i] * (1 - t) + tab[i + 1] * t

def fringe_basis(h_um, optics: Optics, harmonics: int = 1, fresnel: str = "normal") -> np.ndarray:
    """The fringe terms of the aperture-averaged reflectance, as linear basis functions.

    Any reflectance periodic in the round-trip phase (two-beam: one harmonic; Airy: a
    Fourier series whose m-th term scales as (r01 r12)^m) averaged over the
    illumination cone is ``c0 + sum_m sinc(m y) [a_m cos(m psi) + b_m sin(m psi)]``
    (see the module notes). Free (a_m, b_m) are the free fringe amplitude and phase;
    the fit solves for them linearly.

    Parameters
    ----------
    h_um : array_like, shape (...)
        Gap [um].
    optics : Optics
    harmonics : int
        Number of harmonics m = 1..harmonics.
    fresnel : {"normal", "oblique"}
        Cone average with the normal-incidence Fresnel coefficients (the real fade
        ``sinc(m y)``) or with the oblique s/p ones (the complex envelope
        :func:`fringe_envelope`).

    Returns
    -------
    ndarray, shape (..., 1 + 2 harmonics)
        Columns: 1, then Re and Im of ``E_m(h) exp(i m psi)`` for each m (normal:
        ``sinc(m y) cos(m psi)``, ``sinc(m y) sin(m psi)``).
    """
    if fresnel not in FRESNEL:
        raise ConfigError(f"fresnel {fresnel!r}: choose one of {', '.join(FRESNEL)}")
    h = np.asarray(h_um, dtype=np.float64)
    k, s2 = optics.k_per_um, optics.sin2_half_alpha
    y = 2 * k * h * s2
    psi = 2 * k * h * (1 - s2)
    n_h = int(harmonics)
    out = np.empty(h.shape + (1 + 2 * n_h,))
    out[..., 0] = 1.0
    if n_h < 1:
        return out
    if fresnel == "oblique":
        env = fringe_envelope(h, optics, n_h)
        c1, s1 = np.cos(psi), np.sin(psi)
        cm, sm = c1, s1
        for m in range(1, n_h + 1):
            if m > 1:
                cm, sm = cm * c1 - sm * s1, sm * c1 + cm * s1
            er, ei = env[..., m - 1].real, env[..., m - 1].imag
            out[..., 2 * m - 1] = er * cm - ei * sm
            out[..., 2 * m] = er * sm + ei * cm
        return out
    # cos/sin of m psi and sin(m y) by the angle-addition recurrences (4 trig calls in all)
    c1, s1 = np.cos(psi), np.sin(psi)
    cy1, sy1 = np.cos(y), np.sin(y)
    small = y == 0
    y_safe = np.where(small, 1.0, y)
    cm, sm, cym, sym = c1, s1, cy1, sy1
    for m in range(1, n_h + 1):
        if m > 1:
            cm, sm = cm * c1 - sm * s1, sm * c1 + cm * s1
            cym, sym = cym * cy1 - sym * sy1, sym * cy1 + cym * sy1
        fade = np.where(small, 1.0, sym / (m * y_safe))
        np.multiply(fade, cm, out=out[..., 2 * m - 1])
        np.multiply(fade, sm, out=out[..., 2 * m])
    return out

