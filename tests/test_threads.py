"""One image's analysis in several threads gives the same table as in one (katimage._threads)."""

from __future__ import annotations

import numpy as np
import pytest
from _truth_fields import render_field

from katimage._threads import ENV, n_threads
from katimage.errors import ConfigError
from katimage.segment import default_pipeline


def _table(monkeypatch, threads):
    monkeypatch.setenv(ENV, str(threads))
    f = render_field((768, 768), d_median_px=10, gsd=1.15, coverage=0.3, touching=0.35, ratio_min=0.2,
                     polarity="dark", halo="bright", psf_sigma_px=1.5, seed=12)
    return default_pipeline().run(f.image, 0.5, keep_intermediates=False).table


def test_tables_identical_for_1_and_n_threads(monkeypatch):
    one = _table(monkeypatch, 1)
    assert len(one) > 500  # several blocks of profiles with 3 threads
    for threads in (2, 3):
        many = _table(monkeypatch, threads)
        assert many.columns == one.columns
        for c in one.columns:
            a, b = np.asarray(one[c]), np.asarray(many[c])
            assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f"{c} differs with {threads} threads"


def test_thread_count_from_the_environment(monkeypatch):
    monkeypatch.setenv(ENV, "3")
    assert n_threads() == 3
    monkeypatch.delenv(ENV)
    assert n_threads() >= 1
    for bad in ("0", "two", "-1"):
        monkeypatch.setenv(ENV, bad)
        with pytest.raises(ConfigError, match=ENV):
            n_threads()
