"""Executors (katimage.batch.executors): same results serial, in a process pool and on dask.distributed."""

from __future__ import annotations

import builtins
import json
import os
import shutil
from pathlib import Path

import pytest

from katimage.batch.executors import DaskExecutor, ProcessExecutor, SerialExecutor, dask_client, make_executor
from katimage.cli.main import main
from katimage.errors import ConfigError

SAMPLE = Path(__file__).resolve().parents[1] / "sample_images" / "kat"
distributed = pytest.importorskip("distributed", reason="dask.distributed not installed (pip install 'katimage[dask]')")


def _square(x):
    return x * x


def _die_once(marker: str, x: int) -> int:
    """Kill the worker process the first time (no marker yet), succeed on the retry."""
    if not os.path.exists(marker):
        Path(marker).write_text("died")
        os._exit(1)
    return x + 1


def _disc_scene(seed, shape, n):
    """A uint8 mosaic of n discs drawn with numpy (tests/_mosaic_scene.py)."""
    import numpy as np

    from _mosaic_scene import place_discs, render

    ys, xs, ds = place_discs(shape, n, np.random.default_rng(seed), gap_px=4.0)
    return render(shape, ys, xs, ds, seed=seed)


@pytest.fixture(scope="module")
def client():
    c = dask_client("local-dask", n_workers=2)
    yield c
    cluster = c._katimage_cluster
    c.close()
    cluster.close()


def test_same_results_on_every_executor(client):
    calls = [(i,) for i in range(7)]
    want = [i * i for i in range(7)]
    done = []
    assert SerialExecutor().map(_square, calls, on_done=lambda i, r: done.append(i)) == want
    assert sorted(done) == list(range(7))
    assert ProcessExecutor(2).map(_square, calls) == want
    assert DaskExecutor(client).map(_square, calls) == want


def test_a_dead_worker_has_its_task_retried(client, tmp_path):
    marker = str(tmp_path / "died")
    out = DaskExecutor(client).map(_die_once, [(marker, 1)])
    assert out == [2] and Path(marker).read_text() == "died"


def test_without_dask_the_message_says_how_to_install(monkeypatch):
    real = builtins.__import__

    def no_dask(name, *a, **k):
        if name.split(".")[0] in ("distributed", "dask"):
            raise ImportError(name)
        return real(name, *a, **k)

    monkeypatch.setattr(builtins, "__import__", no_dask)
    with pytest.raises(ConfigError, match=r"pip install 'katimage\[dask\]'"):
        make_executor("local-dask")
    with pytest.raises(ConfigError, match="tcp://HOST:8786"):
        dask_client("nonsense")


@pytest.mark.skipif(not SAMPLE.is_dir(), reason="sample_images/kat not in this checkout")
def test_batch_on_local_dask_equals_local_run(tmp_path):
    folder = tmp_path / "kat"
    shutil.copytree(SAMPLE, folder, ignore=shutil.ignore_patterns("katimage-results"))
    assert main([str(folder), "--out", str(tmp_path / "local"), "--no-progress"]) == 0
    assert main([str(folder), "--out", str(tmp_path / "dask"), "--no-progress", "--scheduler", "local-dask"]) == 0
    a, b = (json.loads((tmp_path / d / "report.json").read_text()) for d in ("local", "dask"))
    assert b["run"]["images_measured"] == a["run"]["images_measured"] > 0
    a.pop("run"), b.pop("run")
    assert a == b
    for name in ("particles.csv", "psd.csv"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "dask" / name).read_bytes(), name
    # the cache is the source of truth: a second dask run measures nothing
    assert main([str(folder), "--out", str(tmp_path / "dask"), "--no-progress", "--scheduler", "local-dask"]) == 0
    c = json.loads((tmp_path / "dask" / "report.json").read_text())
    assert c["run"]["images_measured"] == 0 and c["run"]["cache_hits"] > 0


def test_mosaic_tiles_on_a_local_cluster_equal_the_loop(client):
    import numpy as np

    from katimage.mosaic import measure_mosaic

    img = _disc_scene(11, (500, 520), 250)
    loop = measure_mosaic(img, 0.5, tile_px=128, halo_px=48).table
    dist = measure_mosaic(img, 0.5, tile_px=128, halo_px=48, scheduler=client).table
    assert len(loop) == len(dist) > 200
    for c in loop.columns:
        np.testing.assert_array_equal(loop[c], dist[c], err_msg=c)


def test_killing_a_worker_during_a_mosaic_run_does_not_change_the_table(client):
    import signal
    import threading
    import time

    import numpy as np

    from katimage.mosaic import measure_mosaic

    img = _disc_scene(5, (640, 640), 350)
    want = measure_mosaic(img, 0.5, tile_px=96, halo_px=48).table
    before = set(client.scheduler_info()["workers"])
    out = {}
    th = threading.Thread(target=lambda: out.update(t=measure_mosaic(img, 0.5, tile_px=96, halo_px=48, scheduler=client).table))
    th.start()
    deadline = time.time() + 30
    busy = []
    while time.time() < deadline and not busy:
        busy = [w for w, tasks in client.processing().items() if tasks]
        time.sleep(0.01)
    victim = busy[0]
    pid = client.run(os.getpid, workers=[victim])[victim]
    os.kill(pid, signal.SIGKILL)  # the worker process dies mid-task
    th.join(120)
    client.wait_for_workers(2, timeout=60)
    assert victim not in set(client.scheduler_info()["workers"]) and len(before) == 2  # the nanny started a new one
    got = out["t"]
    assert len(got) == len(want)
    for c in want.columns:
        np.testing.assert_array_equal(got[c], want[c], err_msg=c)
