"""`EstimatorWrapper`: an estimator that hands every call on to an inner one.

Subclass it to observe or adjust one hook (a recorder, a test probe) and inherit the
forwarding of all the others, the way Gymnasium's `Wrapper` wraps an environment: a
wrapper cannot forget a hook the servo calls.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .base import Estimate, Estimator, FloatArray, Frame

__all__ = ["EstimatorWrapper"]


class EstimatorWrapper(Estimator):
    """Forwards `reset`, `new_test_moves`, `test_poses` and `update` to `inner`.

    Args:
        inner: the estimator doing the work.
    """

    def __init__(self, inner: Estimator) -> None:
        self.inner = inner

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        self.inner.reset(n_runs, n_cameras)

    def new_test_moves(
        self, H: FloatArray, D: FloatArray, moved_mm: FloatArray, goal_shift_px: FloatArray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self.inner.new_test_moves(H, D, moved_mm, goal_shift_px)

    def test_poses(
        self, offsets_mm: FloatArray, tool_px: FloatArray, valid: NDArray[np.bool_]
    ) -> None:
        self.inner.test_poses(offsets_mm, tool_px, valid)

    def update(self, frame: Frame) -> Estimate:
        return self.inner.update(frame)
