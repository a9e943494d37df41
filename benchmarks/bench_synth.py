"""Render time of a 2048 x 2048 particle field with 500 particles (katimage.synth).

Prints wall-clock seconds (best of ``--repeat``) for a typical effect list, with and
without non-spherical outlines, and the ratio to a baseline measured in the same run
(one 2048^2 Gaussian filter, sigma 1 px), so results compare across machines.

    python benchmarks/bench_synth.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import ndimage

from katimage.synth import load_scene, render_particle_field

TYPICAL = [
    {"use": "appearance", "background": 0.75, "particle": 0.2},
    {"use": "highlight"},
    {"use": "halo", "amplitude": 0.1},
    {"use": "blur", "sigma_px": 1.2},
    {"use": "vignetting"},
    {"use": "texture"},
    {"use": "shot_noise", "photons": 2000.0},
    {"use": "read_noise", "sigma": 0.005},
    {"use": "bit_depth", "bits": 8},
]


def scene(effects):
    return load_scene({
        "scene": {"type": "particles", "shape_px": [2048, 2048], "px_um": 1.0, "seed": 1},
        "population": {"distribution": "lognormal", "median_um": 25.0, "gsd": 1.4, "min_um": 8.0, "count": 500},
        "placement": {"pairs_fraction": 0.1, "gap_um": 1.0},
        "effects": effects,
    })


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    img = np.random.default_rng(0).random((2048, 2048))
    base = best(lambda: ndimage.gaussian_filter(img, 1.0), args.repeat)
    print(f"baseline: gaussian_filter 2048^2          {base:7.3f} s")
    for label, effects in [
        ("no effects (coverage only)", []),
        ("typical effect list", TYPICAL),
        ("typical + ellipse + rough", [{"use": "ellipse"}, {"use": "rough"}] + TYPICAL),
    ]:
        sc = scene(effects)
        t = best(lambda: render_particle_field(sc), args.repeat)
        print(f"2048^2, 500 particles, {label:28s} {t:7.3f} s   ({t / base:6.1f} x baseline)")


if __name__ == "__main__":
    main()
