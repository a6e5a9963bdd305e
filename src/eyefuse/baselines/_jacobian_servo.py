"""What the two Jacobian-estimating baselines share: the secant data and the image-based step.

Given an image Jacobian Ĵ (B, 2J, 3), px/mm, the Cartesian error follows from the image
error z = f_m − f_g by weighted least squares, p̂ = (ĴᵀWĴ)⁻¹ĴᵀW z (eq. 9 with Ĵ in
place of H, so that ξ = D⁻¹ p̂).
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from ..core.affine import jacobian_from_test_moves
from ..core.estimators.base import Estimate, Estimator, Frame
from ..core.fusion import weighted_least_squares

__all__ = ["SecantJacobianEstimator", "image_based_estimate", "secant_pair"]


def image_based_estimate(
    jacobian: np.ndarray, z: np.ndarray, weights: np.ndarray, test_moves: np.ndarray
) -> Estimate:
    """The error estimate p̂ (B, 3) mm from Ĵ (B, 2J, 3), z (B, 2J) and camera weights."""
    return Estimate.from_error(weighted_least_squares(jacobian, z, weights), test_moves)


def secant_pair(
    tool_px: np.ndarray,
    previous_px: np.ndarray | None,
    weights: np.ndarray,
    previous_weights: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Observed image step Δf (B, 2J) px and the rows (B, 2J) valid in both frames."""
    B = tool_px.shape[0]
    if previous_px is None or previous_weights is None:
        return np.zeros((B, tool_px[0].size)), np.zeros((B, tool_px[0].size), dtype=bool)
    valid = np.repeat((weights > 0) & (previous_weights > 0), 2, axis=1)
    step = (tool_px - previous_px).reshape(B, -1)
    return np.where(valid, step, 0.0), valid


class SecantJacobianEstimator(Estimator):
    """An image Jacobian Ĵ (B, 2J, 3) started from the test moves, Ĵ₀ = H D⁻¹, refined
    from each correction move Δm and its observed tool image step Δf, and the image-based
    step p̂ = Ĵ⁺ z. Subclasses say how one (Δf, Δm) pair refines Ĵ."""

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        self._previous: tuple[np.ndarray, np.ndarray] | None = None

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self.jacobian = jacobian_from_test_moves(H, D)
        self._previous = None  # the test moves came in between

    @abstractmethod
    def _refine(self, step: np.ndarray, valid: np.ndarray, move: np.ndarray) -> None:
        """Fold in Δf (B, 2J) px, its valid rows (B, 2J) and Δm (B, 3) mm."""

    def update(self, frame: Frame) -> Estimate:
        prev_px, prev_w = self._previous if self._previous else (None, None)
        step, valid = secant_pair(frame.tool_px, prev_px, frame.weights, prev_w)
        self._refine(step, valid, frame.moved_mm)
        self._previous = (frame.tool_px, frame.weights)
        return image_based_estimate(self.jacobian, frame.z, frame.weights, self.D)
