"""JSON output: one conversion to JSON types and one atomic writer.

Reports, truth files and cache entries never contain NaN or inf: :func:`json_safe`
maps undefined numbers to ``null`` (the result's status says why) and :func:`write_json`
refuses anything JSON cannot represent.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

import numpy as np

__all__ = ["json_safe", "write_json"]


def json_safe(obj: Any) -> Any:
    """Convert numpy scalars/arrays and tuples to JSON types; NaN/inf become None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


def write_json(path: str | os.PathLike, obj: Any, *, indent: int = 1, sort_keys: bool = False) -> None:
    """Write ``obj`` as JSON, atomically; NaN and inf are refused (ValueError)."""
    from katimage.imageio import atomic_write

    with atomic_write(path, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=indent, sort_keys=sort_keys, allow_nan=False)
        fh.write("\n")
