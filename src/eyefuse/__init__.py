"""eyefuse: uncalibrated hand-eye coordination with a redundant camera system.

Positions a robot's tool point at a target seen by two or more cameras that nobody
calibrated (Scheering & Kersting): three Cartesian test moves give the fusion matrix H,
and the fusion equation z = H ξ, solved each frame, gives the next correction move.

    >>> import numpy as np, eyefuse
    >>> rng = np.random.default_rng(1)
    >>> world = eyefuse.SimWorld(eyefuse.paper_cameras(2), eyefuse.sample_scenario(100, rng),
    ...                          noise_px=np.sqrt(5), rng=rng)
    >>> result = eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig())
"""

from .core.estimators import Estimate, Estimator, Frame, KalmanFilter, KalmanSettings, LeastSquares
from .core.safety import SafetyLimits
from .core.status import Status
from .core.termination import CartesianStep, Criterion, ImageStep, StepMeasure, Termination
from .errors import (
    ConfigError,
    EyefuseError,
    MeasurementError,
    NotInstalledError,
    RankDeficientError,
)
from .servo import IterationLog, ServoConfig, ServoResult, servo
from .sim import (
    ParallelCamera,
    PinholeCamera,
    SimWorld,
    paper_cameras,
    random_cameras,
    sample_scenario,
)
from .world import Observation, World

__version__ = "0.1.0"

__all__ = [
    "CartesianStep",
    "ConfigError",
    "Criterion",
    "Estimate",
    "Estimator",
    "EyefuseError",
    "Frame",
    "ImageStep",
    "IterationLog",
    "KalmanFilter",
    "KalmanSettings",
    "LeastSquares",
    "MeasurementError",
    "NotInstalledError",
    "Observation",
    "ParallelCamera",
    "PinholeCamera",
    "RankDeficientError",
    "SafetyLimits",
    "ServoConfig",
    "ServoResult",
    "SimWorld",
    "Status",
    "StepMeasure",
    "Termination",
    "World",
    "__version__",
    "paper_cameras",
    "random_cameras",
    "sample_scenario",
    "servo",
]
