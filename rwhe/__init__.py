"""rwhe: robot-world and hand-eye calibration as one GTSAM factor graph.

``import rwhe`` is light: numpy and the data model only.  GTSAM is imported
when a solve starts; OpenCV and Rerun only by the image front end and the
recordings.
"""

from .errors import DegenerateError, DetectionError, InputError, RwheError
from .problem import Board, Camera, Capture, Corners, Dataset, Noise
from .setups import Setup
from .solve import SolveOptions, solve          # binds the function over the submodule's name

__version__ = "0.1.0"

__all__ = [
    "Board", "Camera", "Capture", "Corners", "Dataset", "Noise", "Setup",
    "RwheError", "InputError", "DegenerateError", "DetectionError",
    "solve", "SolveOptions", "Result", "load", "Session", "Calibration", "cross_validate",
]


def __getattr__(name):
    # Heavy parts load on first use so that `import rwhe` stays cheap.
    if name in ("Session", "SessionOptions", "Status"):
        from . import session as _session
        return getattr(_session, name)
    if name == "Result":
        from .result import Result
        return Result
    if name == "load":
        from .datasets import load
        return load
    if name == "Calibration":
        from .locate import Calibration
        return Calibration
    if name == "cross_validate":
        from .validation import cross_validate
        return cross_validate
    raise AttributeError(f"module 'rwhe' has no attribute {name!r}")
