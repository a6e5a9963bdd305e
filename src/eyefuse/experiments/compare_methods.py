"""The methods and camera set-ups of `eyefuse reproduce compare`.

Methods (every one runs in the same servo loop at the same gain s):

| name | what | module |
|---|---|---|
| `paper-ls` | the paper's least squares, eq. (9) | `core.estimators.least_squares` |
| `paper-kf` | the paper's Kalman filter, eq. (10)-(11), reproduced settings | `...kalman` |
| `broyden` | baseline: Broyden Jacobian updates (Jägersand et al. 1997) | `baselines.broyden` |
| `kf-jacobian` | baseline: Kalman-filter Jacobian (Qian & Su 2002) | `baselines.kf_jacobian` |
| `calibrated` | baseline: triangulation with the true cameras | `baselines.calibrated` |
| `km-kf` | known-motion Kalman filter on p, H fixed | `core.estimators.known_motion` |
| `km-kf-target` | the same with the static target in the state | `core.estimators.known_motion` |
| `km-rls` | known motion + filtered target + H refined by every move | `core.estimators.rls` |
| `km-rls-s1` | `km-rls` with full correction moves, s = 1 (supplementary) | `core.estimators.rls` |

Every method runs at the reproduced gain s except `km-rls-s1` (`GAIN_OVERRIDES`): with a
fixed s < 1 the residual after n moves lags the estimate by about 1/s frames, which no
estimator can avoid; that row shows what the estimate itself is worth.

Placements: `paper` is the paper's xz and yz cameras (J = 2) plus the xy camera (J = 3);
the paper has no six-camera set-up, so J = 6 is an extension defined here: the three paper
views plus the three views half-way between each pair of them (directions (1, −1, 0)/√2,
(0, −1, 1)/√2 and (1, 0, 1)/√2 from the scene centre, same distance and lens). `random`
draws `random_cameras(J)` afresh for every group of runs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from ..baselines import BroydenBaseline, CalibratedTriangulation, KalmanJacobianBaseline
from ..core.estimators import Estimator, KalmanFilter, LeastSquares
from ..core.estimators.known_motion import KnownMotionKalman, KnownMotionSettings
from ..core.estimators.rls import KnownMotionRLS
from ..errors import ConfigError
from ..sim import PinholeCamera, look_at, paper_cameras, random_cameras
from .paper_settings import PaperSettings

__all__ = [
    "GAIN_OVERRIDES",
    "METHODS",
    "OURS",
    "PLACEMENT_NAMES",
    "cameras_for",
    "make_estimator",
]

OURS = ("km-kf", "km-kf-target", "km-rls")
"""eyefuse's estimators at the common gain (the Done criteria of issue 5 look at these)."""
METHODS = ("paper-ls", "paper-kf", "broyden", "kf-jacobian", "calibrated", *OURS, "km-rls-s1")
GAIN_OVERRIDES = {"km-rls-s1": 1.0}
PLACEMENT_NAMES = ("paper", "random")

_FACTORIES: dict[str, Callable[[Sequence[PinholeCamera], PaperSettings], Estimator]] = {
    "paper-ls": lambda cams, s: LeastSquares(),
    "paper-kf": lambda cams, s: KalmanFilter(s.kalman),
    "broyden": lambda cams, s: BroydenBaseline(),
    "kf-jacobian": lambda cams, s: KalmanJacobianBaseline(),
    "calibrated": lambda cams, s: CalibratedTriangulation(cams),
    "km-kf": lambda cams, s: KnownMotionKalman(KnownMotionSettings(filter_target=False)),
    "km-kf-target": lambda cams, s: KnownMotionKalman(KnownMotionSettings(filter_target=True)),
    "km-rls": lambda cams, s: KnownMotionRLS(),
    "km-rls-s1": lambda cams, s: KnownMotionRLS(),
}

_EXTRA_VIEWS = (
    np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0),
    np.array([0.0, -1.0, 1.0]) / np.sqrt(2.0),
    np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0),
)


def make_estimator(
    method: str, cameras: Sequence[PinholeCamera], settings: PaperSettings
) -> Estimator:
    """A fresh estimator for `method`; only `calibrated` looks at the true `cameras`."""
    if method not in _FACTORIES:
        raise ConfigError("method", method, "one of " + ", ".join(METHODS))
    return _FACTORIES[method](cameras, settings)


def paper_extended_cameras(n_cameras: int, distance_mm: float) -> list[PinholeCamera]:
    """The paper's cameras (J = 2, 3) or the six-camera extension (J = 6)."""
    if n_cameras in (2, 3):
        return paper_cameras(n_cameras, distance_mm=distance_mm)
    if n_cameras != 6:
        raise ConfigError("cameras", n_cameras, "2, 3 or 6 for the paper placement")
    cameras = paper_cameras(3, distance_mm=distance_mm)
    for direction in _EXTRA_VIEWS:
        centre = distance_mm * direction
        cameras.append(PinholeCamera(look_at(centre, np.zeros(3)), centre))
    return cameras


def cameras_for(
    placement: str, n_cameras: int, distance_mm: float, rng: np.random.Generator
) -> list[PinholeCamera]:
    """The cameras of one group of runs."""
    if placement == "paper":
        return paper_extended_cameras(n_cameras, distance_mm)
    if placement == "random":
        return random_cameras(n_cameras, distance_mm=distance_mm, rng=rng)
    raise ConfigError("placement", placement, "one of " + ", ".join(PLACEMENT_NAMES))
