"""What the two Jacobian-estimating baselines share: the image-based control step.

Given an image Jacobian Ĵ (B, 2J, 3), px/mm, the Cartesian error follows from the image
error z = f_m − f_g by weighted least squares, p̂ = (ĴᵀWĴ)⁻¹ĴᵀW z (eq. 9 with Ĵ in
place of H, so that ξ = D⁻¹ p̂).
"""

from __future__ import annotations

import numpy as np

from ..core.estimators.base import Estimate
from ..core.fusion import weighted_least_squares

__all__ = ["image_based_estimate", "secant_pair"]


def image_based_estimate(
    jacobian: np.ndarray, z: np.ndarray, weights: np.ndarray, test_moves: np.ndarray
) -> Estimate:
    """The error estimate p̂ (B, 3) mm from Ĵ (B, 2J, 3), z (B, 2J) and camera weights."""
    p = weighted_least_squares(jacobian, z, weights)
    return Estimate(xi=p @ np.linalg.inv(test_moves).T, error_mm=p)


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
