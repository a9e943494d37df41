"""``katimage synth SCENE.toml OUTDIR``: render a synthetic scene with exact truth."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser(
        "synth",
        help="render a synthetic scene (particle field, KAT experiment, RICM contacts) with exact truth",
        description=(
            "Render the scene described by SCENE.toml ([scene] type = \"particles\", \"kat\" or \"ricm\") "
            "into OUTDIR: calibrated TIFFs (ImageJ pixel size), truth.json and, for a KAT experiment, "
            "kat.toml for the batch. Only the effects the scene lists are simulated, in order."
        ),
        epilog="example: katimage synth sample_images/kat/scene.toml sample_images/kat",
    )
    p.add_argument("scene", type=Path, metavar="SCENE.toml", help="scene file")
    p.add_argument("outdir", type=Path, metavar="OUTDIR", help="output folder (created)")
    p.add_argument("--seed", type=int, metavar="N", help="override [scene] seed")
    p.add_argument("--overwrite", action="store_true", help="replace the outputs of an earlier run in OUTDIR")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from katimage.errors import ConfigError
    from katimage.synth import synthesize

    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed = {args.seed}: give a whole number >= 0")
    if (args.outdir / "truth.json").exists() and not args.overwrite:
        raise ConfigError(f"{args.outdir} already holds a rendered scene (truth.json); pass --overwrite to replace it")
    files = synthesize(args.scene, args.outdir, seed=args.seed)
    n_tif = sum(f.suffix == ".tif" for f in files)
    print(f"{args.scene}: wrote {n_tif} image(s) and {len(files) - n_tif} other file(s) to {args.outdir}")
    for f in files:
        if f.suffix != ".tif":
            print(f"  {f}")
    return 0
