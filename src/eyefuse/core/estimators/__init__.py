"""Estimators of the fusion coefficients ξ; each is usable by the one servo loop.

The paper's: `LeastSquares` (eq. 9), `KalmanFilter` (eq. 10-11). Beyond it (issue 5,
docs/estimators.md): `KnownMotionKalman` (the robot's known moves in the state model,
optionally the static target too), `KnownMotionRLS` (plus the image Jacobian refined by
every correction move), and `StaticTarget`, the target filter they share.
`EstimatorWrapper` hands every hook on to an inner estimator (recorders, probes).
"""

from .base import Estimate, Estimator, Frame
from .kalman import KalmanFilter, KalmanSettings
from .known_motion import KnownMotionKalman, KnownMotionSettings
from .least_squares import LeastSquares
from .rls import KnownMotionRLS, RLSSettings
from .target_filter import StaticTarget
from .wrappers import EstimatorWrapper

__all__ = [
    "Estimate",
    "Estimator",
    "EstimatorWrapper",
    "Frame",
    "KalmanFilter",
    "KalmanSettings",
    "KnownMotionKalman",
    "KnownMotionRLS",
    "KnownMotionSettings",
    "LeastSquares",
    "RLSSettings",
    "StaticTarget",
]
