"""napari sample data (File > Open Sample > katimage): scenes rendered by katimage.synth.

Each sample is a scene description (the same TOML ``katimage synth`` reads) rendered on
the fly, so its truth is exact; the truth table rides along in the layer metadata.
"""

from __future__ import annotations

from typing import Any

from katimage.tomlio import loads_toml

__all__ = ["KAT_FIELD_SCENE", "RICM_CONTACT_SCENE", "kat_field", "kat_field_tiff", "ricm_contact"]

#: A field like the paper's micrographs: 1.05 um/px, dark particles of about 22 um (21 px; a few under 10 px, flagged unresolved)
#: on a bright background, some touching pairs, blur and noise; 8-bit.
KAT_FIELD_SCENE = """
[scene]
type = "particles"
shape_px = [512, 512]
px_um = 1.05
seed = 7

[population]
distribution = "lognormal"
median_um = 22.0
gsd = 1.6
min_um = 5.0
count = 60

[placement]
edge = "allow"
pairs_fraction = 0.1
gap_um = 2.0

[[effects]]
use = "appearance"
background = 0.8
particle = 0.25

[[effects]]
use = "blur"
sigma_px = 1.0

[[effects]]
use = "read_noise"
sigma = 0.01

[[effects]]
use = "bit_depth"
bits = 8
"""

#: One dielectric sphere (glass bead, R = 25 um) on glass in air with a0 = 3 um (the
#: truth's Gamma follows by Eq. 14 for borosilicate on borosilicate), 0.1 um/px, 546 nm,
#: INA 0.5, read noise, 16-bit.
RICM_CONTACT_SCENE = """
[scene]
type = "ricm"
shape_px = [320, 320]
px_um = 0.1
seed = 3

[optics]
wavelength_um = 0.546
n_substrate = 1.52
n_medium = 1.0
n_sphere = "1.51"
ina = 0.5

[materials]
particle = "borosilicate"
substrate = "borosilicate"

[[contacts]]
y_um = 16.0
x_um = 16.0
R_um = 25.0
a0_um = 3.0

[[effects]]
use = "read_noise"
sigma = 0.01

[[effects]]
use = "bit_depth"
bits = 16
"""


def _image_layer(image, px_um: float, name: str, meta: dict[str, Any]) -> tuple:
    kwargs = {
        "name": name,
        "scale": (px_um, px_um),
        "units": ("um", "um"),
        "metadata": {"px_um": px_um, "calibration_source": "synthetic scene", **meta},
    }
    return image, kwargs, "image"


def kat_field() -> list[tuple]:
    """A synthetic KAT particle field with its exact truth (``metadata["truth"]``).

    Returns
    -------
    list of (data, kwargs, "image")
        One image layer, scaled in um, ``metadata`` with ``px_um``, ``scene`` (the scene
        table) and ``truth`` (:class:`katimage.table.Table`: id, y_um, x_um, d_um, ...).
    """
    from katimage.synth.particles import load, render

    scene = load(loads_toml(KAT_FIELD_SCENE, where="katimage sample kat_field"), where="sample kat_field")
    result = render(scene)
    return [_image_layer(result.image, scene.px_um, "synthetic KAT field",
                         {"scene": scene.to_dict(), "truth": result.truth})]


def kat_field_tiff(path, *, seed: int, count: int | None = None, max_um: float | None = None):
    """The sample field's scene with another ``seed`` (and ``count``, or a size range cut
    at ``max_um``, as an after-impact field), written as an ImageJ-calibrated TIFF.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    from pathlib import Path

    from katimage.imageio import write_tiff
    from katimage.synth.particles import load, render

    doc = loads_toml(KAT_FIELD_SCENE, where="katimage sample kat_field")
    doc["scene"]["seed"] = seed
    if count is not None:
        doc["population"]["count"] = count
    if max_um is not None:
        doc["population"]["max_um"] = max_um
    scene = load(doc, where="sample kat_field")
    write_tiff(path, render(scene).image, scene.px_um)
    return Path(path)


def ricm_contact() -> list[tuple]:
    """A synthetic RICM contact of a glass sphere on glass, with its exact truth.

    Returns
    -------
    list of (data, kwargs, "image")
        One image layer, scaled in um; ``metadata["truth"]`` is the contact table
        (contact, y_um, x_um, a0_um, R_um, gamma_J_m2, ...) and ``metadata["optics"]``
        the optical parameters it was rendered with.
    """
    from katimage.synth.ricm import load, render

    scene = load(loads_toml(RICM_CONTACT_SCENE, where="katimage sample ricm_contact"), where="sample ricm_contact")
    image, truth = render(scene)
    return [_image_layer(image, scene.px_um, "synthetic RICM contact",
                         {"truth": truth, "optics": scene.optics.to_dict()})]
