"""eyefuse: uncalibrated hand-eye coordination with a redundant camera system.

Positions a robot's tool point at a target seen by two or more cameras that nobody
calibrated (Scheering & Kersting): three Cartesian test moves give the fusion matrix H,
and the fusion equation z = H ξ, solved each frame, gives the next correction move.

    >>> import numpy as np, eyefuse
    >>> rng = np.random.default_rng(1)
    >>> world = eyefuse.SimWorld(eyefuse.paper_cameras(2), eyefuse.sample_scenario(100, rng),
    ...                          noise_px=np.sqrt(5), rng=rng)
    >>> result = eyefuse.servo(world, eyefuse.make_estimator("paper-kf"), eyefuse.ServoConfig())
    >>> print(result.statuses()[0])
    CARTESIAN_STEP

The names below are the public API: what the README, the docs and the examples use.
Beyond them, these sub-packages keep an API of their own (their `__all__`):
`eyefuse.methods` (the estimator registry), `eyefuse.sim` (cameras, placements, faults;
`eyefuse.sim.robot_faults`: robots that misbehave), `eyefuse.baselines`, `eyefuse.scene`
and `eyefuse.vision` (the MuJoCo/OpenCV extra), `eyefuse.experiments` (the registry
behind `eyefuse reproduce`; `eyefuse.experiments.paper.settings`: the paper's readings).
Everything else is an implementation module, free to change.
"""

from .core.estimators import (
    Estimate,
    Estimator,
    EstimatorWrapper,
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
from .core.health import CameraState, Decision, HealthSettings
from .core.safety import SafetyLimits
from .core.status import Status
from .core.stopping import CovarianceStop
from .core.termination import (
    CartesianStep,
    Criterion,
    ImageStep,
    Progress,
    StepMeasure,
    Termination,
)
from .errors import (
    ConfigError,
    EyefuseError,
    MeasurementError,
    NotInstalledError,
    RankDeficientError,
)
from .methods import ESTIMATORS, MethodSpec, estimator_names, make_estimator
from .servo import IterationLog, ServoConfig, ServoResult, servo
from .sim import (
    FAULTS,
    Bumped,
    Dropout,
    Fault,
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

__all__ = [  # noqa: RUF022 (grouped by concept, as the README reads)
    # the loop and what it returns
    "servo",
    "ServoConfig",
    "ServoResult",
    "IterationLog",
    "Status",
    # the world a servo drives
    "World",
    "Observation",
    # settings: safety, termination, camera health
    "SafetyLimits",
    "Termination",
    "Criterion",
    "Progress",
    "ImageStep",
    "CartesianStep",
    "CovarianceStop",
    "StepMeasure",
    "HealthSettings",
    "CameraState",
    "Decision",
    # estimators: the contract, the registry, the classes
    "Estimator",
    "EstimatorWrapper",
    "Frame",
    "Estimate",
    "make_estimator",
    "ESTIMATORS",
    "MethodSpec",
    "estimator_names",
    "KalmanFilter",
    "KalmanSettings",
    "LeastSquares",
    "KnownMotionKalman",
    "KnownMotionRLS",
    "KnownMotionSettings",
    "RLSSettings",
    "StaticTarget",
    # the simulation
    "SimWorld",
    "PinholeCamera",
    "ParallelCamera",
    "paper_cameras",
    "random_cameras",
    "sample_scenario",
    "Fault",
    "FAULTS",
    "Bumped",
    "Dropout",
    "IntermittentDropout",
    "Noisy",
    "SameDifferentPoints",
    "SamePoint",
    "WrongMatches",
    # errors
    "EyefuseError",
    "ConfigError",
    "MeasurementError",
    "NotInstalledError",
    "RankDeficientError",
    "__version__",
]
