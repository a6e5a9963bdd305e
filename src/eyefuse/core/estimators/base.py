"""What every estimator of the fusion coefficients ξ offers the servo loop."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["Estimate", "Estimator", "Frame"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Frame:
    """What the servo hands an estimator each iteration.

    Attributes:
        z: (B, 2J) stacked image error f_m - f_g, px; zero rows where a camera is unused.
        tool_px: (B, J, 2) tool image, px (may hold NaN where `weights` is 0).
        goal_px: (B, J, 2) goal image (target plus projected goal offset), px.
        weights: (B, J) camera weights >= 0 (0 = camera unused this frame).
        moved_mm: (B, 3) the correction move commanded since the previous frame (zero on
            the first frame after the test moves), robot base frame, mm.
    """

    z: FloatArray
    tool_px: FloatArray
    goal_px: FloatArray
    weights: FloatArray
    moved_mm: FloatArray


@dataclass(frozen=True)
class Estimate:
    """An estimate of ξ and of the Cartesian error d_e = D ξ it implies (eq. 5).

    Attributes:
        xi: (B, 3) fusion coefficients.
        error_mm: (B, 3) d_e = m - g estimate, mm; the servo moves by -s·d_e.
        covariance_mm2: (B, 3, 3) covariance of `error_mm` where the estimator has one.
    """

    xi: FloatArray
    error_mm: FloatArray
    covariance_mm2: FloatArray | None = None


class Estimator(ABC):
    """Estimates ξ in z = H ξ from a sequence of frames, for B runs at once.

    Contract: `reset(n_runs)` once, `set_jacobian(H, test_moves)` after the test moves
    (and, after `displaced(delta_mm)`, again after new test moves), then `update(frame)`
    once per iteration.
    """

    H: FloatArray
    test_moves: FloatArray

    def reset(self, n_runs: int) -> None:
        """Forget everything: a new approach of `n_runs` runs starts."""
        self.n_runs = n_runs

    def set_jacobian(self, H: FloatArray, test_moves: FloatArray) -> None:
        """Use H (B, 2J, 3), px, measured with the test moves D (3, 3), mm (columns)."""
        self.H = H
        self.test_moves = test_moves

    def displaced(  # noqa: B027 (a no-op by default)
        self, delta_mm: FloatArray, goal_shift_px: FloatArray | None = None
    ) -> None:
        """New test moves were made: called before `set_jacobian` with their effects.

        Args:
            delta_mm: (B, 3) how far the tool moved, mm (`Frame.moved_mm` does not
                include test moves).
            goal_shift_px: (B, J, 2) how far every goal image moved, px: the goal is the
                target plus Δc projected through the test moves' R̂, so a new R̂ moves it
                although the target did not (None: it did not move).

        Estimators without a motion model have nothing to do.
        """

    @abstractmethod
    def update(self, frame: Frame) -> Estimate:
        """Fold in one frame and return the current estimate."""

    def _estimate(self, xi: FloatArray, cov_xi: FloatArray | None = None) -> Estimate:
        D = self.test_moves
        error = xi @ D.T
        cov = None if cov_xi is None else D @ cov_xi @ D.T
        return Estimate(xi=xi, error_mm=error, covariance_mm2=cov)
