"""A Kalman filter whose state model includes the robot's known motion.

The paper's filter models ξ as a random walk, so that every correction move looks like
plant noise. But the robot knows what it commanded: with the Cartesian error p = m − g
(mm) as the state, the plant is exact,

    p(k+1) = p(k) + Δm(k) + v,   v ~ N(0, (ε ‖Δm‖)² I)   (Δm = `Frame.moved_mm`),

and every frame is a measurement of the same offset, shifted by known moves. The plant
noise is the motion's share of the model error: a move Δm changes the image by R Δm
while the fixed model predicts R̂ Δm, which in p reads as an error ≈ ε ‖Δm‖ with ε the
relative error of R̂; it makes the filter forget frames in proportion to the distance
travelled since (ε = 0: a pure information sum). With the
static target filtered too (`filter_target`), the goal images b (2J px) join the state:

    tool:  f_m(k) = b + R̂ p(k) + w_m,    goal: f_g(k) = b + w_g,    w ~ N(0, σ² I),

otherwise the measurement is the paper's z(k) = R̂ p(k) + w, Var w = 2σ² I. R̂ = H D⁻¹
comes from the test moves and is not refined here; its error (covariance σ² C_r per row,
see `jacobian_prior`) and the pinhole curvature κ enter as measurement noise that grows
with the distance to the target (errors in variables),

    Var_row = σ² (v₀ + p̂ᵀ C_r p̂) + (½ κ ‖p̂‖²)²,

so far-away frames count little. In information form: predict Λ ← (Λ⁻¹ + Q)⁻¹, then
Λ ← Λ + Cᵀ W C, x ← x + Λ⁻¹ Cᵀ W (y − C x), W = diag(w_row / Var_row).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ..fusion import row_weights
from .base import Estimate, Estimator, Frame
from .jacobian_prior import jacobian_prior
from .target_filter import StaticTarget

__all__ = ["KnownMotionKalman", "KnownMotionSettings"]


@dataclass(frozen=True)
class KnownMotionSettings:
    """Settings of the known-motion filters.

    Attributes:
        filter_target: include the static goal images in the state (else use z).
        curvature_px_per_mm2: κ, how fast the true local Jacobian changes with position,
            px/mm² (a pinhole at distance Z whose Jacobian has scale ‖r‖ has κ of order ‖r‖/Z).
        motion_noise: ε, relative error of a known move as the fixed R̂ sees it.
        errors_in_variables: inflate the measurement noise by R̂'s own uncertainty
            (p̂ᵀ C_r p̂); False leaves plain least squares (used by closed-form tests).
        prior_noise_px: σ₀, the pixel noise assumed before the target scatter tells.
        prior_std_mm: standard deviation of the (zero) prior on p, mm.
    """

    filter_target: bool = True
    curvature_px_per_mm2: float = 3e-4
    motion_noise: float = 0.2
    errors_in_variables: bool = True
    prior_noise_px: float = 2.0
    prior_std_mm: float = 1e4

    def __post_init__(self) -> None:
        if not (np.isfinite(self.curvature_px_per_mm2) and self.curvature_px_per_mm2 >= 0):
            raise ConfigError(
                "known_motion.curvature_px_per_mm2", self.curvature_px_per_mm2, "a number >= 0"
            )
        if not (np.isfinite(self.motion_noise) and self.motion_noise >= 0):
            raise ConfigError("known_motion.motion_noise", self.motion_noise, "a ratio >= 0")
        for key in ("prior_noise_px", "prior_std_mm"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"known_motion.{key}", value, "a finite number > 0")


class KnownMotionKalman(Estimator):
    """Known-motion Kalman filter over p (and b with `filter_target`), H fixed."""

    def __init__(self, settings: KnownMotionSettings | None = None) -> None:
        self.settings = settings or KnownMotionSettings()

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        n = 3 + (2 * n_cameras if self.settings.filter_target else 0)
        s = self.settings
        self.x = np.zeros((n_runs, n))
        self.info = np.tile(np.eye(n), (n_runs, 1, 1))
        self.info[:, :3, :3] /= s.prior_std_mm**2
        self.info[:, 3:, 3:] *= 1e-8  # b: effectively unknown
        self.target = StaticTarget(n_runs, n_cameras, s.prior_noise_px)

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self.x[:, :3] += moved_mm  # the test moves, unseen by `Frame.moved_mm`
        self.target.shift(goal_shift_px)
        if self.settings.filter_target:  # the goal images b are in the state
            self.x[:, 3:] += goal_shift_px.reshape(self.x.shape[0], -1)
        self.R, self.C_r = jacobian_prior(H, D)

    def update(self, frame: Frame) -> Estimate:
        B, J = frame.weights.shape
        self.x[:, :3] += frame.moved_mm
        self.target.add(frame.goal_px, frame.weights)
        var = self.target.noise_var_px2
        q = (self.settings.motion_noise**2 * np.sum(frame.moved_mm**2, axis=1)) / var
        if np.any(q > 0):
            cov = np.linalg.inv(self.info)
            cov[:, :3, :3] += q[:, None, None] * np.eye(3)
            self.info = np.linalg.inv(cov)
        p = self.x[:, :3]
        w = row_weights(frame.weights)
        spread = np.einsum("bi,ik,bk->b", p, self.C_r, p)
        if not self.settings.errors_in_variables:
            spread = np.zeros_like(spread)
        curv = (0.5 * self.settings.curvature_px_per_mm2 * np.sum(p**2, axis=1)) ** 2 / var
        if self.settings.filter_target:
            eye = np.broadcast_to(np.eye(2 * J), (B, 2 * J, 2 * J))
            C = np.concatenate(
                [
                    np.concatenate([self.R, eye], axis=2),
                    np.concatenate([np.zeros((B, 2 * J, 3)), eye], axis=2),
                ],
                axis=1,
            )
            y = np.concatenate([frame.tool_px.reshape(B, -1), frame.goal_px.reshape(B, -1)], 1)
            v_tool = 1.0 + spread + curv
            v = np.concatenate([np.repeat(v_tool[:, None], 2 * J, 1), np.ones((B, 2 * J))], 1)
            w = np.concatenate([w, w], axis=1)
        else:
            C, y = self.R, frame.z
            v = np.repeat((2.0 + spread + curv)[:, None], 2 * J, axis=1)
        y = np.where(w > 0, y, 0.0)
        Wr = w / v
        CtW = np.swapaxes(C, 1, 2) * Wr[:, None, :]
        self.info = self.info + CtW @ C
        innovation = y - np.einsum("brn,bn->br", C, self.x)
        self.x = self.x + np.linalg.solve(self.info, (CtW @ innovation[..., None]))[..., 0]
        cov = np.linalg.inv(self.info)[:, :3, :3] * var[:, None, None]
        return Estimate.from_error(self.x[:, :3].copy(), self.D, cov)
