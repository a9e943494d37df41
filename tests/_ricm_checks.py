"""Shared checks of rendered RICM contacts (used by test_ricm and test_synth_ricm)."""

from __future__ import annotations

import numpy as np
import pytest

from katimage.ricm.profile import radial_profile


def assert_dark_zone_radius(img, cy, cx, px_um, a0_um, *, r_max_um=8.0):
    """A noise-free, blur-free contact: flat plateau inside a0, first deviating pixel and profile edge at a0.

    Parameters
    ----------
    img : (M, N) ndarray
    cy, cx : float
        Contact centre [px].
    px_um, a0_um : float
    """
    yy, xx = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    r = np.hypot(yy - cy, xx - cx) * px_um
    level = img[r < a0_um - px_um].mean()
    assert np.ptp(img[r < a0_um - 0.8 * px_um]) < 1e-9  # flat contact plateau
    outside = r[np.abs(img - level) > 1e-6]
    assert outside.min() == pytest.approx(a0_um, abs=0.75 * px_um)  # first pixel off the plateau: the edge
    prof = radial_profile(img, (cy, cx), px_um, r_max_um, bin_um=0.5 * px_um)
    edge = prof.r_um[np.argmax(prof.mean > level + 1e-6)]
    assert edge == pytest.approx(a0_um, abs=px_um)
