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

    name = "LS"

    def __init__(self) -> None:
        self._forget()

    def reset(self, n_runs: int) -> None:
        super().reset(n_runs)
        self._forget()

    def _forget(self) -> None:
        self._normal = NormalMatrix()
        self._A: np.ndarray | None = None
        self._inverse: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3, 3)), np.zeros(0, bool))

    def update(self, frame: Frame) -> Estimate:
        A, b = self._normal(self.H, frame.z, frame.weights)
        if A is not self._A:
            self._A, self._inverse = A, normal_inverse(A)
        return self._estimate(solve_normal(self._inverse, b))
