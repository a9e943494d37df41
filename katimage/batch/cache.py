"""Per-image result cache keyed by content, pipeline and version.

An entry is valid for exactly one combination of

- the image file's bytes (sha256),
- the pipeline's canonical TOML text,
- the calibration override (``px_um`` or none),
- the katimage version,

so a re-run re-measures only new or changed images, and a changed pipeline or
override re-measures everything. Changing the d_C estimator touches no entry.

Layout under ``RESULTS/.cache/``: ``<key>.json`` (status, frames, warnings, error) plus,
per frame, ``<key>.<frame>.csv`` (particle table) and ``<key>.<frame>.png`` (QA overlay).
Every file is written atomically and the JSON last: an entry without its JSON (an
interrupted run) does not exist, so the next run simply redoes that image. The JSON
records the sha256 of every frame file; an entry whose files do not match (truncated,
edited, damaged) is a miss, never an error.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["CACHE_DIR", "bytes_sha256", "cache_key", "file_sha256", "entry_paths", "load_entry", "store_meta"]

CACHE_DIR = ".cache"
#: bump when the layout of an entry changes
_LAYOUT = "2"


def file_sha256(path: str | os.PathLike, *, chunk: int = 1 << 20) -> str:
    """sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def bytes_sha256(data: bytes) -> str:
    """sha256 hex digest of bytes in memory (the bytes an image was decoded from)."""
    return hashlib.sha256(data).hexdigest()


def cache_key(content_sha256: str, pipeline_toml: str, px_um: float | None, version: str) -> str:
    """The key of one image's entry (sha256 hex of its inputs).

    Parameters
    ----------
    content_sha256 : str
        :func:`file_sha256` of the image file.
    pipeline_toml : str
        Canonical TOML of the pipeline (``Pipeline.dumps()``).
    px_um : float or None
        Calibration override [um/px].
    version : str
        katimage version.
    """
    h = hashlib.sha256()
    for part in (_LAYOUT, content_sha256, pipeline_toml, "none" if px_um is None else repr(float(px_um)), version):
        h.update(part.encode("utf-8"))
        h.update(b"\0")
    return h.hexdigest()


def entry_paths(cache_dir: Path, key: str, frame: int) -> tuple[Path, Path]:
    """(particle CSV, overlay PNG) of one frame of an entry."""
    return cache_dir / f"{key}.{frame}.csv", cache_dir / f"{key}.{frame}.png"


#: statuses an entry can have
_STATUSES = ("ok", "empty", "failed")


def load_entry(cache_dir: Path, key: str, frame_keys: tuple[str, ...] = ()) -> dict[str, Any] | None:
    """The entry's metadata, or None when absent, unreadable, incomplete or damaged.

    Every frame file must match the sha256 its metadata records (``csv_sha256``,
    ``png_sha256`` for an overlay): a truncated or edited file makes the entry a miss,
    and so does metadata without a valid ``status``, ``warnings`` list or one of
    ``frame_keys`` in a frame.
    """
    meta_path = cache_dir / f"{key}.json"
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        if (not isinstance(meta, dict) or meta.get("key") != key or meta.get("status") not in _STATUSES
                or not isinstance(meta.get("frames", []), list) or not isinstance(meta.get("warnings", []), list)):
            return None
        for fr in meta.get("frames", []):
            if not isinstance(fr, dict) or any(k not in fr for k in frame_keys):
                return None
            csv, png = entry_paths(cache_dir, key, fr["frame"])
            if file_sha256(csv) != fr["csv_sha256"]:
                return None
            if fr.get("overlay") and file_sha256(png) != fr["png_sha256"]:
                return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return meta


def store_meta(cache_dir: Path, key: str, meta: dict[str, Any]) -> None:
    """Commit an entry: write its JSON (after its CSV/PNG files), atomically."""
    from katimage.jsonio import write_json

    meta = dict(meta, key=key)
    write_json(cache_dir / f"{key}.json", meta, sort_keys=True)
