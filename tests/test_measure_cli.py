"""``katimage measure``: CSV, PSD summary, per-file errors."""

from __future__ import annotations

import numpy as np

from katimage.cli.main import main
from katimage.imageio import write_tiff
from katimage.table import read_csv

from _segment_scenes import grid_disks, render


def test_measure_writes_csv_and_continues_after_a_bad_file(tmp_path, capsys):
    rng = np.random.default_rng(0)
    y, x, d, shape = grid_disks(rng, 5, 14.0, 40.0)
    img, _ = render(y, x, d, shape, rng)
    good = tmp_path / "good.tif"
    write_tiff(good, np.clip(img, 0, 255).astype(np.uint8), 0.5)
    bad = tmp_path / "bad.tif"
    bad.write_text("not a tiff")
    out = tmp_path / "p.csv"
    rc = main(["measure", str(good), str(bad), "--csv", str(out)])
    cap = capsys.readouterr()
    assert rc == 1 and "bad.tif" in cap.err and "x50_3" in cap.out
    t = read_csv(out, required=["image", "label", "y_um", "x_um", "d_um", "d_count_um", "area_um2", "px_per_d",
                                "edge", "resolved", "px_um", "image_h_px", "image_w_px"])
    assert len(t) == 25 and np.all(t["px_um"] == 0.5)
    np.testing.assert_allclose(np.median(t["d_um"]), 7.0, rtol=0.01)


def test_measure_uncalibrated_fails_clearly(tmp_path, capsys):
    import tifffile

    p = tmp_path / "raw.tif"
    tifffile.imwrite(p, np.zeros((16, 16), np.uint8))
    rc = main(["measure", str(p), "--csv", str(tmp_path / "o.csv")])
    assert rc == 1 and "--px-um" in capsys.readouterr().err
    assert main(["measure", str(p), "--csv", str(tmp_path / "o.csv"), "--pipeline", str(tmp_path / "none.toml")]) == 2


def test_measure_writes_an_images_sidecar_with_empty_images(tmp_path, capsys):
    rng = np.random.default_rng(1)
    y, x, d, shape = grid_disks(rng, 3, 14.0, 40.0)
    img, _ = render(y, x, d, shape, rng)
    write_tiff(tmp_path / "full.tif", np.clip(img, 0, 255).astype(np.uint8), 0.5)
    blank = np.full(img.shape, np.median(img))
    write_tiff(tmp_path / "blank.tif", np.clip(blank, 0, 255).astype(np.uint8), 0.5)
    out = tmp_path / "p.csv"
    assert main(["measure", str(tmp_path / "full.tif"), str(tmp_path / "blank.tif"), "--csv", str(out)]) == 0
    capsys.readouterr()
    t = read_csv(out)
    assert set(t["image"]) == {"full.tif"}  # the blank field has no particle row ...
    side = read_csv(tmp_path / "p.images.csv", required=["image", "image_h_px", "image_w_px", "px_um", "n_particles",
                                                          "status"])
    rows = {r["image"]: r for r in side.rows()}  # ... but the sidecar lists it
    assert set(rows) == {"full.tif", "blank.tif"}
    assert rows["blank.tif"]["status"] == "empty" and rows["blank.tif"]["n_particles"] == 0
    assert rows["full.tif"]["status"] == "ok" and rows["full.tif"]["n_particles"] == len(t) == 9
    assert rows["blank.tif"]["image_h_px"] == img.shape[0] and rows["blank.tif"]["px_um"] == 0.5


def test_measure_imports_only_what_it_uses(tmp_path):
    """`katimage measure` loads no plotting, statistics, batch or d_C module (start-up cost)."""
    import subprocess
    import sys

    rng = np.random.default_rng(1)
    y, x, d, shape = grid_disks(rng, 3, 14.0, 40.0)
    img, _ = render(y, x, d, shape, rng)
    path = tmp_path / "f.tif"
    write_tiff(path, np.clip(img, 0, 255).astype(np.uint8), 0.5)
    code = (
        "import sys\nfrom katimage.cli.main import main\n"
        f"rc = main(['measure', {str(path)!r}, '--csv', {str(tmp_path / 'p.csv')!r}])\n"
        "bad = ('matplotlib', 'scipy.stats', 'scipy.optimize', 'katimage.batch', 'katimage.dc', 'napari', 'qtpy')\n"
        "print(rc, sorted(m for m in sys.modules if m.split('.')[0] in bad or m.startswith(bad)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=tmp_path).stdout  # the installed package, not the source folder
    assert out.strip().splitlines()[-1] == "0 []"


def test_measure_workers_give_the_same_bytes_and_keep_good_files(tmp_path, capsys):
    """Files measured in a process pool: the same CSV and sidecar as serially, a bad file listed."""
    rng = np.random.default_rng(2)
    paths = []
    for k in range(3):
        y, x, d, shape = grid_disks(rng, 3 + k, 14.0, 40.0)
        img, _ = render(y, x, d, shape, rng)
        paths.append(tmp_path / f"f{k}.tif")
        write_tiff(paths[-1], np.clip(img, 0, 255).astype(np.uint8), 0.5)
    bad = tmp_path / "bad.tif"
    bad.write_text("not a tiff")
    files = [str(paths[0]), str(bad), *map(str, paths[1:])]
    outs = {}
    for n in (1, 2):
        out = tmp_path / f"w{n}.csv"
        assert main(["measure", *files, "--csv", str(out), "--workers", str(n)]) == 1
        assert "bad.tif" in capsys.readouterr().err
        outs[n] = (out.read_bytes(), (tmp_path / f"w{n}.images.csv").read_bytes())
    assert outs[1] == outs[2]
    t = read_csv(tmp_path / "w2.csv")
    assert list(dict.fromkeys(t["image"])) == ["f0.tif", "f1.tif", "f2.tif"]  # file order kept
    assert len(t) == 9 + 16 + 25
