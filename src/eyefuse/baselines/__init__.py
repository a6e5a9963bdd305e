"""Methods eyefuse is compared against, named as baselines.

- `BroydenBaseline`: uncalibrated visual servoing with an image Jacobian estimated by
  rank-one secant updates (Jägersand, Fuentes & Nelson 1997).
- `KalmanJacobianBaseline`: the image Jacobian as the state of a Kalman filter (Qian &
  Su 2002).
- `CalibratedTriangulation`: the calibrated oracle, triangulation with the TRUE cameras
  (position-based servoing); the only controller in the project allowed to see them.

They live apart from `eyefuse.core` because they are not the paper's method and because
the oracle needs the simulator's true cameras, which `core` must never import; all three
implement the same `Estimator` interface and run in the same servo loop.
"""

from .broyden import BroydenBaseline, BroydenSettings
from .calibrated import CalibratedTriangulation
from .kf_jacobian import KalmanJacobianBaseline, KalmanJacobianSettings

__all__ = [
    "BroydenBaseline",
    "BroydenSettings",
    "CalibratedTriangulation",
    "KalmanJacobianBaseline",
    "KalmanJacobianSettings",
]
