"""Write the QA overlays of the real micrographs in ``../shared/data`` with the default pipeline.

Usage::

    python docs/overlays/make_overlays.py [DATA_DIR]

One PNG per image in ``docs/overlays/`` (downscaled to at most 1024 px, each < 1 MB) and
a line per image on stdout: polarity and its confidence, level, objects, the share of
objects inside another object's convex hull (:func:`katimage.segment.qa.fragment_share`), and
the image's status with its findings (also in each overlay's title).
The SEM data bar at the bottom of the ``sem_sio2`` images (rows 410 and below) is cropped:
it is not part of the specimen.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from katimage.overlay import flag_of, render_overlay
from katimage.segment import default_pipeline
from katimage.segment.qa import fragment_share

HERE = Path(__file__).resolve().parent
SEM_BAR_ROW = 410


def images(data: Path):
    """(name, 2-D image) of each real micrograph."""
    import imageio.v3 as iio
    import tifffile

    for f in sorted((data / "ampis_powder_sem").glob("*.png")):
        yield f"ampis_{f.stem[:8]}_{f.stem[8:15]}", iio.imread(f)
    for f in sorted((data / "sem_sio2").glob("*.TIF"))[:3]:
        yield "sem_sio2_" + f.stem.split("_", 1)[-1].replace(" ", ""), tifffile.imread(f)[:SEM_BAR_ROW]
    yield "blobs", tifffile.imread(data / "blobs" / "blobs.tif")


def main(data: Path) -> None:
    pipe = default_pipeline()
    for name, img in images(data):
        img = img if img.ndim == 2 else img[..., 0]
        res = pipe.run(img, 1.0, name=name)
        t = res.table
        frag = fragment_share(res.labels)
        render_overlay(HERE / f"{name}.png", img, res.labels, t["label"], flag_of(t["edge"], t["resolved"]),
                       title=f"{name}: {len(t)} objects, {res.polarity} "
                             f"({res.info.get('polarity_confidence', float('nan')):.2f}), fragments {100 * frag:.1f} %, "
                             f"{res.status}" + (f": {', '.join(f.code for f in res.findings)}" if res.findings else ""),
                       max_px=1024)
        print(f"{name}: polarity {res.polarity} confidence {res.info.get('polarity_confidence', float('nan')):.2f} "
              f"level {float(np.mean(res.threshold)):.1f} objects {len(t)} fragments {100 * frag:.1f} % "
              f"status {res.status} {[f.code for f in res.findings]}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE.parents[2] / "shared" / "data")
