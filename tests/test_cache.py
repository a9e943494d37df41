"""The disk cache of derived tables (katimage._cache) and the edge-profile tables it holds."""

from __future__ import annotations

import os

import numpy as np

from katimage import _cache


def _table(calls):
    def compute():
        calls.append(1)
        x = np.linspace(0.0, 1.0, 7)
        return np.sin(x), np.outer(x, x)

    return compute


def test_second_call_loads_the_same_bytes_without_computing(tmp_path, monkeypatch):
    monkeypatch.setenv("KATIMAGE_CACHE_DIR", str(tmp_path / "c"))
    calls = []
    a = _cache.cached_arrays("t", _table(calls), (np.arange(3),))
    b = _cache.cached_arrays("t", _table(calls), (np.arange(3),))
    assert len(calls) == 1
    assert all(x.tobytes() == y.tobytes() and x.shape == y.shape for x, y in zip(a, b))
    assert len(list((tmp_path / "c").glob("t-*.npz"))) == 1 and not list((tmp_path / "c").glob(".*.part"))


def test_other_inputs_make_another_key(tmp_path, monkeypatch):
    monkeypatch.setenv("KATIMAGE_CACHE_DIR", str(tmp_path))
    calls = []
    _cache.cached_arrays("t", _table(calls), (np.arange(3),))
    _cache.cached_arrays("t", _table(calls), (np.arange(4),))
    assert len(calls) == 2 and len(list(tmp_path.glob("t-*.npz"))) == 2


def test_off_damaged_and_unwritable_caches_still_give_the_table(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setenv("KATIMAGE_CACHE_DIR", "none")
    assert _cache.cache_dir() is None
    ref = _cache.cached_arrays("t", _table(calls))
    _cache.cached_arrays("t", _table(calls))
    assert len(calls) == 2
    monkeypatch.setenv("KATIMAGE_CACHE_DIR", str(tmp_path))
    _cache.cached_arrays("t", _table(calls))
    (f,) = tmp_path.glob("t-*.npz")
    f.write_bytes(b"not a zip file")
    again = _cache.cached_arrays("t", _table(calls))
    assert len(calls) == 4 and all(np.array_equal(x, y) for x, y in zip(again, ref))
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("KATIMAGE_CACHE_DIR", str(blocker / "sub"))  # a directory under a file: cannot be made
    out = _cache.cached_arrays("t", _table(calls))
    assert len(calls) == 5 and all(np.array_equal(x, y) for x, y in zip(out, ref))


def test_default_directory_follows_xdg(monkeypatch, tmp_path):
    monkeypatch.delenv("KATIMAGE_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert _cache.cache_dir() == tmp_path / "katimage"


def test_edge_tables_from_the_cache_are_the_computed_ones():
    from katimage.segment import edge_profile as ep

    assert os.environ.get("KATIMAGE_CACHE_DIR")  # the session's own (conftest)
    cached = ep._disc_tables()
    fresh = ep._compute_disc_tables()
    assert all(c.tobytes() == f.tobytes() for c, f in zip(cached, fresh))
    assert not any(c.flags.writeable for c in cached)


def test_no_home_directory_means_no_disk_cache(monkeypatch):
    monkeypatch.delenv("KATIMAGE_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(_cache.os.path, "expanduser", lambda p: p)
    assert _cache.cache_dir() is None
