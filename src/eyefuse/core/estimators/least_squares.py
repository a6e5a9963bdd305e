"""The paper's least-squares solution, eq. (9): one frame at a time, no memory."""

from __future__ import annotations

from ..fusion import weighted_least_squares
from .base import Estimate, Estimator, Frame

__all__ = ["LeastSquares"]


class LeastSquares(Estimator):
    """ξ = (HᵀWH)⁻¹ HᵀW z for every frame independently (W = camera weights)."""

    name = "LS"

    def update(self, frame: Frame) -> Estimate:
        return self._estimate(weighted_least_squares(self.H, frame.z, frame.weights))
