"""Measuring the image files of an experiment: one task per file, cached, in a process pool.

A task reads one file (all its frames), runs the segmentation pipeline on every frame,
writes the particle table and the QA overlay of each frame into the cache and commits
the entry (see :mod:`katimage.batch.cache`). The parent process only reads the cache,
so cache hits and fresh results follow the same path, and results do not depend on the
number of workers or on the order tasks finish in.

Interrupts: workers ignore SIGINT (the parent handles it for the whole process group);
on SIGINT/SIGTERM the parent records the signal, cancels queued tasks and waits for the
running ones (in serial mode: the image being measured), whose outputs are atomic; the
next run resumes from the cache.
"""

from __future__ import annotations

import os
import signal
import sys
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from katimage.batch.cache import cache_key, entry_paths, file_sha256, load_entry, store_meta

__all__ = ["ImageTask", "make_tasks", "measure_file", "run_tasks"]


@dataclass(frozen=True)
class ImageTask:
    """One image file to measure.

    Attributes
    ----------
    set_name : str
        "before" or the impact's name.
    path : str
        Absolute path of the file.
    rel_path : str
        Path relative to the experiment folder (what the report shows).
    px_um : float or None
        Calibration override [um/px].
    key : str
        Cache key.
    """

    set_name: str
    path: str
    rel_path: str
    px_um: float | None
    key: str


def make_tasks(experiment, pipeline_toml: str, version: str) -> list[ImageTask]:
    """The tasks of every image of an experiment, in report order (sets, then file names)."""
    tasks = []
    for s in experiment.image_sets:
        for p in s.files:
            px = experiment.px_um_for(p)
            try:
                digest = file_sha256(p)
            except OSError as exc:  # unreadable: the task reports it
                digest = f"unreadable:{exc}"
            rel = os.path.relpath(p, experiment.folder).replace(os.sep, "/")
            tasks.append(ImageTask(s.name, str(p), rel, px, cache_key(digest, pipeline_toml, px, version)))
    return tasks


_PIPELINES: dict[str, Any] = {}  # per-process: pipeline TOML -> built pipeline


def _pipeline(pipeline_toml: str):
    pipe = _PIPELINES.get(pipeline_toml)
    if pipe is None:
        from katimage.segment import Pipeline

        pipe = _PIPELINES[pipeline_toml] = Pipeline.loads(pipeline_toml, where="pipeline")
    return pipe


def measure_file(task: ImageTask, pipeline_toml: str, cache_dir: str, overlay_max_px: int = 1024) -> dict[str, Any]:
    """Measure one file into the cache and return its entry metadata.

    Parameters
    ----------
    task : ImageTask
    pipeline_toml : str
        Canonical TOML of the pipeline.
    cache_dir : str
    overlay_max_px : int
        Longest side of the QA overlay PNG.

    Returns
    -------
    dict
        ``status`` ("ok", "empty" or "failed"), ``error``, ``warnings``, ``frames``
        (``frame, name, px_um, calibration_source, h_px, w_px, n_particles``).
        User errors (unreadable file, no calibration ...) are cached like results;
        internal errors are returned with ``cacheable = False``.
    """
    from katimage.batch.overlay import flag_of, render_overlay
    from katimage.errors import KatimageError
    from katimage.imageio import read_micrographs

    cdir = Path(cache_dir)
    meta: dict[str, Any] = {"status": "ok", "error": None, "warnings": [], "frames": []}
    try:
        pipe = _pipeline(pipeline_toml)
        frames = read_micrographs(task.path, px_um=task.px_um)
        for mg in frames:
            res = pipe.run(mg.data, mg.px_um, name=mg.name, keep_intermediates=False)
            table = res.table
            csv_path, png_path = entry_paths(cdir, task.key, mg.frame)
            table.to_csv(csv_path)
            render_overlay(
                png_path, mg.data, res.labels, table["label"], flag_of(table["edge"], table["resolved"]),
                title=f"{task.rel_path}{f' [{mg.frame}]' if mg.n_frames > 1 else ''}", max_px=overlay_max_px,
            )
            meta["frames"].append({
                "frame": mg.frame, "name": mg.name, "px_um": mg.px_um, "calibration_source": mg.calibration_source,
                "h_px": int(mg.data.shape[0]), "w_px": int(mg.data.shape[1]), "n_particles": len(table), "overlay": True,
            })
            for w in list(mg.warnings) + list(getattr(res, "warnings", []) or []):
                if w not in meta["warnings"]:
                    meta["warnings"].append(w)
        if not any(f["n_particles"] for f in meta["frames"]):
            meta["status"] = "empty"
            meta["warnings"].append("no particles found in this image (counted as imaged area with zero particles)")
    except KatimageError as exc:
        meta.update(status="failed", error=str(exc), frames=[])
    except (MemoryError, RecursionError, ArithmeticError, ValueError, TypeError, IndexError, KeyError, OSError) as exc:
        meta.update(status="failed", error=f"internal error ({type(exc).__name__}: {exc}); please report it", frames=[])
        meta["cacheable"] = False
        return meta
    store_meta(cdir, task.key, meta)
    return meta


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C for everyone


#: the interrupting signal of the running run_tasks call, if one arrived
_INTERRUPTED: list[int] = []


def _on_signal(signum, frame):  # pragma: no cover - exercised by a subprocess test
    # Only record: an exception raised here could surface inside a finalizer or weakref
    # callback, where Python prints "Exception ignored ..." and drops it. The task loops
    # poll the record and stop cleanly (after the image being measured in serial mode).
    _INTERRUPTED.append(signum)


def _check_interrupt() -> None:
    if _INTERRUPTED:
        raise KeyboardInterrupt(f"signal {_INTERRUPTED[0]}")


def run_tasks(
    tasks: list[ImageTask],
    pipeline_toml: str,
    cache_dir: Path,
    *,
    workers: int | None = None,
    force: bool = False,
    progress: Callable[[int], Any] | None = None,
    overlay_max_px: int = 1024,
) -> tuple[list[dict[str, Any]], int]:
    """Measure every task (cache first), in parallel when ``workers > 1``.

    Parameters
    ----------
    tasks : list of ImageTask
    pipeline_toml : str
    cache_dir : Path
    workers : int, optional
        Process count (default ``os.cpu_count()``); 1 runs in this process.
    force : bool
        Ignore the cache (every task is measured and its entry rewritten).
    progress : callable, optional
        Called with 1 after each finished task.

    Returns
    -------
    metas : list of dict
        Entry metadata in task order.
    n_hits : int
        Tasks served from the cache.
    """
    cache_dir.mkdir(parents=True, exist_ok=True)
    metas: list[dict[str, Any] | None] = [None] * len(tasks)
    todo = []
    for i, t in enumerate(tasks):
        meta = None if force else load_entry(cache_dir, t.key)
        if meta is None:
            todo.append(i)
        else:
            metas[i] = meta
            if progress:
                progress(1)
    n_hits = len(tasks) - len(todo)
    workers = (os.cpu_count() or 1) if workers is None else workers
    _INTERRUPTED.clear()
    old = ({sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
           if _main_thread() else {})
    try:
        from katimage.batch.executors import current

        if current() is not None and todo:  # --scheduler: an executor set by executors.use()
            def done(k, meta):
                metas[todo[k]] = meta
                if progress:
                    progress(1)

            current().map(measure_file, [(tasks[i], pipeline_toml, str(cache_dir), overlay_max_px) for i in todo],
                          on_done=done, poll=_check_interrupt)
        elif workers <= 1 or len(todo) <= 1:
            for i in todo:
                _check_interrupt()
                metas[i] = measure_file(tasks[i], pipeline_toml, str(cache_dir), overlay_max_px)
                if progress:
                    progress(1)
        else:
            pool = ProcessPoolExecutor(max_workers=min(workers, len(todo)), initializer=_worker_init)
            try:
                futures = {pool.submit(measure_file, tasks[i], pipeline_toml, str(cache_dir), overlay_max_px): i for i in todo}
                pending = set(futures)
                while pending:
                    _check_interrupt()
                    done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
                    for fut in done:
                        metas[futures[fut]] = fut.result()
                        if progress:
                            progress(1)
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
        _check_interrupt()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return [m for m in metas if m is not None], n_hits


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread() and sys.platform != "win32"
