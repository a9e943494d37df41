"""``katimage measure``: size particles in micrographs -> particle CSV + PSD summary."""

from __future__ import annotations

import os
import sys

from katimage.cli._common import one_line, physical_float, print_json, whole_number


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
    p.add_argument("--px-um", type=physical_float("px_um"), metavar="X", help="pixel size [um/px], overrides the file's calibration")
    p.add_argument("--magnification-table", metavar="FILE.csv",
                   help="magnification -> pixel size table for microscope files whose metadata give a magnification only")
    p.add_argument("--roi", metavar="Y0,X0,Y1,X1|MASK",
                   help="measure only this rectangle [px] or the non-zero pixels of a mask image "
                        "(default: the whole image, without a burnt-in data bar)")
    p.add_argument("--pipeline", metavar="FILE", help="pipeline TOML ([[stages]] tables); default: the built-in pipeline")
    p.add_argument("--csv", metavar="OUT.csv",
                   help="particle table to write (plus OUT.images.csv: one row per image, for the imaged area); "
                        "without it only the summary is printed")
    p.add_argument("--psd-csv", metavar="FILE", help="also write the PSD class table")
    p.add_argument("--include-unresolved", action="store_true", help="keep particles under min_px_per_d in the PSD")
    p.add_argument("--bootstrap", type=whole_number(0, 100000), default=0, metavar="N", help="bootstrap resamples for confidence intervals")
    p.add_argument("--json", action="store_true", help="print the PSD summary as one JSON object")
    p.add_argument("--workers", type=whole_number(1, 1024), metavar="N",
                   help="processes measuring files in parallel, and the frames of a stack when there are fewer "
                        "files than processes (default: number of cores; 1: serial). Results do not depend on it")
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


def worst_status_of(statuses) -> str:
    """The worst of ``ok | warning | refused`` statuses (``ok`` for none)."""
    from katimage.verdict import STATUS_ORDER

    rank = max((STATUS_ORDER.index(s) for s in statuses if s in STATUS_ORDER), default=0)
    return STATUS_ORDER[rank]


def measure_path(path, pipeline, px_um, magnification_table, roi, frames=None) -> dict:
    """Measure every frame of one file (or the ``frames`` of a stack): the task that ``katimage measure`` runs per file.

    Returns a picklable record: ``tables``, ``images`` (sidecar rows), ``verdicts`` and the
    ``lines`` to print on stderr, or ``failed`` with the error line. A file's result does not
    depend on the process it ran in.
    """
    from katimage.errors import KatimageError
    from katimage.imageio import iter_micrographs
    from katimage.segment.roi import run_pipeline
    from katimage.verdict import as_dict, worst_status

    rec = {"tables": [], "images": [], "verdicts": [], "lines": [], "failed": False}
    try:
        for mg in iter_micrographs(path, px_um=px_um, magnification_table=magnification_table, frames=frames):
            for note in mg.warnings:
                rec["lines"].append(one_line(f"katimage measure: {mg.name}: {note}"))
            res = run_pipeline(pipeline, mg.data, mg.px_um, name=mg.name, roi=roi, keep_intermediates=False)
            t = res.table
            rec["tables"].append(t)
            h, w = res.labels.shape
            rec["images"].append((mg.name, h, w, mg.px_um, len(t), "ok" if len(t) else "empty"))
            for f in res.findings:
                rec["lines"].append(f"katimage measure: {mg.name}: {f.line()}")
            rec["verdicts"].append({"path": str(path), "name": mg.name, "status": worst_status(res.findings),
                                    "warnings": [f.line() for f in res.findings],
                                    "findings": [as_dict(f) for f in res.findings], "n_particles": len(t),
                                    "px_um": mg.px_um, "calibration_source": mg.calibration_source,
                                    "notes": list(mg.warnings), "roi": res.info.get("roi")})
    except (KatimageError, MemoryError) as exc:
        # a file that fails loses its own frames only; the other files' results stay
        return {"tables": [], "images": [(str(path), 0, 0, 0.0, 0, "failed")],
                "verdicts": [{"path": str(path), "name": str(path), "status": "failed", "error": str(exc),
                              "warnings": [], "findings": [], "n_particles": 0}],
                "lines": rec["lines"] + [one_line(f"katimage measure: {path}: failed: {exc}")], "failed": True}
    return rec


def frame_chunks(paths, workers: int) -> list[tuple[int, range | None]]:
    """The tasks of ``katimage measure``: ``(file index, frames)``, in file and frame order.

    One task per file (``frames`` None), but for fewer files than ``workers`` a multi-page
    stack is cut into runs of frames (two per worker it is given), so that the processes
    share its frames; each process starts once, not once a frame.

    Parameters
    ----------
    paths : sequence of path-like
        The files, in the order of the output.
    workers : int
        Worker processes of the run.

    Returns
    -------
    list of (int, range or None)
        ``(index into paths, frames)``: ``None`` for the whole file, else a run of frame
        indices; a file's runs are consecutive and in frame order (:func:`merge_records`
        joins their records).
    """
    from katimage.imageio import stack_frames

    if len(paths) >= workers:
        return [(i, None) for i in range(len(paths))]
    share = -(-workers // max(len(paths), 1))
    out = []
    for i, p in enumerate(paths):
        n = stack_frames(p)
        k = min(n, 2 * share)
        if k <= 1:
            out.append((i, None))
            continue
        step = -(-n // k)
        out += [(i, range(a, min(a + step, n))) for a in range(0, n, step)]
    return out


def merge_records(recs: list[dict]) -> dict:
    """One file's record from the records of its runs of frames (in frame order), as one task gives it.

    A run that failed ends the file there: its record, with the lines of the runs before it.

    Parameters
    ----------
    recs : list of dict
        The records of one file's runs (:func:`frame_chunks`), each with ``tables``,
        ``images``, ``verdicts``, ``lines`` (lists) and ``failed``.

    Returns
    -------
    dict
        The lists joined in frame order and ``failed`` False; or the first failed run's
        record, its ``lines`` preceded by those of the runs before it.
    """
    for k, r in enumerate(recs):
        if r["failed"]:
            return {**r, "lines": [ln for q in recs[:k] for ln in q["lines"]] + r["lines"]}
    return {key: [x for r in recs for x in r[key]] for key in ("tables", "images", "verdicts", "lines")} | \
        {"failed": False}


def run(args) -> int:
    from katimage.imageio import check_writable
    from katimage.psd import psd
    from katimage.segment import Pipeline, default_pipeline
    from katimage.segment.roi import parse_roi
    from katimage.table import Table

    pipeline = Pipeline.from_toml(args.pipeline) if args.pipeline else default_pipeline()
    roi = parse_roi(args.roi, where="--roi") if args.roi else None
    for out in (args.csv, args.psd_csv):  # before any work: an output that cannot be written
        if out:
            check_writable(out)
    want = getattr(args, "workers", None) or (os.cpu_count() or 1)
    tasks = frame_chunks(args.images, want) if want > 1 else [(i, None) for i in range(len(args.images))]

    def report(_i, rec):  # as each file finishes (files are independent)
        for line in rec["lines"]:
            print(line, file=sys.stderr)

    if len(tasks) > 1 and want > 1:  # the batch's process pool (loaded only here: the serial path stays light)
        from katimage.batch.executors import ProcessExecutor

        calls = [(args.images[i], pipeline, args.px_um, args.magnification_table, roi, fr) for i, fr in tasks]
        runs: list[list] = [[] for _ in args.images]
        for t, (i, _) in enumerate(tasks):
            runs[i].append(t)
        got: dict[int, dict] = {}
        records: list = [None] * len(args.images)

        def done(t, rec):  # a file is reported when all its runs of frames are in
            got[t] = rec
            i = tasks[t][0]
            if all(u in got for u in runs[i]):
                records[i] = merge_records([got.pop(u) for u in runs[i]])
                report(i, records[i])

        ProcessExecutor(min(want, len(calls))).map(measure_path, calls, on_done=done)
    else:
        records = []
        for i, path in enumerate(args.images):
            records.append(measure_path(path, pipeline, args.px_um, args.magnification_table, roi))
            report(i, records[-1])
    tables = [t for r in records for t in r["tables"]]
    images = [row for r in records for row in r["images"]]
    verdicts = [v for r in records for v in r["verdicts"]]
    failed = [str(path) for path, r in zip(args.images, records) if r["failed"]]
    if not tables:
        if args.json:
            print_json({"csv": None, "n_images": 0, "failed": failed, "images": verdicts})
        tail = f"; {args.csv} not written" if args.csv else ""
        if len(args.images) > 1:  # a single file's error line already says it all
            print(f"katimage measure: no image could be measured ({len(failed)} failed){tail}", file=sys.stderr)
        return 1
    table = Table.concat(tables)
    if len(table):
        from katimage.overlay import flag_of

        table = table.with_column("flag", flag_of(table["edge"], table["resolved"]).astype(object))
    if args.csv:
        table.to_csv(args.csv)
        write_images_sidecar(args.csv, images)
    dist = psd(table, include_unresolved=args.include_unresolved, n_boot=max(0, args.bootstrap),
               min_px_per_d=getattr(pipeline.measure, "min_px_per_d", None))
    if args.psd_csv and dist.stats:
        dist.to_csv(args.psd_csv)
    measured = [v for v in verdicts if v["status"] != "failed"]
    status = worst_status_of(v["status"] for v in measured)
    if args.json:
        print_json({"csv": str(args.csv) if args.csv else None, "n_images": len(tables), "failed": failed, "status": status,
                    "images": verdicts, **dist.as_dict()})
    else:
        print(f"{len(table)} particles from {len(tables)} field(s)" + (f" -> {args.csv}" if args.csv else ""))
        print(dist.summary())
        for v in measured:
            if v["status"] != "ok":
                print(f"{v['name']}: {v['status']}")
                for line in v["warnings"]:
                    print(f"  {line}")
        if failed:
            print(f"{len(failed)} file(s) failed: {', '.join(failed)}")
    return 1 if failed else 0
