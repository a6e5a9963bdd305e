"""Orientation control with track points (issue 11): the orientation stage as a World for
THE servo loop (`views`), track-point contrasts (`contrasts`), the rotation criterion
(`termination`) and the rejected alternative, one fusion equation with six unknowns
(`stacked`, kept for the comparison)."""

from .contrasts import contrasts, helmert
from .termination import RotationStep
from .views import (
    ROTATION_CURVATURE,
    ROTATION_REPEATABILITY_DEG,
    OrientationView,
    ToolFrameView,
    camera_of,
)

__all__ = [
    "ROTATION_CURVATURE",
    "ROTATION_REPEATABILITY_DEG",
    "OrientationView",
    "RotationStep",
    "ToolFrameView",
    "camera_of",
    "contrasts",
    "helmert",
]
