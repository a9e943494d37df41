"""Mosaic benchmark: peak memory against mosaic size, and fields per second against dask workers.

Scene (drawn with plain numpy, ``tests/_mosaic_scene.py``, nothing shared with katimage):
random non-overlapping bright discs of 10-26 px on a graded background with Gaussian noise,
written chunk by chunk into an OME-Zarr (the whole mosaic is never in memory).

1. *memory*: each mosaic size is measured by ``katimage.mosaic.measure_mosaic`` (plain loop,
   tiles of ``--tile-px``) in a fresh subprocess; its peak RSS (``resource.getrusage``,
   ``ru_maxrss``) is reported beside the mosaic's size in memory. Target: a 20,000 x 20,000 px
   mosaic (about 60,000 particles) under 1.5 GB.
2. *throughput*: the same mosaic's tiles ("fields") per second with the plain loop and with
   a LocalCluster of 1 and 2 single-threaded workers; the tables must be identical.

Usage::

    python benchmarks/bench_mosaic.py            # 20,000 px mosaic (several minutes)
    python benchmarks/bench_mosaic.py --quick    # 4,000 px mosaic
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _mosaic_scene import place_discs, render  # noqa: E402

PX_UM = 0.5


def write_scene(path: Path, side_px: int, n: int, chunk_px: int = 2048, seed: int = 3) -> int:
    from katimage.mosaic import create_ome_zarr

    rng = np.random.default_rng(seed)
    ys, xs, ds = place_discs((side_px, side_px), n, rng, gap_px=4.0, cell_px=128)
    arr = create_ome_zarr(path, (side_px, side_px), np.uint8, PX_UM, chunk_px=chunk_px)
    for y0 in range(0, side_px, chunk_px):
        for x0 in range(0, side_px, chunk_px):
            h, w = min(chunk_px, side_px - y0), min(chunk_px, side_px - x0)
            arr[y0 : y0 + h, x0 : x0 + w] = render((h, w), ys, xs, ds, seed, y0, x0, full_w=side_px)
    return ys, xs, ds


def recall(path: Path, drawn, side_px: int) -> tuple[float, float]:
    """Fraction of the drawn discs (clear of the mosaic border) found within 1 px, and the
    median |d / d_drawn - 1| of those found."""
    from scipy.spatial import cKDTree

    from katimage.table import read_csv

    ys, xs, ds = drawn
    t = read_csv(path.with_suffix(".csv"))
    inside = (np.minimum(ys, xs) - ds / 2 > 1) & (np.maximum(ys, xs) + ds / 2 < side_px - 1)
    dist, j = cKDTree(np.c_[t["y_um"], t["x_um"]] / PX_UM - 0.5).query(np.c_[ys, xs][inside])
    hit = dist < 1.0
    return float(hit.mean()), float(np.median(np.abs(t["d_um"][j[hit]] / PX_UM / ds[inside][hit] - 1)))


def _child(path: str, tile_px: int, halo_px: int) -> None:
    """Run in a subprocess: measure, write the table beside the mosaic, print JSON with the peak RSS."""
    from katimage.mosaic import measure_mosaic

    t0 = time.perf_counter()
    res = measure_mosaic(path, tile_px=tile_px, halo_px=halo_px)
    dt = time.perf_counter() - t0
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    res.table.to_csv(Path(path).with_suffix(".csv"), float_format="{:.17g}")
    print(json.dumps({"n": len(res.table), "tiles": res.n_tiles, "s": dt, "peak_rss_mb": rss_mb, "cut": res.n_cut,
                      "level": res.level, "polarity": res.polarity}))


def memory(path: Path, tile_px: int, halo_px: int) -> dict:
    out = subprocess.run([sys.executable, __file__, "--child", str(path), "--tile-px", str(tile_px), "--halo-px", str(halo_px)],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def crop_check(path: Path, m: dict, tile_px: int, halo_px: int) -> dict:
    """Whole-image runs of a 2 x 2 set of tile-sized crops vs the tiled table.

    The crops (``tile_px`` a side) are offset by half a tile from the tile grid, so a
    horizontal and a vertical tile seam cross the middle of each. Each crop is measured
    whole at the mosaic's threshold level; its particles clear of the crop's border by
    half their extent plus the stage reach must appear once in the tiled table (centroid
    match within 0.5 px) with the same d.
    """
    from scipy.spatial import cKDTree

    from katimage.mosaic import open_mosaic, stage_reach_px
    from katimage.registry import create
    from katimage.segment import Pipeline, default_pipeline
    from katimage.table import read_csv

    tiled = read_csv(path.with_suffix(".csv"))
    tree = cKDTree(np.c_[tiled["y_um"], tiled["x_um"]] / PX_UM)
    src = open_mosaic(path)
    from katimage.mosaic import tile_invariant

    p, _ = tile_invariant(default_pipeline())  # the mosaic's own pipeline (image-global stages left out)
    th = create("stage", {"use": "manual", "level_grey": m["level"], "polarity": m["polarity"]})
    pipe = Pipeline([th if s is p.threshold else s for s in p.stages])
    reach = stage_reach_px(p)
    H, W = src.shape
    cy, cx = max(H // tile_px // 2, 1) * tile_px, max(W // tile_px // 2, 1) * tile_px  # a tile corner near the centre
    n_cmp, n_once, worst = 0, 0, 0.0
    for y0c in (cy - tile_px // 2, cy + tile_px // 2):
        for x0c in (cx - tile_px // 2, cx + tile_px // 2):
            crop = src.read(y0c, min(y0c + tile_px, H), x0c, min(x0c + tile_px, W))
            res = pipe.run(crop, PX_UM, keep_intermediates=False)
            t = res.table
            yy, xx = t["y_um"] / PX_UM + y0c, t["x_um"] / PX_UM + x0c
            half = np.maximum(t["bbox_w_px"], t["bbox_h_px"]) / 2 + reach
            ok = ((yy - y0c > half) & (y0c + crop.shape[0] - yy > half) & (xx - x0c > half) & (x0c + crop.shape[1] - xx > half))
            near = tree.query_ball_point(np.c_[yy[ok], xx[ok]], r=0.5)
            n_cmp += int(ok.sum())
            for k, hits in zip(np.flatnonzero(ok), near):
                if len(hits) == 1:
                    n_once += 1
                    worst = max(worst, abs(tiled["d_um"][hits[0]] / t["d_um"][k] - 1.0))
    return {"compared": n_cmp, "found_once": n_once, "max_rel_d": worst}


def _warm() -> None:
    from katimage.segment import default_pipeline

    default_pipeline()


def throughput(path: Path, tile_px: int, halo_px: int) -> list[dict]:
    from katimage.batch.executors import dask_client
    from katimage.mosaic import measure_mosaic

    rows, ref = [], None
    for workers in (0, 1, 2):
        client = dask_client("local-dask", n_workers=workers) if workers else None
        if client is not None:
            client.run(_warm)  # imports in every worker before the clock starts
        t0 = time.perf_counter()
        res = measure_mosaic(path, tile_px=tile_px, halo_px=halo_px, scheduler=client)
        dt = time.perf_counter() - t0
        if client is not None:
            cluster = client._katimage_cluster
            client.close()
            cluster.close()
        d = np.asarray(res.table["d_um"])
        same = ref is None or np.array_equal(d, ref)
        ref = d if ref is None else ref
        rows.append({"workers": workers or "loop", "s": dt, "fields_per_s": res.n_tiles / dt, "same_table": bool(same)})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 4,000 px mosaic instead of 20,000 px")
    ap.add_argument("--side-px", type=int, help="mosaic side [px] (default 20000, quick 4000)")
    ap.add_argument("--tile-px", type=int, default=2048)
    ap.add_argument("--halo-px", type=int, default=48)
    ap.add_argument("--no-throughput", action="store_true", help="memory only")
    ap.add_argument("--child", metavar="ZARR", help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        _child(a.child, a.tile_px, a.halo_px)
        return
    side = a.side_px or (4000 if a.quick else 20000)
    n_want = int(round(60000 * side * side / 20000**2))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mosaic.zarr"
        t0 = time.perf_counter()
        drawn = write_scene(path, side, n_want)
        n = len(drawn[2])
        print(f"scene: {side} x {side} px ({side * side / 2**20:.0f} MiB as uint8), {n} discs, written in {time.perf_counter() - t0:.0f} s")
        m = memory(path, a.tile_px, a.halo_px)
        rec, err = recall(path, drawn, side)
        print(f"tiled ({m['tiles']} tiles of {a.tile_px} px, halo {a.halo_px} px): {m['n']} particles, "
              f"recall {rec:.4f} of the drawn discs clear of the border, median |d/d_drawn - 1| {err:.4f}, "
              f"{m['s']:.1f} s, peak RSS {m['peak_rss_mb']:.0f} MB (target < 1536 MB), halo-cut {m['cut']}")
        c = crop_check(path, m, a.tile_px, a.halo_px)
        print(f"2 x 2 whole-image crops of {a.tile_px} px across tile seams: {c['found_once']} of {c['compared']} "
              f"particles found once in the tiled table, max relative d difference {c['max_rel_d']:.2e} (target 1e-6)")
        if not a.no_throughput:
            for r in throughput(path, a.tile_px, a.halo_px):
                print(f"  {r['workers']!s:>4} worker(s): {r['fields_per_s']:.2f} fields/s ({r['s']:.1f} s), same table: {r['same_table']}")


if __name__ == "__main__":
    main()
