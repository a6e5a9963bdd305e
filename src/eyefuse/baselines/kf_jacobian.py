"""Baseline: Kalman-filter estimation of the image Jacobian (Qian & Su 2002).

The state is the image Jacobian, row by row (r_ρ ∈ R³ px/mm for each of the 2J image
rows), a random walk observed through every move:

    r_ρ(k+1) = r_ρ(k) + η,  η ~ N(0, q I) per move;    Δf_ρ(k) = Δm(k)ᵀ r_ρ(k) + v,  v ~ N(0, ρ_v).

Started from the test moves, r̂ = rows of H D⁻¹ with covariance `p0` I. The error
estimate is the image-based least-squares step p̂ = Ĵ⁺ z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ._jacobian_servo import SecantJacobianEstimator

__all__ = ["KalmanJacobianBaseline", "KalmanJacobianSettings"]


@dataclass(frozen=True)
class KalmanJacobianSettings:
    """Attributes:
    p0: initial variance of each Jacobian entry, (px/mm)².
    q: plant noise variance per move and entry, (px/mm)².
    r: ρ_v, variance of one observed image step, px² (two frames' noise: 2σ²).
    """

    p0: float = 0.01
    q: float = 1e-5
    r: float = 10.0

    def __post_init__(self) -> None:
        for key in ("p0", "q", "r"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"kf_jacobian.{key}", value, "a finite variance > 0")


class KalmanJacobianBaseline(SecantJacobianEstimator):
    """Image Jacobian as the state of a per-row Kalman filter; image-based step."""

    def __init__(self, settings: KalmanJacobianSettings | None = None) -> None:
        self.settings = settings or KalmanJacobianSettings()

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        B, M = H.shape[:2]
        self.P = np.tile(np.eye(3) * self.settings.p0, (B, M, 1, 1))

    def _refine(self, step: np.ndarray, valid: np.ndarray, move: np.ndarray) -> None:
        s = self.settings
        moved = np.any(move != 0.0, axis=1)  # the Jacobian drifts only when the robot moves
        self.P = self.P + np.eye(3) * (s.q * moved)[:, None, None, None]
        Pm = np.einsum("brij,bj->bri", self.P, move)  # (B, 2J, 3)
        S = np.einsum("bi,bri->br", move, Pm) + s.r
        gain = np.where(valid[..., None], Pm / S[..., None], 0.0)
        innovation = step - np.einsum("bri,bi->br", self.jacobian, move)
        self.jacobian = self.jacobian + gain * innovation[..., None]
        self.P = self.P - gain[..., :, None] * Pm[..., None, :]
