"""excavision: which metal object, where, and how sure — from range images of partly buried shells.

The native core (`excavision._core`, C++17) does every per-pixel and per-point loop; this package
holds configuration, catalogs, datasets, the simulator, metal-finder fusion and the CLI.
"""
from __future__ import annotations

try:
    from . import _core
except ImportError as exc:  # pragma: no cover - exercised only on a broken install
    raise ImportError(
        "excavision's native module excavision._core could not be imported "
        f"({exc}). Rebuild it: `pip install --force-reinstall --no-deps .` from the source tree "
        "(or `pip install -e . --no-build-isolation` for a developer install), and make sure the "
        "Debian packages libopencv-dev libpcl-dev are installed (the module links their libraries)."
    ) from exc

from .errors import FileFormatError, InvalidInputError, NumericalError
from .types import Camera, Pose, BodyOfRevolution, Detection, axis_angles, axis_from_angles
from .config import Config
from .catalog import Catalog
from . import io
from .fit import Cylinder, fit_cylinder
from . import sim
from .identify import Result, identify
from . import stereo
from . import segment as segmentation
from .segment import segment, watershed
from . import conic
from .conic import Conic, fit_conic
from .axis_paper import PaperAxisResult, paper_axis

__version__: str = _core.__version__

__all__ = [
    "__version__",
    "BodyOfRevolution",
    "Camera",
    "Catalog",
    "Conic",
    "Config",
    "Cylinder",
    "Detection",
    "FileFormatError",
    "InvalidInputError",
    "NumericalError",
    "PaperAxisResult",
    "Pose",
    "Result",
    "axis_angles",
    "axis_from_angles",
    "fit_cylinder",
    "identify",
    "conic",
    "fit_conic",
    "paper_axis",
    "io",
    "sim",
    "stereo",
    "segment",
    "segmentation",
    "watershed",
]
