"""A per-user disk cache of derived numerical tables (never of results).

Some tables cost a second or more to compute and depend only on the code and on fixed grid
constants: the edge-profile tables of :mod:`katimage.segment.edge_profile` (about 1 s per
process, paid again by every worker process and every CLI run). :func:`cached_arrays` keeps
them in one ``.npz`` file per key under the cache directory:

- ``$KATIMAGE_CACHE_DIR`` when set (``""`` or ``"none"``: no disk cache);
- else ``$XDG_CACHE_HOME/katimage``, else ``~/.cache/katimage`` (none without a home directory).

The key hashes the table's name, the source of the function that computes it, the bytes of
its inputs, and the versions of katimage, NumPy and SciPy, so a change in any of them
computes a new table. A file is written through :func:`katimage.imageio.atomic_write` (a
temporary name renamed into place: two processes computing at once leave one whole file). A
file that cannot be read is computed again; a directory that cannot be written leaves the
table in memory only. The arrays loaded are the bytes that were saved: results do not depend
on whether the cache was used.
"""

from __future__ import annotations

import hashlib
import inspect
import os
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["cache_dir", "cached_arrays"]


def cache_dir() -> Path | None:
    """The cache directory (module notes), or None when the disk cache is off."""
    env = os.environ.get("KATIMAGE_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "none") else Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    if not base:
        home = os.path.expanduser("~")
        if home == "~":  # no home directory known: no disk cache (never one relative to the cwd)
            return None
        base = os.path.join(home, ".cache")
    return Path(base) / "katimage"


def _key(name: str, compute: Callable, inputs: tuple) -> str | None:
    import scipy

    from katimage import __version__

    try:
        src = inspect.getsource(compute)
    except (OSError, TypeError):  # no source to key on: do not cache
        return None
    h = hashlib.sha256()
    for part in (name, src, __version__, np.__version__, scipy.__version__):
        h.update(part.encode())
        h.update(b"\0")
    for x in inputs:
        a = np.ascontiguousarray(x)
        h.update(str((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()[:24]


def cached_arrays(name: str, compute: Callable[[], tuple], inputs: tuple = ()) -> tuple[np.ndarray, ...]:
    """``compute()``'s tuple of arrays, from the disk cache when it holds them (module notes).

    Parameters
    ----------
    name : str
        The table's name (part of the file name and of the key).
    compute : callable
        Returns a tuple of ndarrays; its source code is part of the key.
    inputs : tuple of array_like
        Everything else the table depends on (grid constants): their bytes are part of the key.

    Returns
    -------
    tuple of ndarray
    """
    d = cache_dir()
    key = _key(name, compute, inputs) if d is not None else None
    path = d / f"{name}-{key}.npz" if key is not None else None
    if path is not None and path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                n = int(z["n"])
                arrays = tuple(z[f"a{i}"] for i in range(n))
            return arrays
        except Exception:  # noqa: BLE001 - a damaged or foreign file: compute it again
            pass
    arrays = tuple(np.asarray(a) for a in compute())
    if path is not None:
        from katimage.imageio import atomic_write

        try:
            with atomic_write(path, "wb") as fh:
                np.savez(fh, n=np.array(len(arrays)), **{f"a{i}": a for i, a in enumerate(arrays)})
        except OSError:  # OutputError included: read-only or full, the table stays in memory only
            pass
    return arrays
