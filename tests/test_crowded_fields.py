"""Sizes on the crowded, highlighted fields of the speed benchmark (``benchmarks/bench_segmentation.py``).

Scene: ``tests/_truth_fields.py`` (independent of katimage) with the benchmark's look: 4096^2,
about 5600 bright particles (lognormal, median 26 px, 16-60 px), random placement, 15 % in
touching or overlapping pairs, a specular highlight, texture, a dark halo, PSF 2.6 px, a
gradient and vignetting, shot and read noise, 8 bits, dust. The seed is the benchmark's
first field of "random 15 %". Nothing is told but the pixel size.

On this field the curvature term of the edge model once took the highlights' bulge for a
thickness profile (limb -0.92, curvature 0.91 of its bound; module notes of
:mod:`katimage.segment.edge_profile`): the median |ECD error| went from 0.60 to 1.85 %.
Measured now: 0.60 %, recall 1.000, precision 0.9994.
"""

from __future__ import annotations

import _truth_fields as tf
import numpy as np
import pytest

from katimage.segment import default_pipeline


@pytest.mark.slow
def test_highlighted_crowded_field_keeps_its_sizes():
    rng = np.random.default_rng(11)
    d = tf.lognormal_diameters(rng, 5600, 26.0, 1.35, min_px=16.0)
    d = np.where(d > 60.0, 60.0 * rng.uniform(0.8, 1.0, d.size), d)
    f = tf.render_field((4096, 4096), diameters_px=d, touching=0.15, overlap=(0.0, 0.15), gap_px=1.5,
                        placement="random", psf_sigma_px=2.6, polarity="bright", halo="dark", highlight=0.6,
                        texture=0.12, gradient=0.3, vignetting=0.25, photons=2000.0, read_sd=0.01, bits=8,
                        dust=0.02, seed=11)
    t = default_pipeline().run(f.image, 1.0, keep_intermediates=False).table
    m = tf.match_truth(f.truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                       edge=np.asarray(t["edge"], bool))
    med = float(np.median(np.abs(m.rel_err)))
    recall, precision = len(m.truth_index) / m.n_true, len(m.truth_index) / m.n_counted
    assert med < 0.008 and recall > 0.995 and precision > 0.995, (med, recall, precision,
                                                                  float(t["limb_amp"][0]), float(t["curv_amp"][0]))
