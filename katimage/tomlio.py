"""TOML files: reading with errors that name the file, writing atomically.

Reading uses the standard library (``tomllib``); writing uses ``tomli-w``. TOML has no
null: keys whose value is ``None`` are dropped when writing (plugins treat a missing
optional parameter as ``None``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

from katimage.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load_toml", "loads_toml", "dump_toml", "dumps_toml"]


def loads_toml(text: str, *, where: str = "<string>") -> dict[str, Any]:
    """Parse TOML text; a syntax error becomes a :class:`ConfigError` naming ``where``."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where}: invalid TOML: {exc}") from None


def load_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file (ConfigError when missing or invalid)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read ({exc})") from None
    return loads_toml(text, where=str(path))


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_drop_none(v) for v in obj]
    return obj


def dumps_toml(data: dict[str, Any]) -> str:
    """TOML text for a dict of TOML-compatible values (None dropped)."""
    import tomli_w

    return tomli_w.dumps(_drop_none(data))


def dump_toml(data: dict[str, Any], path: str | os.PathLike) -> None:
    """Write a dict as TOML, atomically."""
    from katimage.imageio import atomic_write

    with atomic_write(path, "w", encoding="utf-8") as fh:
        fh.write(dumps_toml(data))
