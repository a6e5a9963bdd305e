"""The paper's least-squares solution, eq. (9): one frame at a time, no memory."""

from __future__ import annotations

import numpy as np

from ..fusion import NormalMatrix, normal_inverse, solve_normal
from .base import Estimate, Estimator, Frame

__all__ = ["LeastSquares"]


class LeastSquares(Estimator):
    """ξ = (HᵀWH)⁻¹ HᵀW z for every frame independently (W = camera weights).

    Exactly `fusion.weighted_least_squares` per frame; (HᵀWH)⁻¹ is kept while H and the
    weights stay the same.
    """

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        self._normal = NormalMatrix()
        self._inverse: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3, 3)), np.zeros(0, bool))

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self._normal.new_jacobian(H)

    def update(self, frame: Frame) -> Estimate:
        A, b, changed = self._normal(frame.z, frame.weights)
        if changed.any():
            self._inverse = normal_inverse(A)
        return Estimate.from_xi(solve_normal(self._inverse, b), self.D)
