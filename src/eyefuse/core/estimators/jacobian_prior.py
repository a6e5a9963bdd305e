"""What the three test moves say about the image Jacobian, with its uncertainty.

The test moves d_i (columns of D, mm) are made one after the other from P_0, so
H's column i is f(P_i) − f(P_{i−1}): each image row h (one coordinate of one camera)
measures h = Dᵀ r, where r (3,) px/mm is that row of the affine part R^j (eq. 4), with
noise n_i − n_{i−1} of covariance σ² T, T = tridiag(−1, 2, −1) (consecutive differences of
four frames share a frame). Hence

    r̂ = D⁻ᵀ h   (the rows of R̂ = H D⁻¹),     Cov(r̂) = σ² D⁻ᵀ T D⁻¹ =: σ² C_r.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..affine import jacobian_from_test_moves

__all__ = ["TEST_MOVE_NOISE", "jacobian_prior"]

FloatArray = NDArray[np.float64]

TEST_MOVE_NOISE = np.array([[2.0, -1.0, 0.0], [-1.0, 2.0, -1.0], [0.0, -1.0, 2.0]])
"""T: covariance of the three consecutive test-move image differences, in units of σ²."""


def jacobian_prior(H: FloatArray, test_moves: FloatArray) -> tuple[FloatArray, FloatArray]:
    """R̂ and the covariance of each of its rows from the test moves.

    Args:
        H: (B, 2J, 3) test-move images, px.
        test_moves: (3, 3) D, test move i in column i, mm.

    Returns:
        R̂ (B, 2J, 3) px/mm, and C_r (3, 3) (px/mm)² per px² of pixel noise (multiply by σ²).
    """
    D_inv = np.linalg.inv(test_moves)
    return jacobian_from_test_moves(H, test_moves), D_inv.T @ TEST_MOVE_NOISE @ D_inv
