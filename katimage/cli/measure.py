"""``katimage measure``: size particles in micrographs -> particle CSV + PSD summary."""

from __future__ import annotations

import sys

from katimage.cli._common import positive_float, print_json


def add_parser(sub) -> None:
    p = sub.add_parser(
        "measure",
        help="size particles in images -> particle CSV + PSD summary",
        description=(
            "Segment and size the particles of each image (each frame of a stack) with a "
            "pipeline of stages, write one CSV row per particle and print the ISO 9276 PSD "
            "of the pooled fields (edge particles excluded with Miles-Lantuejoul weights, "
            "unresolved particles excluded). A file that fails is reported and skipped; "
            "the exit code is then 1."
        ),
        epilog="example: katimage measure field_*.tif --px-um 0.93 --csv particles.csv",
    )
    p.add_argument("images", nargs="+", metavar="IMAGE", help="micrographs (TIFF, PNG, BMP, JPEG)")
    p.add_argument("--px-um", type=positive_float, metavar="X", help="pixel size [um/px], overrides the file's calibration")
    p.add_argument("--pipeline", metavar="FILE", help="pipeline TOML ([[stages]] tables); default: the built-in pipeline")
    p.add_argument("--csv", required=True, metavar="OUT.csv",
                   help="particle table to write (plus OUT.images.csv: one row per image, for the imaged area)")
    p.add_argument("--psd-csv", metavar="FILE", help="also write the PSD class table")
    p.add_argument("--include-unresolved", action="store_true", help="keep particles under min_px_per_d in the PSD")
    p.add_argument("--bootstrap", type=int, default=0, metavar="N", help="bootstrap resamples for confidence intervals")
    p.add_argument("--json", action="store_true", help="print the PSD summary as one JSON object")
    p.set_defaults(func=run)


def write_images_sidecar(csv_path, rows) -> None:
    """Write ``OUT.images.csv`` beside the particle CSV: every image, with or without particles.

    Columns ``image, image_h_px, image_w_px, px_um, n_particles, status`` (ok, empty or
    failed; a failed file has zero sizes). ``katimage dc`` sums the areas of the ok and
    empty images, so fields where every particle detached still count.
    """
    import numpy as np

    from katimage.table import Table, images_sidecar_path

    cols = list(zip(*rows))
    Table({"image": np.array(cols[0], dtype=object), "image_h_px": np.array(cols[1], dtype=np.int64),
           "image_w_px": np.array(cols[2], dtype=np.int64), "px_um": np.array(cols[3], dtype=np.float64),
           "n_particles": np.array(cols[4], dtype=np.int64), "status": np.array(cols[5], dtype=object)}
          ).to_csv(images_sidecar_path(csv_path))


def run(args) -> int:
    from katimage.errors import KatimageError
    from katimage.imageio import iter_micrographs
    from katimage.psd import psd
    from katimage.segment import Pipeline, default_pipeline, measure_micrograph
    from katimage.table import Table

    pipeline = Pipeline.from_toml(args.pipeline) if args.pipeline else default_pipeline()
    tables, failed, images = [], [], []
    for path in args.images:
        try:
            for mg in iter_micrographs(path, px_um=args.px_um):
                for note in mg.warnings:
                    print(f"katimage measure: {mg.name}: {note}", file=sys.stderr)
                t = measure_micrograph(mg, pipeline)
                tables.append(t)
                images.append((mg.name, *mg.data.shape[:2], mg.px_um, len(t), "ok" if len(t) else "empty"))
        except (KatimageError, MemoryError) as exc:
            failed.append(path)
            images.append((str(path), 0, 0, 0.0, 0, "failed"))
            print(f"katimage measure: {path}: failed: {exc}", file=sys.stderr)
    if not tables:
        print(f"katimage measure: no image could be measured ({len(failed)} failed); {args.csv} not written", file=sys.stderr)
        return 1
    table = Table.concat(tables)
    table.to_csv(args.csv)
    write_images_sidecar(args.csv, images)
    dist = psd(table, include_unresolved=args.include_unresolved, n_boot=max(0, args.bootstrap))
    if args.psd_csv and dist.stats:
        dist.to_csv(args.psd_csv)
    if args.json:
        print_json({"csv": str(args.csv), "n_images": len(tables), "failed": failed, **dist.as_dict()})
    else:
        print(f"{len(table)} particles from {len(tables)} field(s) -> {args.csv}")
        print(dist.summary())
        if failed:
            print(f"{len(failed)} file(s) failed: {', '.join(failed)}")
    return 1 if failed else 0
