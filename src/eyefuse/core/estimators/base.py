"""What every estimator of the fusion coefficients ξ offers the servo loop."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..memo import memo

__all__ = ["Estimate", "Estimator", "Frame"]

FloatArray = NDArray[np.float64]

_inverse = memo(np.linalg.inv)  # of the test moves D: the same every frame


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
        target_px: (B, J, 2) the target's own image, px, before the goal offset was added
            (None where a caller has only `goal_px`); for estimators that apply Δc in 3-D.
        goal_offset_mm: (3,) Δc, the goal relative to the target, robot base frame, mm
            (None: zero, or not known separately).
    """

    z: FloatArray
    tool_px: FloatArray
    goal_px: FloatArray
    weights: FloatArray
    moved_mm: FloatArray
    target_px: FloatArray | None = None
    goal_offset_mm: FloatArray | None = None


@dataclass(frozen=True)
class Estimate:
    """An estimate of ξ and of the Cartesian error d_e = D ξ it implies (eq. 5).

    Make one with `from_xi` or `from_error`: the conversion between ξ and d_e lives there.

    Attributes:
        xi: (B, 3) fusion coefficients.
        error_mm: (B, 3) d_e = m - g estimate, mm; the servo moves by -s·d_e.
        covariance_mm2: (B, 3, 3) covariance of `error_mm` where the estimator has one.
        mode: (B,) int8, which model made the estimate, for estimators with more than one
            (the perspective estimator: 0 affine, 1 pinhole); None for the others.
        flags: (B, J) int8 `core.health.Check` bits the estimator raised on cameras (a
            calibrated camera that disagrees with the others); None: none raised.
    """

    xi: FloatArray
    error_mm: FloatArray
    covariance_mm2: FloatArray | None = None
    mode: NDArray[np.int8] | None = None
    flags: NDArray[np.int8] | None = None

    @classmethod
    def from_xi(
        cls, xi: FloatArray, D: FloatArray, covariance_mm2: FloatArray | None = None
    ) -> Estimate:
        """The estimate of ξ (B, 3) with d_e = D ξ (eq. 5); D (3, 3) the test moves, mm."""
        return cls(xi=xi, error_mm=xi @ D.T, covariance_mm2=covariance_mm2)

    @classmethod
    def from_error(
        cls, error_mm: FloatArray, D: FloatArray, covariance_mm2: FloatArray | None = None
    ) -> Estimate:
        """The estimate of d_e (B, 3) mm with ξ = D⁻¹ d_e; D (3, 3) the test moves, mm."""
        return cls(xi=error_mm @ _inverse(D).T, error_mm=error_mm, covariance_mm2=covariance_mm2)


class Estimator(ABC):
    """Estimates ξ in z = H ξ from a sequence of frames, for B runs at once.

    Contract, in the servo's order: `reset(n_runs, n_cameras)` once per approach, then
    `new_test_moves(H, D, moved_mm, goal_shift_px)` after every set of test moves (the
    first set too, with zero displacement) followed by `test_poses(...)` (the images at
    the test-move poses; ignored by default), and `update(frame)` once per iteration.
    Everything an estimator keeps from frame to frame is made in `reset` and told about
    new test moves by `new_test_moves`, the one hook for them.
    """

    n_runs: int
    n_cameras: int
    H: FloatArray
    """(B, 2J, 3) the test moves' fusion matrix in use, px (NaN before the first)."""
    D: FloatArray
    """(3, 3) the test moves, one per column, mm."""

    def reset(self, n_runs: int, n_cameras: int) -> None:
        """Forget everything: a new approach of `n_runs` runs with `n_cameras` cameras."""
        self.n_runs, self.n_cameras = n_runs, n_cameras
        self.H = np.full((n_runs, 2 * n_cameras, 3), np.nan)
        self.D = np.eye(3)

    def new_test_moves(
        self, H: FloatArray, D: FloatArray, moved_mm: FloatArray, goal_shift_px: FloatArray
    ) -> None:
        """Test moves were made: use their H from now on, and what they did.

        Args:
            H: (B, 2J, 3) the test moves' image displacements, px (rows of runs that made
                none are unchanged).
            D: (3, 3) the test moves, one per column, mm.
            moved_mm: (B, 3) how far the tool moved since the previous frame this
                estimator saw, mm (`Frame.moved_mm` does not include test moves; zero
                after the first test moves and in runs that made none).
            goal_shift_px: (B, J, 2) how far every goal image moved, px: the goal is the
                target plus Δc projected through the test moves' R̂, so a new R̂ moves it
                although the target did not (zero after the first test moves).
        """
        self.H, self.D = H, D

    def test_poses(  # noqa: B027 (a hook most estimators do not need)
        self, offsets_mm: FloatArray, tool_px: FloatArray, valid: NDArray[np.bool_]
    ) -> None:
        """The tool's images at every pose of the test moves just made (called right after
        `new_test_moves`; the default ignores them).

        Args:
            offsets_mm: (L, B, 3) each pose relative to where the next frame is taken
                (where the test moves ended), robot base frame, mm, from the robot's reports.
            tool_px: (L, B, J, 2) the tool's image at each pose, px (the frames averaged
                there).
            valid: (L, B, J) bool, where the tool was seen in a run that made the moves.
        """

    @abstractmethod
    def update(self, frame: Frame) -> Estimate:
        """Fold in one frame and return the current estimate."""
