"""The per-camera parallel-projection (affine) model estimated from the test moves.

Eq. (4): an image displacement is f^j = R^j d. The three test moves D = [d_1 d_2 d_3]
(columns, mm) and their images F^j = [f_1^j f_2^j f_3^j] (px) give R̂^j = F^j D⁻¹, six
parameters per camera, which is how a relative goal offset Δc is carried into every image.
Stacked like H, R̂ = H D⁻¹ (B, 2J, 3) is also every estimator's starting image Jacobian;
this module is its one home.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["affine_from_test_moves", "jacobian_from_test_moves", "project_displacement"]

FloatArray = NDArray[np.float64]


def jacobian_from_test_moves(H: FloatArray, test_moves: FloatArray) -> FloatArray:
    """R̂ = H D⁻¹ stacked like H: the image Jacobian the test moves measure.

    Args:
        H: (B, 2J, 3) test-move images stacked as in the fusion equation, px.
        test_moves: (3, 3) D, test move i in column i, mm.

    Returns:
        (B, 2J, 3) px/mm.
    """
    return np.asarray(H @ np.linalg.inv(test_moves), dtype=float)


def affine_from_test_moves(H: FloatArray, test_moves: FloatArray) -> FloatArray:
    """R̂^j = F^j D⁻¹ for every camera.

    Args:
        H: (B, 2J, 3) test-move images stacked as in the fusion equation, px.
        test_moves: (3, 3) D, test move i in column i, mm.

    Returns:
        (B, J, 2, 3) affine parts, px/mm.
    """
    return jacobian_from_test_moves(H, test_moves).reshape(H.shape[0], -1, 2, 3)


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
