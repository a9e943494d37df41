"""``katimage mosaic``: measure a mosaic larger than memory tile by tile -> particle CSV + PSD."""

from __future__ import annotations

import sys

from katimage.cli._common import positive_float, print_json


def _int_px(text: str) -> int:
    import argparse

    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer number of pixels") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return n


def add_parser(sub) -> None:
    p = sub.add_parser(
        "mosaic",
        help="measure a mosaic larger than memory (OME-Zarr, big TIFF, stage tiles) in tiles with halos",
        description=(
            "Cut a large 2-D image into tiles, measure each tile with a halo around it with the "
            "segmentation pipeline (one threshold level for the whole mosaic), take each particle "
            "once (from the tile whose core holds its centroid) and write the particle table in the "
            "mosaic's frame (edge flags and Miles-Lantuejoul weights for the mosaic). Peak memory is "
            "bounded by the tile size."
        ),
        epilog="example: katimage mosaic scan.zarr --tile-px 2048 --max-d-um 60 --csv particles.csv",
    )
    p.add_argument("mosaic", metavar="MOSAIC", help="OME-Zarr folder, TIFF (read by tile), or stage-tile positions CSV (file, x_px, y_px)")
    p.add_argument("--px-um", type=positive_float, metavar="X", help="pixel size [um/px] (default: the OME-Zarr scale)")
    p.add_argument("--pipeline", metavar="FILE", help="pipeline TOML ([[stages]] tables); default: the built-in pipeline")
    p.add_argument("--tile-px", type=_int_px, default=2048, metavar="N", help="core tile side [px] (default 2048)")
    p.add_argument("--halo-px", type=_int_px, metavar="N", help="halo around each tile [px]: >= largest particle extent + stage reach")
    p.add_argument("--max-d-um", type=positive_float, metavar="D", help="largest particle diameter [um] (halo = D / px + stage reach)")
    p.add_argument("--scheduler", metavar="S", help="run tiles on dask: threads, processes, local-dask (LocalCluster, 2 workers) or tcp://HOST:8786")
    p.add_argument("--csv", required=True, metavar="OUT.csv", help="particle table to write (plus OUT.images.csv)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=run)


def run(args) -> int:
    from katimage.batch.executors import dask_client
    from katimage.cli.measure import write_images_sidecar
    from katimage.mosaic import measure_mosaic
    from katimage.psd import psd
    from katimage.segment import Pipeline, default_pipeline

    pipeline = Pipeline.from_toml(args.pipeline) if args.pipeline else default_pipeline()
    from katimage.errors import ConfigError

    sched, client = args.scheduler, None
    if sched and sched not in ("threads", "processes", "sync", "local-dask") and "://" not in sched:
        raise ConfigError(f"--scheduler {sched!r}: expected threads, processes, sync, local-dask or tcp://HOST:8786")
    if sched and (sched == "local-dask" or "://" in sched):
        client = dask_client(sched)
        sched = client
    try:
        res = measure_mosaic(args.mosaic, args.px_um, pipeline=pipeline, tile_px=args.tile_px,
                             halo_px=args.halo_px, max_d_um=args.max_d_um, scheduler=sched)
    finally:
        if client is not None:
            client.close()
    t = res.table
    t.to_csv(args.csv)
    px_um = float(t["px_um"][0]) if len(t) else float(args.px_um or 0.0)
    write_images_sidecar(args.csv, [(t["image"][0] if len(t) else args.mosaic, *res.shape, px_um, len(t), "ok" if len(t) else "empty")])
    for f in res.findings:
        print(f"katimage mosaic: {args.mosaic}: {f.line()}", file=sys.stderr)
    dist = psd(t)
    info = {"csv": str(args.csv), "shape_px": list(res.shape), "tiles": res.n_tiles, "tile_px": res.tile_px,
            "halo_px": res.halo_px, "halo": res.halo_from, "threshold_level": res.level, "polarity": res.polarity,
            "n_particles": len(t), "n_halo_cut": res.n_cut}
    if args.json:
        print_json({**info, **dist.as_dict()})
    else:
        print(f"{len(t)} particles from {res.n_tiles} tiles of {res.tile_px} px (halo {res.halo_px} px) "
              f"of a {res.shape[0]} x {res.shape[1]} px mosaic -> {args.csv}")
        if dist.stats:
            print(dist.summary())
    return 0
