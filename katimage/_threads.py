"""Threads for the block-parallel parts of one image's analysis.

numpy releases the GIL in its array loops, so independent blocks of particles (the
edge-profile fits) run in parallel threads on one image. The count is the CPUs this
process may use, or ``KATIMAGE_THREADS``; the batch's worker processes set it to 1 (one
process per core already fills the machine). Results do not depend on it: every block is
computed alone, in the same way, whichever thread runs it.
"""

from __future__ import annotations

import os

from katimage.errors import ConfigError

__all__ = ["n_threads", "ENV"]

ENV = "KATIMAGE_THREADS"


def n_threads() -> int:
    """Threads for one image: ``KATIMAGE_THREADS`` if set, else the CPUs available to this process."""
    v = os.environ.get(ENV)
    if v is not None and v.strip():
        try:
            n = int(v)
        except ValueError:
            n = 0
        if n < 1:
            raise ConfigError(f"environment variable {ENV}={v!r}: expected a whole number >= 1 "
                              f"(threads per image); unset it to use every CPU")
        return n
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def single_threaded() -> None:
    """Initializer of a batch worker process: one thread per image (the processes fill the cores)."""
    os.environ.setdefault(ENV, "1")
