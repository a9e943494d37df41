"""``katimage measure`` shares the frames of one stack between its processes (issue 16: the ISO stack).

With fewer files than processes, a multi-page stack is cut into runs of frames measured in
the process pool; the CSV and its sidecar must be the bytes of the serial run, in frame
order. Scenes: ``tests/_segment_scenes.py``.
"""

from __future__ import annotations

import numpy as np
import tifffile

from katimage.cli.main import main
from katimage.cli.measure import frame_chunks, merge_records

from _segment_scenes import grid_disks, render


def test_stack_frames_in_two_processes_give_the_serial_bytes(tmp_path, capsys):
    rng = np.random.default_rng(5)
    frames = []
    for k in range(5):
        y, x, d, shape = grid_disks(rng, 3 + k % 2, 14.0, 40.0)
        img, _ = render(y, x, d, shape, rng)
        frames.append(np.clip(img[:120, :120], 0, 255).astype(np.uint8))
    stack = tmp_path / "stack.tif"
    tifffile.imwrite(stack, np.stack(frames))
    assert frame_chunks([str(stack)], 2) == [(0, range(0, 2)), (0, range(2, 4)), (0, range(4, 5))]
    outs = {}
    for n in (1, 2):
        out = tmp_path / f"w{n}.csv"
        assert main(["measure", str(stack), "--px-um", "0.5", "--csv", str(out), "--workers", str(n)]) == 0
        capsys.readouterr()
        outs[n] = (out.read_bytes(), (tmp_path / f"w{n}.images.csv").read_bytes())
    assert outs[1] == outs[2]
    assert outs[1][1].count(b"stack") == 5  # every frame in the sidecar


def test_frame_runs_only_for_fewer_files_than_processes(tmp_path):
    a, b = tmp_path / "a.tif", tmp_path / "b.tif"
    tifffile.imwrite(a, np.zeros((6, 8, 8), np.uint8))
    tifffile.imwrite(b, np.zeros((8, 8), np.uint8))
    assert frame_chunks([str(a), str(b)], 2) == [(0, None), (1, None)]
    assert frame_chunks([str(a), str(b)], 4) == [(0, range(0, 2)), (0, range(2, 4)), (0, range(4, 6)), (1, None)]


def test_a_failed_run_of_frames_fails_the_file_as_one_task_would():
    ok = {"tables": ["t0"], "images": ["i0"], "verdicts": ["v0"], "lines": ["l0"], "failed": False}
    bad = {"tables": [], "images": ["failed"], "verdicts": ["vf"], "lines": ["l1", "failed: x"], "failed": True}
    later = {"tables": ["t2"], "images": ["i2"], "verdicts": ["v2"], "lines": ["l2"], "failed": False}
    m = merge_records([ok, bad, later])
    assert m["failed"] and m["tables"] == [] and m["images"] == ["failed"] and m["lines"] == ["l0", "l1", "failed: x"]
    m = merge_records([ok, later])
    assert not m["failed"] and m["tables"] == ["t0", "t2"] and m["lines"] == ["l0", "l2"]
