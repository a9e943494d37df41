"""Built-in effects of synthetic scenes (plugins of kind ``effect``).

A scene lists effects in order (``[[effects]] use = NAME``); exactly those run.
Without effects a particle scene's image is its coverage map (particles 1,
background 0). Intensities are relative (1.0 = full scale of the ``bit_depth`` effect).

Geometry (before rasterisation; the truth ``d_um`` stays the *area-equivalent*
diameter of the drawn outline):

- ``ellipse``: elliptical outlines of random axis ratio and orientation,
- ``rough``: rough outlines (random radial harmonics).

Image (in list order): ``appearance`` (particle / background levels: dark or bright
particles), ``highlight`` (specular spot), ``halo`` (bright rim outside the particles),
``blur`` (Gaussian PSF / defocus, conserves the total intensity), ``vignetting``,
``gradient`` (uneven illumination), ``texture`` (background texture, the same in every
image of one field), ``shot_noise`` (Poisson), ``read_noise`` (Gaussian), ``bit_depth``
(8/12/16-bit quantisation with saturation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from katimage.registry import param, register
from katimage.synth.effects import Effect, EffectContext

__all__ = [
    "Ellipse", "Rough", "Appearance", "Highlight", "Halo", "Blur", "Vignetting", "Gradient",
    "Texture", "ShotNoise", "ReadNoise", "BitDepth",
]


def _need(ctx: EffectContext, key: str, name: str):
    """``ctx.info[key]`` ("particles" or "coverage"), or a ConfigError naming the effect."""
    value = ctx.info.get(key)
    if value is None:
        from katimage.errors import ConfigError

        raise ConfigError(f"effect '{name}' needs particles; this scene type has none: remove it from [[effects]]")
    return value


# ---------------------------------------------------------------- geometry
@register
@dataclass(frozen=True)
class Ellipse(Effect):
    """Elliptical particles: axis ratio uniform in [aspect_min, aspect_max], random orientation.

    The drawn ellipse keeps the particle's area, so ``d_um`` in the truth is its
    area-equivalent diameter (semi-axes d/2 sqrt(aspect) and d/2 / sqrt(aspect)).
    """

    kind = "effect"
    name = "ellipse"
    acts_on = "geometry"

    aspect_min: float = param(1.0, min=1.0, max=5.0, help="smallest axis ratio (major / minor)")
    aspect_max: float = param(1.3, min=1.0, max=5.0, help="largest axis ratio (major / minor)")

    def validate(self) -> None:
        if self.aspect_max < self.aspect_min:
            from katimage.errors import ConfigError

            raise ConfigError(f"effect 'ellipse': aspect_max = {self.aspect_max} is below aspect_min = {self.aspect_min}")

    def shape(self, particles, ctx):
        n = len(particles)
        aspect = particles.aspect * ctx.rng.uniform(self.aspect_min, self.aspect_max, n)
        angle = ctx.rng.uniform(0.0, np.pi, n)
        return type(particles)(particles.y_px, particles.x_px, particles.d_px, aspect, angle,
                               particles.harm_c, particles.harm_k)


@register
@dataclass(frozen=True)
class Rough(Effect):
    """Rough outlines: radius modulated by harmonics 2..orders+1 with a k^-slope spectrum.

    ``rms`` is the relative rms deviation of the radius. The outline is rescaled so
    its area is unchanged: ``d_um`` is the area-equivalent diameter.
    """

    kind = "effect"
    name = "rough"
    acts_on = "geometry"

    rms: float = param(0.04, min=0.0, max=0.15, help="relative rms radius deviation")
    orders: int = param(8, min=1, max=32, help="number of harmonics (orders 2 .. orders + 1)")
    slope: float = param(1.0, min=0.0, max=4.0, help="amplitude spectrum exponent: |c_k| ~ k^-slope")

    def shape(self, particles, ctx):
        from katimage.synth.shapes import ParticleSet, random_harmonics

        k = np.arange(2, self.orders + 2)
        c = random_harmonics(len(particles), self.rms, k, self.slope, ctx.rng)
        rough = ParticleSet(particles.y_px, particles.x_px, particles.d_px, particles.aspect,
                            particles.angle_rad, c, k)
        if particles.harm_k.size == 0:
            return rough
        both = ParticleSet.concat([particles, rough.take(slice(0, 0))])
        both.harm_c[:, np.searchsorted(both.harm_k, k)] += c
        return both


# ---------------------------------------------------------------- appearance
@register
@dataclass(frozen=True)
class Appearance(Effect):
    """Particle and background levels: image = background + (particle - background) * coverage.

    Dark particles in transmitted light: particle < background; bright particles in
    reflected light / dark field: particle > background.
    """

    kind = "effect"
    name = "appearance"

    background: float = param(0.8, min=0.0, help="background level (relative intensity)")
    particle: float = param(0.2, min=0.0, help="particle level (relative intensity)")

    def apply(self, image, ctx):
        return self.background + (self.particle - self.background) * image


@register
@dataclass(frozen=True)
class Highlight(Effect):
    """Specular highlight: a Gaussian spot inside each particle, offset towards the light."""

    kind = "effect"
    name = "highlight"

    amplitude: float = param(0.3, help="peak intensity added (negative: dark spot)")
    size: float = param(0.25, min=0.01, max=1.0, help="spot sigma as a fraction of the particle radius")
    offset: float = param(0.3, min=0.0, max=0.9, help="spot offset from the centre, fraction of the radius")
    angle_deg: float = param(225.0, unit="deg", help="direction of the offset (0 = +x, 90 = +y)")

    def apply(self, image, ctx):
        ps = _need(ctx, "particles", self.name)
        cov = _need(ctx, "coverage", self.name)
        out = image.copy()
        H, W = image.shape
        a = np.deg2rad(self.angle_deg)
        for i in range(len(ps)):
            r = 0.5 * ps.d_px[i]
            cy = ps.y_px[i] + self.offset * r * np.sin(a)
            cx = ps.x_px[i] + self.offset * r * np.cos(a)
            s = max(self.size * r, 0.3)
            y0, y1 = max(int(cy - 4 * s), 0), min(int(cy + 4 * s) + 2, H)
            x0, x1 = max(int(cx - 4 * s), 0), min(int(cx + 4 * s) + 2, W)
            if y0 >= y1 or x0 >= x1:
                continue
            gy = np.exp(-0.5 * ((np.arange(y0, y1) + 0.5 - cy) / s) ** 2)
            gx = np.exp(-0.5 * ((np.arange(x0, x1) + 0.5 - cx) / s) ** 2)
            out[y0:y1, x0:x1] += self.amplitude * np.outer(gy, gx) * cov[y0:y1, x0:x1]
        return out


@register
@dataclass(frozen=True)
class Halo(Effect):
    """Bright (or dark) halo just outside the particles: amplitude * blur(coverage) * (1 - coverage)."""

    kind = "effect"
    name = "halo"

    amplitude: float = param(0.2, help="intensity added at the rim (negative: dark halo)")
    width_px: float = param(2.0, unit="px", min=0.1, help="decay length of the halo")

    def apply(self, image, ctx):
        cov = _need(ctx, "coverage", self.name)
        spread = ndimage.gaussian_filter(cov, self.width_px, mode="reflect")
        return image + 2.0 * self.amplitude * spread * (1.0 - cov)


# ---------------------------------------------------------------- optics
@register
@dataclass(frozen=True)
class Blur(Effect):
    """Gaussian PSF (defocus / diffraction); conserves the total intensity (reflecting border).

    Notes
    -----
    The blur acts on the finished pixel image. That equals an optical PSF (blur before
    pixel integration) only when ``sigma_px`` is a few pixels or more; below about one
    pixel it passes too much contrast at the pixel limit (at 0.5 px: 0.57 instead of 0.29
    of a fringe at the Nyquist period). For sub-pixel optical PSFs of RICM contacts use the
    RICM scene's ``[render] psf_sigma_um``, which blurs before the pixels.
    """

    kind = "effect"
    name = "blur"

    sigma_px: float = param(1.0, unit="px", min=0.0, help="standard deviation of the PSF")

    def apply(self, image, ctx):
        if self.sigma_px == 0:
            return image
        return ndimage.gaussian_filter(image, self.sigma_px, mode="reflect", truncate=6.0)


def _norm_coords(shape):
    H, W = shape
    y = (np.arange(H) + 0.5) / H - 0.5
    x = (np.arange(W) + 0.5) / W - 0.5
    return y[:, None], x[None, :]


@register
@dataclass(frozen=True)
class Vignetting(Effect):
    """Radial fall-off of the illumination: image *= 1 - strength * (r / r_corner)^2."""

    kind = "effect"
    name = "vignetting"

    strength: float = param(0.2, min=0.0, max=1.0, help="relative intensity loss at the corners")

    def apply(self, image, ctx):
        y, x = _norm_coords(image.shape)
        return image * (1.0 - self.strength * (y**2 + x**2) / 0.5)


@register
@dataclass(frozen=True)
class Gradient(Effect):
    """Linear illumination gradient: image *= 1 + strength * (position along angle_deg, -0.5..0.5)."""

    kind = "effect"
    name = "gradient"

    strength: float = param(0.1, min=-1.0, max=1.0, help="relative intensity change across the field")
    angle_deg: float = param(0.0, unit="deg", help="direction of increasing intensity (0 = +x, 90 = +y)")

    def apply(self, image, ctx):
        y, x = _norm_coords(image.shape)
        a = np.deg2rad(self.angle_deg)
        return image * (1.0 + self.strength * (x * np.cos(a) + y * np.sin(a)))


@register
@dataclass(frozen=True)
class Texture(Effect):
    """Background texture: smooth random field of given rms and correlation length, off the particles.

    Drawn from the scene's per-field seed, so the before and after images of one field of
    a KAT experiment show the same substrate.
    """

    kind = "effect"
    name = "texture"

    rms: float = param(0.02, min=0.0, help="rms of the texture (relative intensity)")
    corr_px: float = param(8.0, unit="px", min=0.5, help="correlation length (Gaussian sigma)")

    def apply(self, image, ctx):
        seed = ctx.info.get("field_seed")
        rng = ctx.rng if seed is None else np.random.default_rng([int(seed), 0x7E57])
        field = ndimage.gaussian_filter(rng.standard_normal(image.shape), self.corr_px, mode="wrap")
        field *= self.rms / max(field.std(), 1e-300)
        cov = ctx.info.get("coverage")
        return image + (field if cov is None else field * (1.0 - cov))


# ---------------------------------------------------------------- sensor
@register
@dataclass(frozen=True)
class ShotNoise(Effect):
    """Poisson shot noise: counts ~ Poisson(image * photons); variance = image / photons."""

    kind = "effect"
    name = "shot_noise"

    photons: float = param(1000.0, min=1e-6, help="expected photo-electrons at intensity 1.0")

    def apply(self, image, ctx):
        return ctx.rng.poisson(np.clip(image, 0.0, None) * self.photons) / self.photons


@register
@dataclass(frozen=True)
class ReadNoise(Effect):
    """Additive Gaussian read noise of standard deviation ``sigma`` (relative intensity)."""

    kind = "effect"
    name = "read_noise"

    sigma: float = param(0.01, min=0.0, help="standard deviation (relative intensity)")

    def apply(self, image, ctx):
        return image + ctx.rng.normal(0.0, self.sigma, image.shape)


@register
@dataclass(frozen=True)
class BitDepth(Effect):
    """Quantise to ``bits`` (8 -> uint8, 12/16 -> uint16), saturating below 0 and above full scale."""

    kind = "effect"
    name = "bit_depth"

    bits: int = param(8, choices=(8, 12, 16), help="bits per pixel")
    full_scale: float = param(1.0, min=1e-12, help="intensity mapped to the largest count")

    def apply(self, image, ctx):
        top = 2**self.bits - 1
        ctx.info["bit_depth"] = self.bits
        return np.clip(np.rint(image * (top / self.full_scale)), 0, top)
