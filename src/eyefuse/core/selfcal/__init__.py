"""Self-calibration: pinhole cameras from the tool's images at the robot's known positions.

numpy + scipy only. `CameraModel` is a calibrated camera (P, radial distortion),
`calibrate` estimates one from points (normalised DLT, then robust least squares) and says
whether the points determine it, `spread_moves` gives the moves that make them do so.
Maths and tests: docs/selfcal.md.
"""

from .batch import BatchCameras
from .calibrate import (
    Calibration,
    CalibrationSettings,
    calibrate,
    dlt,
    parameter_jacobian,
    spread,
)
from .camera import CameraModel, cross_matrix
from .motions import spread_moves

__all__ = [
    "BatchCameras",
    "Calibration",
    "CalibrationSettings",
    "CameraModel",
    "calibrate",
    "cross_matrix",
    "dlt",
    "parameter_jacobian",
    "spread",
    "spread_moves",
]
