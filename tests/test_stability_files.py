"""Issue 17, items 2-5 and 7: images, file names, outputs that cannot be written, cache and
interruption, synth guards. Scenes: numpy discs (test_stability_inputs.discs), no katimage.synth.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import tifffile

from katimage.table import read_csv
from test_stability_inputs import MATS, assert_one_line_error, discs, experiment, run_cli


def _csv_rows(path) -> int:
    return len(read_csv(path))


# --- item 2: images ------------------------------------------------------------------------------

def test_huge_float_values_are_measured_like_the_same_image(capsys, tmp_path):
    img = discs(n=6).astype(np.float64)
    tifffile.imwrite(tmp_path / "plain.tif", img)
    tifffile.imwrite(tmp_path / "huge.tif", img * 1e300)
    tifffile.imwrite(tmp_path / "tiny.tif", img * 1e-300)
    res = {}
    for name in ("plain", "huge", "tiny"):
        rc, out, err = run_cli(capsys, ["measure", tmp_path / f"{name}.tif", "--px-um", "1", "--csv", tmp_path / f"{name}.csv"])
        assert rc == 0, err
        res[name] = np.sort(read_csv(tmp_path / f"{name}.csv")["d_um"])
        if name != "plain":
            assert "scaled by 2^" in err
    assert len(res["plain"]) == 6
    for name in ("huge", "tiny"):
        np.testing.assert_allclose(res[name], res["plain"], rtol=1e-6)


def test_mixed_size_pages_are_all_measured_and_said(capsys, tmp_path):
    path = tmp_path / "mixed.tif"
    with tifffile.TiffWriter(path) as w:
        w.write(discs((160, 160), n=5, seed=1))
        w.write(discs((120, 200), n=4, seed=2))
    rc, out, err = run_cli(capsys, ["measure", path, "--px-um", "1", "--csv", tmp_path / "o.csv"])
    assert rc == 0, err
    t = read_csv(tmp_path / "o.csv")
    assert sorted(set(t["image"])) == ["mixed.tif[0]", "mixed.tif[1]"]
    assert np.count_nonzero(t["image"] == "mixed.tif[1]") == 4
    assert "another size" in err
    side = read_csv(tmp_path / "o.images.csv")
    assert list(side["image_w_px"]) == [160, 200]


def _tiff_with_bad_tag(path: Path) -> Path:
    """A TIFF whose Photometric tag has an invalid type and whose strip lies beyond the end."""
    tifffile.imwrite(path, discs())
    raw = bytearray(path.read_bytes())
    off = struct.unpack("<I", raw[4:8])[0]
    for i in range(struct.unpack("<H", raw[off:off + 2])[0]):
        e = off + 2 + 12 * i
        tag = struct.unpack("<H", raw[e:e + 2])[0]
        if tag == 262:
            raw[e + 2:e + 4] = struct.pack("<H", 99)
        if tag == 273:
            raw[e + 8:e + 12] = struct.pack("<I", 10**8)
    path.write_bytes(bytes(raw))
    return path


@pytest.mark.parametrize("damage", ["bad_tag", "truncated"])
def test_tifffile_log_lines_do_not_leak(capfd, tmp_path, damage):
    from katimage.cli.main import main

    path = tmp_path / "bad.tif"
    if damage == "bad_tag":
        _tiff_with_bad_tag(path)
    else:
        tifffile.imwrite(path, discs(), compression="zlib")
        path.write_bytes(path.read_bytes()[:300])
    good = tmp_path / "good.tif"
    tifffile.imwrite(good, discs())
    rc = main(["measure", str(path), str(good), "--px-um", "1", "--csv", str(tmp_path / "o.csv")])
    out, err = capfd.readouterr()
    assert rc == 1
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "bad.tif" in lines[0] and "not a readable TIFF" in lines[0], err
    assert _csv_rows(tmp_path / "o.csv") == 8  # the good file's particles are kept


def test_pixel_budget_refuses_before_decompressing(capsys, tmp_path, monkeypatch):
    tifffile.imwrite(tmp_path / "z.tif", np.zeros((400, 500), np.uint8), compression="zlib")
    import cv2
    from PIL import Image

    Image.fromarray(np.zeros((400, 500), np.uint8)).save(tmp_path / "z.png")
    monkeypatch.setenv("KATIMAGE_MAX_PIXELS", "100000")

    def no_decode(*args, **kwargs):
        raise AssertionError("decompressed an image over the pixel budget")

    monkeypatch.setattr(tifffile.TiffPageSeries, "asarray", no_decode)
    monkeypatch.setattr(cv2, "imdecode", no_decode)
    for name in ("z.tif", "z.png"):
        rc, out, err = run_cli(capsys, ["measure", tmp_path / name, "--px-um", "1", "--csv", tmp_path / "o.csv"])
        assert rc == 1
        line = [ln for ln in err.splitlines() if "failed" in ln and name in ln]
        assert len(line) == 1 and "pixel budget" in line[0] and "KATIMAGE_MAX_PIXELS" in line[0], err


def test_pixel_budget_real_20000_squared_zlib_tiff(tmp_path):
    """The adversarial case itself: a ~0.4 MB zlib TIFF of 20000^2 px is refused from its header."""
    from katimage.errors import ImageReadError
    from katimage.imageio import read_micrographs

    path = tmp_path / "big.tif"
    tile = np.zeros((512, 512), np.uint8)
    tifffile.imwrite(path, (tile for _ in range(40 * 40)), shape=(20480, 20480), dtype=np.uint8, tile=(512, 512),
                     compression="zlib")
    assert path.stat().st_size < 5_000_000
    with pytest.raises(ImageReadError, match="pixel budget"):
        read_micrographs(path, px_um=1.0)


@pytest.mark.parametrize("kind", ["1x1", "nan"])
def test_contact_refuses_1x1_and_nan_images(capsys, tmp_path, kind):
    path = tmp_path / f"{kind}.tif"
    if kind == "1x1":
        tifffile.imwrite(path, np.full((1, 1), 100, np.uint16))
    else:
        img = discs().astype(np.float32)
        img[5, 7] = np.nan
        tifffile.imwrite(path, img)
    rc, out, err = run_cli(capsys, ["contact", path, "--px-um", "0.1", "--diameter-um", "46", *MATS,
                                    "--csv", tmp_path / "c.csv"])
    assert rc == 1, err
    assert "Traceback" not in err
    line = [ln for ln in err.splitlines() if f"{kind}.tif: failed" in ln]
    assert len(line) == 1, err
    assert ("1 x 1 px" in line[0]) if kind == "1x1" else ("NaN" in line[0])


def test_batch_ricm_1x1_image_is_a_failed_file_not_a_crash(capsys, tmp_path):
    folder = experiment(tmp_path, extra='[ricm]\nimages = "ricm"\npx_um = 0.1\ndiameter_um = 46.0\n')
    (folder / "ricm").mkdir()
    tifffile.imwrite(folder / "ricm" / "tiny.tif", np.full((1, 1), 100, np.uint16))
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 1, err
    assert "Traceback" not in err
    rep = json.loads((folder / "katimage-results" / "report.json").read_text(encoding="utf-8"))
    row = [im for im in rep["images"] if im["set"] == "ricm"][0]
    assert row["status"] == "failed" and "1 x 1 px" in row["error"]
    assert rep["counts"]["sets"]["before"]["accepted"] > 0  # the sizing results are complete


@pytest.mark.parametrize("fmt", ["png", "tif"])
def test_palette_images_use_the_palettes_grey_values(tmp_path, fmt):
    from PIL import Image

    from katimage.imageio import read_micrographs

    index = discs(n=5)
    grey_inv = np.arange(255, -1, -1, dtype=np.uint8)  # a grey palette that is not the identity
    red = np.stack([np.arange(256), np.zeros(256), np.zeros(256)], axis=1).astype(np.uint8)  # ImageJ's "Red" LUT
    for name, pal in (("grey", np.stack([grey_inv] * 3, axis=1)), ("red", red)):
        path = tmp_path / f"{name}.{fmt}"
        if fmt == "png":
            im = Image.fromarray(index, mode="L").convert("P")
            im = Image.frombytes("P", im.size, index.tobytes())
            im.putpalette(pal.reshape(-1).tolist())
            im.save(path)
        else:
            tifffile.imwrite(path, index, photometric="palette", colormap=pal.T.astype(np.uint16) * 257)
        mg = read_micrographs(path, px_um=1.0)[0]
        want = grey_inv[index] if name == "grey" else index
        np.testing.assert_array_equal(mg.data, want)
        assert any("palette" in w for w in mg.warnings)


# --- item 3: file names --------------------------------------------------------------------------

NON_UTF8 = os.fsdecode(b"field_\xff\xfe.tif")


def test_non_utf8_file_name_in_measure(capsys, tmp_path):
    path = tmp_path / NON_UTF8
    tifffile.imwrite(path, discs())
    rc, out, err = run_cli(capsys, ["measure", path, "--px-um", "1", "--csv", tmp_path / "o.csv"])
    assert rc == 0, err
    t = read_csv(tmp_path / "o.csv")  # valid UTF-8, the bytes shown as escapes
    assert len(t) == 8 and set(t["image"]) == {"field_\\xff\\xfe.tif"}


def test_non_utf8_file_name_in_the_batch(capsys, tmp_path):
    folder = experiment(tmp_path)
    os.rename(folder / "before" / "f0.tif", folder / "before" / NON_UTF8)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0, err
    res = folder / "katimage-results"
    html = (res / "report.html").read_bytes().decode("utf-8")  # valid UTF-8
    assert "field_" in html
    rep = json.loads((res / "report.json").read_text(encoding="utf-8"))
    assert any(im["path"].startswith("before/field_") for im in rep["images"])
    assert len(read_csv(res / "particles.csv"))


def test_symlink_loop_and_folder_named_like_an_image_are_listed(capsys, tmp_path):
    folder = experiment(tmp_path)
    (folder / "before" / "x.tif").mkdir()
    os.symlink("loop.tif", folder / "before" / "loop.tif")
    os.symlink("missing_target.tif", folder / "after" / "dangling.tif")
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0, err
    rep = json.loads((folder / "katimage-results" / "report.json").read_text(encoding="utf-8"))
    skipped = [w for w in rep["warnings"] if w.endswith("skipped")]
    assert any(w.startswith("before/x.tif: a folder") for w in skipped), skipped
    assert any(w.startswith("before/loop.tif: a symbolic link") for w in skipped), skipped
    assert any(w.startswith("after/dangling.tif: a symbolic link") for w in skipped), skipped
    assert sum(ln.startswith("SKIPPED ") for ln in out.splitlines()) == 3, out


# --- item 4: outputs that cannot be written ------------------------------------------------------

def _targets(tmp_path):
    ro = tmp_path / "readonly"
    ro.mkdir()
    os.chmod(ro, 0o555)
    targets = {"proc": Path("/proc/katimage-test/o.csv"), "folder": tmp_path}
    if os.geteuid() != 0:  # root writes into read-only folders
        targets["readonly"] = ro / "o.csv"
    return targets


def test_measure_csv_that_cannot_be_written(capsys, tmp_path, field_tif=None):
    img = tmp_path / "f.tif"
    tifffile.imwrite(img, discs())
    for name, target in _targets(tmp_path).items():
        rc, out, err = run_cli(capsys, ["measure", img, "--px-um", "1", "--csv", target])
        assert_one_line_error(rc, err, str(target), "cannot write")


def test_full_disk_is_one_line_and_the_measured_images_stay_cached(capsys, tmp_path, monkeypatch):
    folder = experiment(tmp_path)
    real_replace = os.replace

    def full_disk(src, dst, *a, **k):
        if Path(dst).name == "particles.csv":
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_replace(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", full_disk)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert_one_line_error(rc, err, "particles.csv", "No space left", "free disk space")
    res = folder / "katimage-results"
    assert not (res / "report.json").exists() and (res / "RUN-INCOMPLETE.txt").exists()
    monkeypatch.setattr(os, "replace", real_replace)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0, err
    rep = json.loads((res / "report.json").read_text(encoding="utf-8"))
    assert rep["run"]["cache_hits"] == 4 and rep["run"]["images_measured"] == 0  # nothing measured was lost
    assert not (res / "RUN-INCOMPLETE.txt").exists()


@pytest.mark.parametrize("where", ["proc", "file"])
def test_batch_out_folder_that_cannot_be_written(capsys, tmp_path, where):
    folder = experiment(tmp_path)
    out_dir = Path("/proc/katimage-test") if where == "proc" else tmp_path / "a_file"
    if where == "file":
        out_dir.write_text("x", encoding="utf-8")
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1", "--out", out_dir])
    assert_one_line_error(rc, err, str(out_dir))


def test_dc_plot_and_contact_csv_that_cannot_be_written(capsys, tmp_path):
    img = tmp_path / "f.tif"
    tifffile.imwrite(img, discs())
    rc, out, err = run_cli(capsys, ["contact", img, "--px-um", "0.1", "--diameter-um", "46", *MATS, "--csv", tmp_path])
    assert_one_line_error(rc, err, str(tmp_path), "cannot write", "folder")
    rc, out, err = run_cli(capsys, ["dc", img, img, "--velocity", "1.4", *MATS, "--plot", "/proc/katimage-test/p.png"])
    assert_one_line_error(rc, err, "/proc/katimage-test/p.png", "cannot write")


# --- item 5: cache and interruption --------------------------------------------------------------

def test_the_cache_key_is_the_hash_of_the_bytes_measured(tmp_path):
    from katimage import __version__
    from katimage.batch.cache import CACHE_DIR, cache_key, file_sha256, load_entry
    from katimage.batch.experiment import load_experiment
    from katimage.batch.images import make_tasks, run_tasks
    from katimage.segment import default_pipeline

    folder = experiment(tmp_path)
    exp = load_experiment(folder)
    pipe = default_pipeline().dumps()
    tasks = make_tasks(exp, pipe, __version__)
    swapped = Path(tasks[0].path)
    tifffile.imwrite(swapped, discs(n=3, seed=77))  # replaced after the key was made, before it is read
    cache = tmp_path / CACHE_DIR
    metas, hits = run_tasks(tasks, pipe, cache, workers=1)
    new_key = cache_key(file_sha256(swapped), pipe, tasks[0].px_um, __version__)
    assert metas[0]["key"] == new_key != tasks[0].key
    assert metas[0]["frames"][0]["n_particles"] == 3
    assert any("changed during the run" in w for w in metas[0]["warnings"])
    assert load_entry(cache, tasks[0].key) is None  # nothing cached under the old content's key
    again, hits = run_tasks(make_tasks(exp, pipe, __version__), pipe, cache, workers=1)
    assert hits == len(tasks) and again[0]["frames"][0]["n_particles"] == 3


@pytest.mark.parametrize("damage", ["truncate_csv", "garbage_json", "delete_png", "json_without_status"])
def test_a_damaged_cache_entry_is_a_miss(capsys, tmp_path, damage):
    folder = experiment(tmp_path)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0, err
    res = folder / "katimage-results"
    first = (res / "particles.csv").read_bytes()
    cache = res / ".cache"
    if damage == "truncate_csv":
        victim = sorted(cache.glob("*.0.csv"))[0]
        victim.write_bytes(victim.read_bytes()[:40])
    elif damage == "garbage_json":
        sorted(cache.glob("*.json"))[0].write_text("{not json", encoding="utf-8")
    elif damage == "json_without_status":
        victim = sorted(cache.glob("*.json"))[0]
        meta = json.loads(victim.read_text(encoding="utf-8"))
        del meta["status"], meta["frames"][0]["n_particles"]
        victim.write_text(json.dumps(meta), encoding="utf-8")
    else:
        sorted(cache.glob("*.png"))[0].unlink()
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0, err
    rep = json.loads((res / "report.json").read_text(encoding="utf-8"))
    assert rep["run"]["images_measured"] == 1 and rep["run"]["cache_hits"] == 3
    assert (res / "particles.csv").read_bytes() == first


def test_part_files_of_a_killed_run_are_swept(capsys, tmp_path):
    folder = experiment(tmp_path)
    res = folder / "katimage-results"
    leftovers = [res / ".cache" / ".abc.0.csv.x1y2.part", res / "figures" / ".psd_A.png.k3j4.part",
                 res / "figures" / "overlays" / ".before__f0.tif.png.zz.part"]
    for p in leftovers:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"half")
    keep = res / "figures" / "notes.part"  # not a name atomic_path makes: left alone
    keep.write_bytes(b"mine")
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0, err
    assert not any(p.exists() for p in leftovers)
    assert keep.exists()
    assert not list(res.rglob(".*.part"))


def test_a_run_killed_after_a_config_edit_leaves_no_stale_report(capsys, tmp_path, monkeypatch):
    from katimage.batch import runner

    folder = experiment(tmp_path)
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0
    res = folder / "katimage-results"
    toml = (folder / "kat.toml").read_text(encoding="utf-8")
    (folder / "kat.toml").write_text(toml.replace("velocity_m_s = 1.4", "velocity_m_s = 2.5"), encoding="utf-8")

    def killed(*args, **kwargs):
        raise KeyboardInterrupt("signal 9 stand-in")

    monkeypatch.setattr(runner, "_analyse_impact", killed)  # dies between the figures and the report
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 130
    assert not (res / "report.json").exists() and not (res / "report.html").exists()
    assert "has not finished" in (res / "RUN-INCOMPLETE.txt").read_text(encoding="utf-8")
    monkeypatch.undo()
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert rc == 0
    rep = json.loads((res / "report.json").read_text(encoding="utf-8"))
    assert rep["impacts"][0]["velocity_m_s"] == 2.5 and not (res / "RUN-INCOMPLETE.txt").exists()


_ORPHAN = r"""
import os, sys, time
from concurrent.futures import ProcessPoolExecutor
from katimage.batch.images import _worker_init

def work(_):
    time.sleep(120)
    return os.getpid()

if __name__ == "__main__":
    pool = ProcessPoolExecutor(max_workers=2, initializer=_worker_init)
    futs = [pool.submit(work, i) for i in range(2)]
    time.sleep(1.0)
    print(" ".join(str(p) for p in pool._processes), flush=True)
    time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc (Linux)")
def test_workers_die_with_their_parent(tmp_path):
    script = tmp_path / "orphan.py"
    script.write_text(_ORPHAN, encoding="utf-8")
    parent = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(p) for p in pids), "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()


def test_die_with_parent_watch_thread_fallback(tmp_path):
    """Where prctl is missing, a thread watches the parent (here: forced)."""
    code = (
        "import os, sys, time\n"
        "from katimage.batch import images\n"
        "pid = os.fork()\n"
        "if pid == 0:\n"
        "    images.sys.platform = 'other'\n"
        "    print(images.die_with_parent(poll_s=0.1), os.getpid(), sep='|', flush=True)\n"
        "    time.sleep(60)\n"
        "    os._exit(0)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                              cwd=tmp_path)  # the installed package, not the source folder
    try:
        how, pid = parent.stdout.readline().strip().split("|")
        assert how == "watch thread"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while _alive(int(pid)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not _alive(int(pid))
    finally:
        if parent.poll() is None:
            parent.kill()


# --- item 7: synth guards ------------------------------------------------------------------------

SCENE = """
[scene]
type = "particles"
shape_px = [{h}, {w}]
px_um = 1.0
seed = 1
[population]
distribution = "lognormal"
median_um = 20.0
gsd = 1.2
count = 10
"""


def test_synth_huge_shape_is_refused_without_allocating(capsys, tmp_path):
    import tracemalloc

    scene = tmp_path / "s.toml"
    scene.write_text(SCENE.format(h=100000, w=100000), encoding="utf-8")
    tracemalloc.start()
    rc, out, err = run_cli(capsys, ["synth", scene, tmp_path / "out"])
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert_one_line_error(rc, err, "shape_px", "pixel budget")
    assert peak < 200e6


def test_synth_unwritable_output_folder(capsys, tmp_path):
    scene = tmp_path / "s.toml"
    scene.write_text(SCENE.format(h=64, w=64), encoding="utf-8")
    for out_dir in (Path("/proc/katimage-test"), scene):
        rc, out, err = run_cli(capsys, ["synth", scene, out_dir])
        assert_one_line_error(rc, err, str(out_dir), "cannot write")


def test_napari_reader_opens_mixed_size_pages_as_layers(tmp_path):
    pytest.importorskip("napari", reason="the napari extra is not installed (pip install katimage[test])")
    from katimage.napari._reader import read_layers

    path = tmp_path / "mixed.tif"
    with tifffile.TiffWriter(path) as w:
        w.write(discs((160, 160), n=5, seed=1))
        w.write(discs((120, 200), n=4, seed=2))
    with pytest.warns(UserWarning, match="no pixel size"):
        layers = read_layers(path)
    assert [d.shape for d, _, _ in layers] == [(160, 160), (120, 200)]


# --- more of the same kinds ----------------------------------------------------------------------

def test_device_or_pipe_as_output_is_never_replaced(capsys, tmp_path):
    img = tmp_path / "f.tif"
    tifffile.imwrite(img, discs())
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    for target in (fifo, Path("/dev/null")):
        rc, out, err = run_cli(capsys, ["measure", img, "--px-um", "1", "--csv", target])
        assert_one_line_error(rc, err, str(target), "not a regular file")
        assert not target.is_file()  # still the pipe / device


def test_a_file_named_cache_in_the_results_folder(capsys, tmp_path):
    folder = experiment(tmp_path)
    res = folder / "katimage-results"
    res.mkdir()
    (res / ".cache").write_text("not a folder", encoding="utf-8")
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert_one_line_error(rc, err, ".cache", "cannot write")


def test_one_bit_tiff_is_read_as_grey(capsys, tmp_path):
    path = tmp_path / "bits.tif"
    tifffile.imwrite(path, discs() > 120)
    rc, out, err = run_cli(capsys, ["measure", path, "--px-um", "1", "--csv", tmp_path / "o.csv"])
    assert rc == 0, err
    assert "1-bit" in err and _csv_rows(tmp_path / "o.csv") == 8


@pytest.mark.parametrize("extra_impact, words", [
    ("sigma_velocity_m_s = 1e300", ["sigma_velocity_m_s", "<= 1000"]),
])
def test_kat_toml_sigma_velocity_exit_2(capsys, tmp_path, extra_impact, words):
    folder = experiment(tmp_path, velocity=f"1.4\n{extra_impact}")
    rc, out, err = run_cli(capsys, ["run", folder, "--workers", "1"])
    assert_one_line_error(rc, err, *words)


@pytest.mark.parametrize("argv, flag", [(["--wavelength-nm", "1e300"], "--wavelength-nm"),
                                        (["--sigma-diameter-um", "1e300"], "--sigma-diameter-um")])
def test_contact_optics_numbers_outside_the_range(capsys, tmp_path, argv, flag):
    img = tmp_path / "f.tif"
    tifffile.imwrite(img, discs())
    rc, out, err = run_cli(capsys, ["contact", img, "--px-um", "0.1", "--diameter-um", "46", *MATS, *argv,
                                    "--csv", tmp_path / "c.csv"])
    assert_one_line_error(rc, err, flag, "physical range")


def test_dc_sigma_velocity_outside_the_range(capsys, tmp_path):
    rc, out, err = run_cli(capsys, ["dc", tmp_path / "b.csv", tmp_path / "a.csv", "--velocity", "1.4",
                                    "--sigma-velocity", "1e300", *MATS])
    assert_one_line_error(rc, err, "--sigma-velocity")


def test_a_newline_in_a_file_name_keeps_the_error_on_one_line(capsys, tmp_path):
    bad = tmp_path / "two\nlines.tif"
    bad.write_bytes(b"not a tiff")
    good = tmp_path / "good.tif"
    tifffile.imwrite(good, discs())
    rc, out, err = run_cli(capsys, ["measure", bad, good, "--px-um", "1", "--csv", tmp_path / "o.csv"])
    assert rc == 1
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "two\\nlines.tif" in lines[0], err
