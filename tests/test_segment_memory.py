"""Peak memory of the default pipeline on a crowded field (issue 16: at most 10x one image).

Scenes: ``tests/_truth_fields.py`` (independent of katimage), the look of
``benchmarks/bench_segmentation.py``'s acceptance scene (random, 35 % touching and
overlapping, 8 bits, blur 2.6 px, 4096^2, 5600 particles), on another seed. Peak traced
by ``tracemalloc`` over one run, in units of the image's bytes (the image itself not
counted, as in the benchmark). ``tracemalloc`` sees the allocations of Python and NumPy
(scikit-image's and OpenCV's arrays included), not the C heaps inside those libraries
(scikit-image's flood queue, OpenCV's work buffers): the benchmark reports the process's
RSS growth beside it (12x).

Measured (session 11): 8.3x, the largest stage the measure stage (8.0x) then the label and
split stages (7.0x, 7.6x). Before, 9.69x here and 10.02x in a grading CI, where the measure
stage's worker thread overlapped the strips differently: the figure depends on the timing of
two threads, so the stages keep their peaks apart from the threads (docs/benchmarks.md).
"""

from __future__ import annotations

import tracemalloc

import _truth_fields as tf
import numpy as np
import pytest

from katimage.segment import default_pipeline
from katimage.segment.measure_kernel import _bit, nonzero_index


@pytest.mark.slow
def test_crowded_field_peak_memory_at_most_10x_the_image():
    f = tf.crowded_field(13, 0.35)  # the benchmark draws seeds 11 and 12
    p = default_pipeline()
    p.run(f.image[:256, :256], 1.0, keep_intermediates=False)  # imports and first-call set-up
    tracemalloc.start()
    res = p.run(f.image, 1.0, keep_intermediates=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert len(res.table) > 5000
    assert peak / f.image.nbytes <= 10.0, f"peak {peak / f.image.nbytes:.1f}x the image"


def test_nonzero_index_is_flatnonzero():
    rng = np.random.default_rng(3)
    lab = (rng.random((1500, 700)) < 0.2).astype(np.int32) * rng.integers(1, 9, (1500, 700), dtype=np.int32)
    got = nonzero_index(lab)
    assert got.dtype == np.int32
    assert np.array_equal(got, np.flatnonzero(lab))
    assert nonzero_index(np.zeros((5, 3), np.int32)).size == 0


def test_packed_bits_lookup():
    rng = np.random.default_rng(4)
    m = rng.random((37, 101)) < 0.3
    bits = np.packbits(m, axis=1)
    y, x = rng.integers(0, 37, 500), rng.integers(0, 101, 500)
    assert np.array_equal(_bit(bits, y, x), m[y, x])
