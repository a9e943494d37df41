"""Errors a user can fix. The CLI prints them as one line and exits with code 2.

Every message names what is wrong (file, parameter, value) and how to fix it.
Programming errors are *not* subclasses of :class:`KatimageError` and keep their
tracebacks.
"""

from __future__ import annotations

__all__ = ["KatimageError", "ConfigError", "CalibrationError", "ImageReadError", "InputError", "OutputError"]


class KatimageError(Exception):
    """Base of all user-facing errors (bad input, bad configuration)."""


class ConfigError(KatimageError, ValueError):
    """An invalid parameter, configuration file, plugin name or material."""


class InputError(KatimageError, ValueError):
    """Invalid numerical input to a public function (non-positive, NaN, wrong shape)."""


class ImageReadError(KatimageError, OSError):
    """An image file that cannot be read or is not a usable 2-D image."""


class CalibrationError(KatimageError, ValueError):
    """No pixel size for an image: neither in the file nor given by the user."""


class OutputError(KatimageError, OSError):
    """An output file or folder that cannot be written (read-only, full disk, a folder in the way)."""
