"""katimage: the Kinetic Adhesion Test from micrographs.

Size every particle of a dispersed powder before and after an impact, find the
critical diameter d_C where the size distribution is cut off, and turn it into the
adhesive energy Gamma (Eq. 12); or measure RICM contact radii a0 and use Eq. 14.

Importing :mod:`katimage` is cheap: it imports neither Qt nor napari, and subpackages
load on first use.
"""

__version__ = "0.1.0"

from katimage.errors import CalibrationError, ConfigError, ImageReadError, InputError, KatimageError

__all__ = [
    "__version__",
    "CalibrationError",
    "ConfigError",
    "ImageReadError",
    "InputError",
    "KatimageError",
]
