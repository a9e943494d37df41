"""Non-round particles drawn outside the package (tests/_shape_fields.py): the edge model is a disc's.

The optics of the edge fit are measured on round particles only, and elongated particles keep
the grey-level integral (``plugins/stages/measure.py``, module notes). Before, a field of
ellipses of aspect 1.2-2.0 gave a fitted blur of 2.2 px for a true 1.0 and ``d_um`` -3 to -7 %,
status ok. The default pipeline is told the pixel size only.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from _shape_fields import render
from katimage.segment import default_pipeline


def _errors(img, truth):
    t = default_pipeline().run(img, 1.0, keep_intermediates=False).table
    y, x = np.asarray(t["y_um"]) - 0.5, np.asarray(t["x_um"]) - 0.5
    dist, i = cKDTree(truth[:, :2]).query(np.c_[y, x])
    ok = (dist < 0.3 * truth[i, 2]) & np.asarray(t["resolved"], bool) & ~np.asarray(t["edge"], bool)
    return np.asarray(t["d_um"])[ok] / truth[i[ok], 2] - 1, np.asarray(t["d_method"])[ok], np.unique(i[ok]).size


@pytest.mark.slow
@pytest.mark.parametrize("aspect, method", [((1.2, 2.0), "integral"), ((1.0, 1.6), None)])
def test_elliptical_particles_are_sized_within_half_a_percent(aspect, method):
    """Measured (20 px/d): aspects 1.2-2.0 bias +0.07 %, median |error| 0.30 % (all by the integral:
    fewer than five round particles); 1.0-1.6 within 0.2 % per aspect class up to 1.3, -0.3 % at
    1.3-1.45 (edge fit), +0.03 % beyond (integral)."""
    img, truth = render(1, outline="ellipse", aspect=aspect)
    err, how, found = _errors(img, truth)
    assert found >= 0.98 * len(truth)
    assert abs(np.median(err)) < 0.005 and np.median(np.abs(err)) < 0.01, (np.median(err), np.median(np.abs(err)))
    if method:
        assert set(how) == {method}, set(how)
    else:
        assert {"edge", "integral"} <= set(how), set(how)


def test_round_particles_keep_the_edge_fit():
    img, truth = render(2, shape=(512, 512), outline="ellipse", aspect=(1.0, 1.0))
    err, how, _ = _errors(img, truth)
    assert set(how) == {"edge"} and abs(np.median(err)) < 0.003, (set(how), np.median(err))
