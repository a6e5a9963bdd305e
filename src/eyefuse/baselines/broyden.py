"""Baseline: Broyden uncalibrated visual servoing (Jägersand, Fuentes & Nelson 1997).

The image Jacobian Ĵ (2J × 3, px/mm) starts from the test moves, Ĵ₀ = H D⁻¹, and after
every correction move Δm with observed tool image step Δf takes the rank-one secant
(Broyden) update

    Ĵ ← Ĵ + α (Δf − Ĵ Δm) Δmᵀ / (Δmᵀ Δm),

which makes Ĵ reproduce the last move exactly for α = 1. Moves shorter than
`min_move_mm` are skipped (the usual safeguard: their Δf is mostly pixel noise). The
error estimate is the image-based least-squares step p̂ = Ĵ⁺ z.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ._jacobian_servo import SecantJacobianEstimator

__all__ = ["BroydenBaseline", "BroydenSettings"]


@dataclass(frozen=True)
class BroydenSettings:
    """Attributes:
    alpha: α, the update rate, 0 < α <= 1.
    min_move_mm: shortest move that updates Ĵ, mm.
    """

    alpha: float = 1.0
    min_move_mm: float = 5.0

    def __post_init__(self) -> None:
        if not (np.isfinite(self.alpha) and 0 < self.alpha <= 1):
            raise ConfigError("broyden.alpha", self.alpha, "a rate with 0 < alpha <= 1")
        if not (np.isfinite(self.min_move_mm) and self.min_move_mm >= 0):
            raise ConfigError("broyden.min_move_mm", self.min_move_mm, "a length in mm >= 0")


class BroydenBaseline(SecantJacobianEstimator):
    """Image Jacobian by Broyden rank-one updates; image-based least-squares step."""

    def __init__(self, settings: BroydenSettings | None = None) -> None:
        self.settings = settings or BroydenSettings()

    def _refine(self, step: np.ndarray, valid: np.ndarray, move: np.ndarray) -> None:
        length2 = np.sum(move**2, axis=1)
        use = length2 >= max(self.settings.min_move_mm**2, 1e-12)
        predicted = np.einsum("bri,bi->br", self.jacobian, move)
        residual = np.where(valid & use[:, None], step - predicted, 0.0)
        scale = self.settings.alpha / np.where(use, length2, 1.0)
        self.jacobian = self.jacobian + scale[:, None, None] * residual[..., None] * move[:, None]
