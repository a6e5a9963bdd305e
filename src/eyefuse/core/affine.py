"""The per-camera parallel-projection (affine) model estimated from the test moves.

Eq. (4): an image displacement is f^j = R^j d. The three test moves D = [d_1 d_2 d_3]
(columns, mm) and their images F^j = [f_1^j f_2^j f_3^j] (px) give R̂^j = F^j D⁻¹, six
parameters per camera, which is how a relative goal offset Δc is carried into every image.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["affine_from_test_moves", "project_displacement"]

FloatArray = NDArray[np.float64]


def affine_from_test_moves(H: FloatArray, test_moves: FloatArray) -> FloatArray:
    """R̂^j = F^j D⁻¹ for every camera.

    Args:
        H: (B, 2J, 3) test-move images stacked as in the fusion equation, px.
        test_moves: (3, 3) D, test move i in column i, mm.

    Returns:
        (B, J, 2, 3) affine parts, px/mm.
    """
    B = H.shape[0]
    R = H @ np.linalg.inv(test_moves)
    return R.reshape(B, -1, 2, 3)


def project_displacement(affine: FloatArray, displacement_mm: FloatArray) -> FloatArray:
    """Image of a Cartesian displacement in every camera, f^j = R̂^j d.

    Args:
        affine: (B, J, 2, 3) px/mm.
        displacement_mm: (3,) or (B, 3) mm.

    Returns:
        (B, J, 2) px.
    """
    d = np.broadcast_to(displacement_mm, (affine.shape[0], 3))
    return np.einsum("bjuk,bk->bju", affine, d)
