"""The paper's Kalman filter, eq. (10)-(11): a random-walk state ξ.

    ξ(k+1) = ξ(k) + v,   v ~ N(0, Q)
    z(k)   = H ξ(k) + w, w ~ N(0, R)

Written in information form, so that camera weights (R_j = σ_R² / w_j, w_j = 0 drops the
camera) and the limit R → 0 (which the paper notes turns the filter into least squares)
need no special case:

    P⁻ = P + Q,   P⁺ = (P⁻⁻¹ + Hᵀ W H / σ_R²)⁻¹,   ξ⁺ = ξ + P⁺ Hᵀ W (z - H ξ) / σ_R².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ..fusion import NormalMatrix
from ..linalg3 import inv3
from .base import Estimate, Estimator, Frame

__all__ = ["KalmanFilter", "KalmanSettings"]


@dataclass(frozen=True)
class KalmanSettings:
    """Diagonal covariances of eq. (11) and the initial state.

    Attributes:
        p0: σ²_P(0|0), initial state variance (dimensionless, ξ is).
        q: σ²_Q, plant noise variance per iteration.
        r: σ²_R, measurement noise variance, px².
        xi0: ξ(0|0).
    """

    p0: float = 0.1
    q: float = 0.01
    r: float = 5.0
    xi0: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        for key in ("p0", "q", "r"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"kalman.{key}", value, "a finite variance > 0")
        if len(self.xi0) != 3 or not np.all(np.isfinite(self.xi0)):
            raise ConfigError("kalman.xi0", self.xi0, "three finite numbers")


class KalmanFilter(Estimator):
    """The paper's Kalman filter over ξ with P0, Q, R diagonal (eq. 10-11)."""

    name = "KF"

    def __init__(self, settings: KalmanSettings | None = None) -> None:
        self.settings = settings or KalmanSettings()

    def reset(self, n_runs: int) -> None:
        super().reset(n_runs)
        s = self.settings
        self.xi = np.tile(np.asarray(s.xi0, dtype=float), (n_runs, 1))
        self.P = np.tile(np.eye(3) * s.p0, (n_runs, 1, 1))
        self._normal = NormalMatrix()

    def update(self, frame: Frame) -> Estimate:
        s = self.settings
        P_prior = self.P + np.eye(3) * s.q
        innovation = frame.z - np.einsum("bri,bi->br", self.H, self.xi)
        A, b = self._normal(self.H, innovation, frame.weights)
        info = inv3(P_prior) + A / s.r
        P = inv3(info)
        self.P = np.asarray(0.5 * (P + np.swapaxes(P, 1, 2)), dtype=float)
        self.xi = self.xi + np.einsum("bik,bk->bi", self.P, b) / s.r
        return self._estimate(self.xi, self.P)
