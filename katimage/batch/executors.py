"""Executors: one task interface, run serially, in a local process pool, or on dask.distributed.

A task is a picklable callable with its arguments (the batch's per-image task is
:func:`katimage.batch.images.measure_file`: it reads one image, measures it and writes its
content-hashed cache entry). An executor runs a list of such calls and returns the results
in call order; where a call runs does not change its result, so every executor gives the
same bytes. The cache stays the source of truth: an interrupted run (any executor) resumes
from the entries already written.

- :class:`SerialExecutor`: in this process;
- :class:`ProcessExecutor`: a local ``ProcessPoolExecutor`` (the batch's default);
- :class:`DaskExecutor`: a ``dask.distributed`` client (``local-dask``: a
  ``LocalCluster``; ``tcp://HOST:8786``: a running scheduler). A task whose worker dies is
  rescheduled on another worker (dask's ``allowed_failures``), and each task is also
  submitted with ``retries``. On a cluster the experiment folder (images and results) must
  be at the same path on every worker.

:func:`use` sets the executor the batch's ``run_tasks`` uses (a context manager), so the
runner's signature does not change.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Callable, Iterator, Sequence

from katimage.errors import ConfigError

__all__ = ["Executor", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor", "dask_client",
           "use", "current", "DASK_HINT"]

DASK_HINT = "pip install 'katimage[dask]'"
_CURRENT: contextvars.ContextVar["Executor | None"] = contextvars.ContextVar("katimage_executor", default=None)


class Executor:
    """Runs calls ``fn(*args)`` and returns their results in call order."""

    name = "executor"

    def map(self, fn: Callable, calls: Sequence[tuple], on_done: Callable[[int, Any], Any] | None = None,
            poll: Callable[[], Any] | None = None) -> list:
        """Results of ``fn(*args)`` for each ``args`` in ``calls`` (in order).

        ``on_done(i, result)`` is called as each call finishes; ``poll()`` between waits (it may
        raise, e.g. on an interrupt, to stop the run).
        """
        raise NotImplementedError

    def close(self) -> None:
        """Release workers (no-op for executors that own none)."""


class SerialExecutor(Executor):
    name = "serial"

    def map(self, fn, calls, on_done=None, poll=None):
        out = []
        for i, args in enumerate(calls):
            if poll:
                poll()
            out.append(fn(*args))
            if on_done:
                on_done(i, out[-1])
        return out


def _worker_init(initializer: Callable | None) -> None:
    """A worker process: one thread per image (:mod:`katimage._threads`), then ``initializer``."""
    from katimage._threads import single_threaded

    single_threaded()
    if initializer is not None:
        initializer()


def _one_thread_call(fn: Callable, *args):
    """``fn(*args)`` in a dask worker: one thread per image there too (the workers fill the cores)."""
    from katimage._threads import single_threaded

    single_threaded()
    return fn(*args)


class ProcessExecutor(Executor):
    """A local process pool of ``workers`` processes (``initializer`` runs in each)."""

    name = "local"

    def __init__(self, workers: int | None = None, initializer: Callable | None = None) -> None:
        self.workers = workers or (os.cpu_count() or 1)
        self.initializer = initializer

    def map(self, fn, calls, on_done=None, poll=None):
        out: list = [None] * len(calls)
        pool = ProcessPoolExecutor(max_workers=max(1, min(self.workers, len(calls))), initializer=_worker_init,
                                   initargs=(self.initializer,))
        try:
            futs = {pool.submit(fn, *args): i for i, args in enumerate(calls)}
            pending = set(futs)
            while pending:
                if poll:
                    poll()
                done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
                for f in done:
                    out[futs[f]] = f.result()
                    if on_done:
                        on_done(futs[f], out[futs[f]])
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return out


def dask_client(spec: str, n_workers: int = 2):
    """A ``dask.distributed.Client``: ``"local-dask"`` starts a LocalCluster of ``n_workers``
    single-threaded worker processes; ``"tcp://HOST:PORT"`` connects to a running scheduler."""
    if spec != "local-dask" and "://" not in spec:
        raise ConfigError(f"--scheduler {spec!r}: expected local, serial, local-dask or tcp://HOST:8786")
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ConfigError(f"--scheduler {spec} needs dask.distributed: {DASK_HINT}") from None
    if spec == "local-dask":
        cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
        client = Client(cluster)
        client._katimage_cluster = cluster
        return client
    try:
        return Client(spec, timeout=20)
    except OSError as exc:
        raise ConfigError(f"--scheduler {spec}: cannot reach the dask scheduler ({exc}); start it with "
                          "'dask scheduler' and workers with 'dask worker HOST:8786'") from None


class DaskExecutor(Executor):
    """Tasks as dask.distributed futures (``retries`` per task; dead workers' tasks rescheduled)."""

    name = "dask"

    def __init__(self, client, retries: int = 2, owns_client: bool = False) -> None:
        self.client, self.retries, self.owns = client, retries, owns_client

    def map(self, fn, calls, on_done=None, poll=None):
        from distributed import wait as dwait

        futs = [self.client.submit(_one_thread_call, fn, *args, pure=False, retries=self.retries) for args in calls]
        index = {f.key: i for i, f in enumerate(futs)}
        out: list = [None] * len(calls)
        pending = set(futs)
        try:
            while pending:
                if poll:
                    poll()
                try:
                    res = dwait(list(pending), timeout=0.5, return_when="FIRST_COMPLETED")
                except TimeoutError:  # nothing finished within 0.5 s: poll again
                    continue
                for f in res.done:
                    i = index[f.key]
                    out[i] = f.result()
                    if on_done:
                        on_done(i, out[i])
                pending = set(res.not_done)
        except BaseException:
            self.client.cancel(list(pending))
            raise
        return out

    def close(self) -> None:
        if self.owns:
            cluster = getattr(self.client, "_katimage_cluster", None)
            self.client.close()
            if cluster is not None:
                cluster.close()


def make_executor(spec: str | None, workers: int | None = None, initializer: Callable | None = None) -> Executor:
    """The executor named by ``--scheduler``: serial, local (process pool), local-dask or tcp://HOST:PORT."""
    if spec in (None, "local"):
        return ProcessExecutor(workers, initializer) if (workers or os.cpu_count() or 1) > 1 else SerialExecutor()
    if spec == "serial":
        return SerialExecutor()
    return DaskExecutor(dask_client(spec, n_workers=workers or 2), owns_client=True)


def current() -> Executor | None:
    """The executor set by :func:`use` (None: the batch chooses from ``workers``)."""
    return _CURRENT.get()


@contextlib.contextmanager
def use(executor: Executor) -> Iterator[Executor]:
    """Run the batch's tasks on ``executor`` inside the ``with`` block (closed at the end)."""
    token = _CURRENT.set(executor)
    try:
        yield executor
    finally:
        _CURRENT.reset(token)
        executor.close()
