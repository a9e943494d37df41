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
    f = tf.crowded_field(11, 0.15)  # the benchmark's first field of "random 15 %"
    t = default_pipeline().run(f.image, 1.0, keep_intermediates=False).table
    m = tf.match_truth(f.truth, np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5, np.asarray(t["d_um"]),
                       edge=np.asarray(t["edge"], bool))
    med = float(np.median(np.abs(m.rel_err)))
    recall, precision = len(m.truth_index) / m.n_true, len(m.truth_index) / m.n_counted
    assert med < 0.008 and recall > 0.995 and precision > 0.995, (med, recall, precision,
                                                                  float(t["limb_amp"][0]), float(t["curv_amp"][0]))
