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

from .core.estimators import (
    Estimate,
    Estimator,
    Frame,
    KalmanFilter,
    KalmanSettings,
    KnownMotionKalman,
    KnownMotionRLS,
    KnownMotionSettings,
    LeastSquares,
    RLSSettings,
    StaticTarget,
)
from .core.health import HealthSettings
from .core.safety import SafetyLimits
from .core.status import Status
from .core.stopping import CovarianceStop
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
    FAULTS,
    Bumped,
    Dropout,
    IntermittentDropout,
    Noisy,
    ParallelCamera,
    PinholeCamera,
    SameDifferentPoints,
    SamePoint,
    SimWorld,
    WrongMatches,
    paper_cameras,
    random_cameras,
    sample_scenario,
)
from .world import Observation, World

__version__ = "0.1.0"

__all__ = [
    "FAULTS",
    "Bumped",
    "CartesianStep",
    "ConfigError",
    "CovarianceStop",
    "Criterion",
    "Dropout",
    "Estimate",
    "Estimator",
    "EyefuseError",
    "Frame",
    "HealthSettings",
    "ImageStep",
    "IntermittentDropout",
    "IterationLog",
    "KalmanFilter",
    "KalmanSettings",
    "KnownMotionKalman",
    "KnownMotionRLS",
    "KnownMotionSettings",
    "LeastSquares",
    "MeasurementError",
    "Noisy",
    "NotInstalledError",
    "Observation",
    "ParallelCamera",
    "PinholeCamera",
    "RLSSettings",
    "RankDeficientError",
    "SafetyLimits",
    "SameDifferentPoints",
    "SamePoint",
    "ServoConfig",
    "ServoResult",
    "SimWorld",
    "StaticTarget",
    "Status",
    "StepMeasure",
    "Termination",
    "World",
    "WrongMatches",
    "__version__",
    "paper_cameras",
    "random_cameras",
    "sample_scenario",
    "servo",
]
