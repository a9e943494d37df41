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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from katimage.batch.cache import bytes_sha256, cache_key, entry_paths, file_sha256, load_entry, store_meta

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
        Cache key of the file's content when the task was made.
    version : str
        katimage version (part of the key).
    """

    set_name: str
    path: str
    rel_path: str
    px_um: float | None
    key: str
    magnification_table: str | None = None
    roi: Any = None
    detect_data_bar: bool = True
    version: str = ""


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
            mag = getattr(experiment, "magnification_table", None)
            roi = getattr(experiment, "roi", None)
            bar = getattr(experiment, "detect_data_bar", True)
            region = _region_key(mag, roi, bar)
            tasks.append(ImageTask(s.name, str(p), rel, px, cache_key(digest, pipeline_toml + region, px, version),
                                   str(mag) if mag is not None else None, roi, bar, version))
    return tasks


def _region_key(mag, roi, bar: bool) -> str:
    """What besides the pipeline decides a measurement: calibration table, roi (for the cache key)."""
    if mag is None and roi is None and bar:
        return ""
    parts = [f"\n# detect_data_bar = {bar}"]
    if mag is not None:
        try:
            parts.append(f"# magnification_table = {file_sha256(mag)}")
        except OSError as exc:
            parts.append(f"# magnification_table = unreadable:{exc}")
    if roi is not None:
        if isinstance(roi, tuple):
            parts.append(f"# roi = {roi}")
        else:
            try:
                parts.append(f"# roi mask = {file_sha256(roi)}")
            except OSError as exc:
                parts.append(f"# roi mask = unreadable:{exc}")
    return "\n".join(parts)


#: what every frame of a sizing entry records (the report reads these)
FRAME_KEYS = ("frame", "name", "px_um", "calibration_source", "h_px", "w_px", "n_particles", "overlay")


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
        ``key``: the cache key of the bytes measured. The file is read once and those
        bytes are hashed and decoded, so a file replaced during the run is cached under
        the key of the content actually measured, never under the old one.
        User errors (unreadable file, no calibration ...) are cached like results;
        internal errors are returned with ``cacheable = False``.
    """
    from katimage.overlay import flag_of, render_overlay
    from katimage.errors import ImageReadError, KatimageError, OutputError
    from katimage.imageio import display_name, read_micrographs
    from katimage.segment.roi import run_pipeline
    from katimage.verdict import as_dict, from_dict, worst_status

    cdir = Path(cache_dir)
    meta: dict[str, Any] = {"status": "ok", "error": None, "warnings": [], "frames": []}
    key = task.key
    try:
        pipe = _pipeline(pipeline_toml)
        try:
            raw = Path(task.path).read_bytes()
        except OSError as exc:
            raise ImageReadError(f"{task.path}: cannot read the file ({exc.strerror or exc})") from None
        if task.version:  # the key of the bytes measured (the file may have changed since the task was made)
            region = _region_key(task.magnification_table, task.roi, task.detect_data_bar)
            key = cache_key(bytes_sha256(raw), pipeline_toml + region, task.px_um, task.version)
            if key != task.key:
                meta["warnings"].append("the file changed during the run; the content read now was measured")
        frames = read_micrographs(task.path, px_um=task.px_um, data=raw, magnification_table=task.magnification_table)
        del raw
        for mg in frames:
            res = run_pipeline(pipe, mg.data, mg.px_um, name=mg.name, roi=task.roi, detect_bar=task.detect_data_bar,
                               keep_intermediates=False)
            table = res.table
            csv_path, png_path = entry_paths(cdir, key, mg.frame)
            text = table.to_csv(csv_path)
            render_overlay(
                png_path, res.image, res.labels, table["label"], flag_of(table["edge"], table["resolved"]),
                title=f"{display_name(task.rel_path)}{f' [{mg.frame}]' if mg.n_frames > 1 else ''}", max_px=overlay_max_px,
            )
            meta["frames"].append({
                "frame": mg.frame, "name": mg.name, "px_um": mg.px_um, "calibration_source": mg.calibration_source,
                "h_px": int(res.labels.shape[0]), "w_px": int(res.labels.shape[1]), "n_particles": len(table), "overlay": True,
                "verdict": worst_status(res.findings), "findings": [as_dict(f) for f in res.findings],
                "roi": res.info.get("roi"),
                "csv_sha256": bytes_sha256(text.encode("utf-8", "surrogateescape")), "png_sha256": file_sha256(png_path),
            })
            for w in list(mg.warnings) + list(getattr(res, "warnings", []) or []) + [f.line() for f in res.findings]:
                if w not in meta["warnings"]:
                    meta["warnings"].append(w)
        meta["verdict"] = worst_status(from_dict(d) for f in meta["frames"] for d in f["findings"])
        if not any(f["n_particles"] for f in meta["frames"]):
            meta["status"] = "empty"
            meta["warnings"].append("no particles found in this image (counted as imaged area with zero particles)")
    except OutputError:
        raise  # the results folder cannot be written: the run stops, the entries stored so far stay
    except KatimageError as exc:
        meta.update(status="failed", error=str(exc), frames=[])
    except (MemoryError, RecursionError, ArithmeticError, ValueError, TypeError, IndexError, KeyError, OSError) as exc:
        meta.update(status="failed", error=f"internal error ({type(exc).__name__}: {exc}); please report it", frames=[])
        meta["cacheable"] = False
        meta["key"] = key
        return meta
    store_meta(cdir, key, meta)
    meta["key"] = key
    return meta


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C for everyone
    die_with_parent()


#: prctl option: signal delivered to this process when its parent dies (linux/prctl.h)
_PR_SET_PDEATHSIG = 1


def die_with_parent(poll_s: float = 1.0) -> str:
    """Make this (worker) process end when its parent process dies, even by kill -9.

    On Linux the kernel does it: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``. Elsewhere (or
    if prctl fails) a daemon thread polls the parent's pid every ``poll_s`` seconds and
    exits the process when it changes. Outputs are atomic, so a killed worker leaves at
    most a ``*.part`` file, which the next run sweeps.

    Returns
    -------
    str
        "prctl" or "watch thread".
    """
    import threading

    parent = os.getppid()
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent died before prctl took effect
                    os._exit(1)
                return "prctl"
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        import time

        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="katimage-parent-watch", daemon=True).start()
    return "watch thread"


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
        meta = None if force else load_entry(cache_dir, t.key, FRAME_KEYS)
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
        from katimage.batch.executors import ProcessExecutor, SerialExecutor, current

        if current() is not None:  # --scheduler: an executor set by executors.use()
            ex = current()
        elif workers <= 1 or len(todo) <= 1:
            ex = SerialExecutor()
        else:
            ex = ProcessExecutor(workers, initializer=_worker_init)

        def done(k, meta):
            metas[todo[k]] = meta
            if progress:
                progress(1)

        if todo:
            ex.map(measure_file, [(tasks[i], pipeline_toml, str(cache_dir), overlay_max_px) for i in todo],
                   on_done=done, poll=_check_interrupt)
        _check_interrupt()
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    return [m for m in metas if m is not None], n_hits


def _main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread() and sys.platform != "win32"
