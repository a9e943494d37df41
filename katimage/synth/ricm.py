"""Synthetic RICM contact images with exact truth (``[scene] type = "ricm"``).

A sphere of radius R rests on a flat substrate with contact radius a0 (given, or from
Gamma by Eq. 13) and is seen from below through the substrate. The optics are those of
:mod:`katimage.ricm.optics` (the same module the ``jkr_fit`` forward model uses): JKR
zero-load gap with its neck (or Hertz / rigid), Airy or two-beam reflectance for
dielectric and metal spheres, fringes fading with h by the finite illumination aperture.
The intensity is tabulated as a function of h, evaluated on a fine radial grid and
averaged over each pixel by supersampling, so the truth holds at 0.1 and at 1 um/px.
An optical PSF is ``[render] psf_sigma_um`` (applied to the intensity before the pixels,
as in a microscope); uneven illumination, noise, bit depth and a pixel-image ``blur`` are
*effects* (``[[effects]]``, see :mod:`katimage.plugins.effects`), applied in list order after
rendering. The ``blur`` effect equals an optical PSF only when sigma is several pixels.

Scene file::

    [scene]
    type = "ricm"
    shape_px = [400, 400]
    px_um = 0.1
    seed = 1

    [optics]                 # defaults shown
    wavelength_um = 0.546
    n_substrate = 1.52
    n_medium = 1.0
    n_sphere = "1.51"        # "316L" or "2.7+3.7j" for steel
    ina = 0.5

    [materials]              # needed only for contacts given by gamma_J_m2
    particle = "borosilicate"
    substrate = "borosilicate"

    [[contacts]]
    y_um = 20.0              # centre, ImageJ convention: y_um = (row + 0.5) px_um
    x_um = 20.0
    R_um = 25.0
    a0_um = 3.0              # or gamma_J_m2 = 50.0
    irregularity = 0.0       # relative rms of a0(angle) (harmonics 2..5)

    [[effects]]
    use = "blur"
    sigma_px = 2.0

``katimage synth SCENE.toml OUTDIR`` (:func:`write`) writes ``contacts.tif`` (ImageJ
calibration), ``diameters.csv`` (``contact, y_um, x_um, d_um``: the focused-particle table
that pairs each contact with its R, e.g. ``measure_contacts(..., focus=read_csv(...))``)
and ``truth.json`` (per contact a0, R, centre, r1, Gamma; the optics and materials).

Notes
-----
The image is ``level * I / I_far`` with ``I_far`` the fringe-averaged reflectance far
from the contact (the background is ``level``). Each contact is drawn out to the radius
where its gap reaches ``taper_h_um``; its fringe term is tapered smoothly to zero between
``taper_h_um / 1.5`` and ``taper_h_um`` (the real cut-off, light reflected by the
sloping sphere missing the objective, depends on the objective). Deviations of
neighbouring contacts from the background add. An irregular contact uses the JKR gap of
the local a0(angle) (a geometric model, not an elastic solution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from katimage.errors import ConfigError
from katimage.ricm.optics import GAPS, Optics, first_ring_radius_um, gap_um, reflectance
from katimage.ricm.radial import gaussian_blur_operator, n_sub_for, pixel_average, sub_offsets
from katimage.synth.effects import EffectContext, apply_effects
from katimage.jsonio import write_json
from katimage.synth.particles import stream, to_output, truth_rows
from katimage.synth.scene import check_keys, parse_effects
from katimage.table import Table

__all__ = ["RicmContact", "RicmScene", "RicmResult", "render", "load", "write", "intensity_of_h", "IMAGE_NAME",
           "DIAMETERS_NAME"]

#: file names written by :func:`write`
IMAGE_NAME = "contacts.tif"
DIAMETERS_NAME = "diameters.csv"


@dataclass(frozen=True)
class RicmContact:
    """One sphere on the flat (lengths in um; centre in the ImageJ convention)."""

    y_um: float
    x_um: float
    R_um: float
    a0_um: float | None = None
    gamma_J_m2: float | None = None
    irregularity: float = 0.0

    def __post_init__(self) -> None:
        for name in ("y_um", "x_um", "R_um"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"contact {name} = {v!r}: expected a finite number")
        if self.R_um <= 0:
            raise ConfigError(f"contact R_um = {self.R_um!r} must be > 0")
        if (self.a0_um is None) == (self.gamma_J_m2 is None):
            raise ConfigError("a contact needs exactly one of a0_um or gamma_J_m2 (with [materials])")
        for name in ("a0_um", "gamma_J_m2"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and 0 < v):
                raise ConfigError(f"contact {name} = {v!r} must be a finite number > 0")
        if not (0 <= self.irregularity < 0.5):
            raise ConfigError(f"contact irregularity = {self.irregularity!r} must be in [0, 0.5)")


@dataclass(frozen=True)
class RicmScene:
    """A field of RICM contacts.

    Parameters
    ----------
    shape_px : (int, int)
    px_um : float
    seed : int
    contacts : tuple of RicmContact
    optics : Optics
    particle, substrate : str or None
        Material names (Eq. 13 for contacts given by Gamma).
    gap : {"jkr", "hertz", "rigid"}
    reflectance : {"airy", "two_beam"}
    level : float
        Background intensity.
    taper_h_um : float
        Gap at which a contact's fringes end [um].
    dr_um, sub_um : float
        Radial grid step and pixel sub-sample pitch [um].
    psf_sigma_um : float
        Gaussian PSF sigma of the optics [um], applied to the optical intensity on the
        fine radial grid *before* pixel averaging (what a microscope does). The ``blur``
        effect instead filters the pixel image, which is the same only for a PSF much
        wider than a pixel; at ~1 um/px use this. Regular contacts only.
    effects : tuple of Effect
    """

    shape_px: tuple
    px_um: float
    seed: int
    contacts: tuple
    optics: Optics = Optics()
    particle: str | None = None
    substrate: str | None = None
    gap: str = "jkr"
    reflectance: str = "airy"
    level: float = 0.5
    taper_h_um: float = 3.0
    dr_um: float = 0.004
    sub_um: float = 0.02
    psf_sigma_um: float = 0.0
    effects: tuple = ()

    type = "ricm"

    def __post_init__(self) -> None:
        if not isinstance(self.shape_px, (list, tuple)) or len(self.shape_px) != 2 or min(self.shape_px) < 8:
            raise ConfigError(f"shape_px = {self.shape_px!r}: expected [height, width] of at least 8 px")
        object.__setattr__(self, "shape_px", tuple(int(v) for v in self.shape_px))
        from katimage.synth.scene import check_pixel_budget

        check_pixel_budget(self.shape_px)
        for name in ("px_um", "level", "taper_h_um", "dr_um", "sub_um"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ricm scene {name} = {v!r} must be a finite number > 0")
        if not (isinstance(self.psf_sigma_um, (int, float)) and math.isfinite(self.psf_sigma_um)
                and self.psf_sigma_um >= 0):
            raise ConfigError(f"ricm scene psf_sigma_um = {self.psf_sigma_um!r} must be a finite number >= 0")
        if self.gap not in GAPS:
            raise ConfigError(f"ricm scene gap = {self.gap!r}: choose one of {', '.join(GAPS)}")
        if self.reflectance not in ("airy", "two_beam"):
            raise ConfigError(f"ricm scene reflectance = {self.reflectance!r}: choose 'airy' or 'two_beam'")
        cs = tuple(c if isinstance(c, RicmContact) else RicmContact(**c) for c in self.contacts)
        object.__setattr__(self, "contacts", cs)
        if self.psf_sigma_um > 0 and any(c.irregularity > 0 for c in cs):
            raise ConfigError("ricm scene [render] psf_sigma_um > 0 is applied on the radial grid and needs "
                              "irregularity = 0 contacts: use the 'blur' effect for irregular ones")
        if any(c.gamma_J_m2 is not None for c in cs) and not (self.particle and self.substrate):
            raise ConfigError("contacts given by gamma_J_m2 need [materials] particle and substrate")
        object.__setattr__(self, "effects", parse_effects(self.effects, "scene"))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "scene") -> "RicmScene":
        check_keys(data, ("scene", "optics", "materials", "contacts", "render", "effects"), where)
        head = dict(data.get("scene", {}))
        head.pop("type", None)
        check_keys(head, ("shape_px", "px_um", "seed"), f"{where} [scene]")
        opt = dict(data.get("optics", {}))
        check_keys(opt, [f.name for f in fields(Optics)], f"{where} [optics]")
        mats = dict(data.get("materials", {}))
        check_keys(mats, ("particle", "substrate"), f"{where} [materials]")
        render_t = dict(data.get("render", {}))
        check_keys(render_t, ("gap", "reflectance", "level", "taper_h_um", "dr_um", "sub_um", "psf_sigma_um"), f"{where} [render]")
        contacts = []
        for i, c in enumerate(data.get("contacts", [])):
            check_keys(c, [f.name for f in fields(RicmContact)], f"{where} [[contacts]] #{i + 1}")
            contacts.append(dict(c))
        try:
            return cls(contacts=tuple(contacts), optics=Optics(**opt), effects=parse_effects(data.get("effects"), where),
                       **head, **mats, **render_t)
        except (ConfigError, TypeError) as exc:
            raise ConfigError(f"{where}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "scene": {"type": self.type, "shape_px": list(self.shape_px), "px_um": self.px_um, "seed": self.seed},
            "optics": self.optics.to_dict(),
            "render": {"gap": self.gap, "reflectance": self.reflectance, "level": self.level,
                       "taper_h_um": self.taper_h_um, "dr_um": self.dr_um, "sub_um": self.sub_um},
            "contacts": [{f.name: getattr(c, f.name) for f in fields(RicmContact) if getattr(c, f.name) is not None}
                         for c in self.contacts],
            "effects": [e.to_dict() for e in self.effects],
        }
        if self.psf_sigma_um > 0:  # only when set: older scene files and their outputs stay byte-identical
            out["render"]["psf_sigma_um"] = self.psf_sigma_um
        if self.particle:
            out["materials"] = {"particle": self.particle, "substrate": self.substrate}
        return out

    def contact_a0_um(self) -> np.ndarray:
        """a0 of every contact [um] (Eq. 13 for those given by Gamma)."""
        pair = None
        out = []
        for c in self.contacts:
            if c.a0_um is not None:
                out.append(float(c.a0_um))
                continue
            if pair is None:
                from katimage.physics import ContactPair, material

                pair = ContactPair(material(self.particle), material(self.substrate))
            out.append(pair.a0_from_gamma(c.gamma_J_m2, c.R_um * 1e-6) * 1e6)
        return np.array(out)


def load(data: Mapping[str, Any], *, where: str = "scene") -> RicmScene:
    """Scene from a parsed TOML document."""
    return RicmScene.from_dict(data, where=where)


def intensity_of_h(optics: Optics, model: str, h_max_um: float, dh_um: float = 5e-4):
    """Tabulated reflectance I(h) on [0, h_max] and its fringe-averaged far level.

    Returns
    -------
    h : (n,) ndarray
    I : (n,) ndarray
    far : float
        Mean reflectance over one fringe period of the plane-wave stack (the background).
    """
    h = np.arange(0.0, h_max_um + dh_um, dh_um)
    period = optics.wavelength_um / (2 * optics.n_medium)
    far = float(reflectance(np.linspace(0, period, 256, endpoint=False), Optics(
        optics.wavelength_um, optics.n_substrate, optics.n_medium, optics.n_sphere, 0.0), model).mean())
    return h, reflectance(h, optics, model), far


def _taper(h, h_end):
    t = np.clip((h - h_end / 1.5) / (h_end - h_end / 1.5), 0.0, 1.0)
    return 0.5 * (1 + np.cos(np.pi * t))


@dataclass
class RicmResult:
    """A rendered RICM scene; unpacks as the pair ``image, truth = render(scene)``.

    Attributes
    ----------
    scene : RicmScene
    image : (M, N) ndarray
        float64, or uint8/uint16 when a ``bit_depth`` effect ran.
    truth : Table
        One row per contact (see :func:`render`).
    """

    scene: RicmScene
    image: np.ndarray
    truth: Table

    def __iter__(self):
        return iter((self.image, self.truth))


def render(scene: RicmScene) -> RicmResult:
    """Render a RICM scene.

    Returns
    -------
    RicmResult
        Unpacks as ``image, truth``:

        image : (M, N) ndarray
            float64, or uint8/uint16 when a ``bit_depth`` effect ran.
        truth : Table
            One row per contact: ``contact, y_um, x_um, y_px, x_px, a0_um, R_um,
            gamma_J_m2`` (0 when not given by Gamma and no materials), ``irregularity``.
    """
    H, W = scene.shape_px
    px = scene.px_um
    opt = scene.optics
    rng = stream(scene.seed, 0)
    a0s = scene.contact_a0_um()
    h_tab, I_tab, far = intensity_of_h(opt, scene.reflectance, scene.taper_h_um)
    dev_tab = (I_tab - far) * _taper(h_tab, scene.taper_h_um) * (scene.level / far)
    image = np.full((H, W), scene.level, dtype=np.float64)
    n_sub = n_sub_for(px, scene.sub_um)
    rows = []
    for i, (c, a0) in enumerate(zip(scene.contacts, a0s)):
        cy, cx = c.y_um / px - 0.5, c.x_um / px - 0.5
        r_out = math.sqrt(2 * c.R_um * scene.taper_h_um + a0 * a0) + px + 6 * scene.psf_sigma_um
        y0, y1 = max(0, int(math.floor(cy - r_out / px))), min(H, int(math.ceil(cy + r_out / px)) + 1)
        x0, x1 = max(0, int(math.floor(cx - r_out / px))), min(W, int(math.ceil(cx + r_out / px)) + 1)
        if y0 < y1 and x0 < x1:
            yy, xx = np.mgrid[y0:y1, x0:x1]
            dy, dx = (yy - cy).ravel(), (xx - cx).ravel()
            if c.irregularity > 0:
                dev = _irregular(dy, dx, px, n_sub, a0, c, scene, rng, h_tab, dev_tab)
            else:
                r_grid = np.arange(0.0, r_out + 2 * px + 6 * scene.psf_sigma_um, scene.dr_um)
                h = gap_um(r_grid, a0, c.R_um, scene.gap)
                f = np.interp(h, h_tab, dev_tab, right=0.0)
                if scene.psf_sigma_um > 0:
                    f = gaussian_blur_operator(len(r_grid), scene.dr_um, scene.psf_sigma_um) @ f
                dev = pixel_average(f, scene.dr_um, dy, dx, px, n_sub)
            image[y0:y1, x0:x1] += dev.reshape(y1 - y0, x1 - x0)
        gamma = 0.0 if c.gamma_J_m2 is None else float(c.gamma_J_m2)
        if c.gamma_J_m2 is None and scene.particle and scene.substrate:
            from katimage.physics import ContactPair, material

            pair = ContactPair(material(scene.particle), material(scene.substrate))
            gamma = float(pair.gamma_from_a0(a0 * 1e-6, c.R_um * 1e-6))
        rows.append((i, c.y_um, c.x_um, cy, cx, a0, c.R_um, gamma, c.irregularity))
    ctx = EffectContext(rng, px, {"contacts": rows})
    image = apply_effects(image, scene.effects, ctx)
    cols = list(zip(*rows)) if rows else [[]] * 9
    names = ("contact", "y_um", "x_um", "y_px", "x_px", "a0_um", "R_um", "gamma_J_m2", "irregularity")
    truth = Table({n: np.asarray(v) for n, v in zip(names, cols)})
    return RicmResult(scene, to_output(image, ctx), truth)


def _irregular(dy, dx, px, n_sub, a0, c, scene, rng, h_tab, dev_tab):
    """Pixel averages for a contact whose radius varies with angle, a0(t) = a0 (1 + sum c_k cos(k t + p_k))."""
    orders = np.arange(2, 6)
    amp = rng.normal(0.0, 1.0, len(orders)) / orders
    amp *= c.irregularity / math.sqrt(0.5 * (amp * amp).sum())
    phase = rng.uniform(0, 2 * np.pi, len(orders))
    off = sub_offsets(n_sub)
    yy = (dy[:, None, None] + off[None, :, None]) * px
    xx = (dx[:, None, None] + off[None, None, :]) * px
    t = np.arctan2(yy, xx)
    a_loc = a0 * (1 + (amp[:, None, None, None] * np.cos(orders[:, None, None, None] * t + phase[:, None, None, None])).sum(0))
    h = gap_um(np.hypot(yy, xx), a_loc, c.R_um, scene.gap)
    return np.interp(h, h_tab, dev_tab, right=0.0).reshape(len(dy), -1).mean(axis=1)


def truth_dict(result: RicmResult) -> dict[str, Any]:
    """The content of ``truth.json`` of a RICM scene.

    Per contact: centre (um and px), ``a0_um``, ``R_um``, ``d_um`` (= 2 R), the first-ring
    radius ``r1_um`` = sqrt(R lambda / (2 n1)) and ``a0_over_r1`` (the decision rule of
    :mod:`katimage.ricm`), ``irregularity`` and, when the scene gives it or has
    ``[materials]``, ``gamma_J_m2`` with ``gamma_source`` ("given": a0 from it by Eq. 13;
    "eq14": Gamma of the given a0 by Eq. 14).
    """
    scene = result.scene
    contacts = []
    for c, row in zip(scene.contacts, truth_rows(result.truth)):
        r1 = float(first_ring_radius_um(row["R_um"], scene.optics))
        item = {k: row[k] for k in ("contact", "y_um", "x_um", "y_px", "x_px", "a0_um", "R_um")}
        item.update(d_um=2 * row["R_um"], r1_um=r1, a0_over_r1=row["a0_um"] / r1, irregularity=row["irregularity"])
        if c.gamma_J_m2 is not None or (scene.particle and scene.substrate):
            item.update(gamma_J_m2=row["gamma_J_m2"], gamma_source="given" if c.gamma_J_m2 is not None else "eq14")
        contacts.append(item)
    out: dict[str, Any] = {
        "type": "ricm",
        "px_um": scene.px_um,
        "shape_px": list(scene.shape_px),
        "image": IMAGE_NAME,
        "diameters": DIAMETERS_NAME,
        "optics": {**scene.optics.to_dict(), "reflectance": scene.reflectance, "gap": scene.gap},
        "note": "centre y_um/x_um in the ImageJ convention ((row + 0.5) px_um); y_px/x_px the same in px from "
                "the first pixel's centre; a0_um is the radius of the zero-gap contact disc",
        "contacts": contacts,
    }
    if scene.particle and scene.substrate:
        from katimage.physics import ContactPair, material

        out["materials"] = ContactPair(material(scene.particle), material(scene.substrate)).to_dict()
    out["scene"] = scene.to_dict()
    return out


def write(result: RicmResult, outdir: Path) -> list[Path]:
    """Scene type "ricm": ``contacts.tif``, ``diameters.csv`` and ``truth.json`` in ``outdir``.

    ``diameters.csv`` (``contact, y_um, x_um, d_um``) is the focused-particle table of
    the field: each sphere's centre and diameter d = 2 R, in the columns of the sizing
    chain's particle table, so it can be passed as ``focus=`` to
    :func:`katimage.ricm.measure.measure_contacts` (pairing by position).
    """
    from katimage.imageio import write_tiff

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    img = outdir / IMAGE_NAME
    write_tiff(img, result.image, result.scene.px_um)
    t = result.truth
    diam = outdir / DIAMETERS_NAME
    Table({"contact": t["contact"], "y_um": t["y_um"], "x_um": t["x_um"], "d_um": 2 * t["R_um"]}).to_csv(diam)
    truth = outdir / "truth.json"
    write_json(truth, truth_dict(result))
    return [img, diam, truth]
