"""Track-point contrasts: what the orientation stage sees of a mark, free of its position.

A mark's K points in one camera, p_k = π(x + R r_k), change with the mark's position x
and orientation R. The K − 1 Helmert contrasts c_i = Σ_k C_ik p_k (rows of C orthonormal
and orthogonal to (1, ..., 1)) do not change when the mark translates under a parallel
projection (eq. 2: π(x + v) = π(x) + A v, and Σ_k C_ik = 0), so they carry the orientation
alone; under a pinhole they change only to second order with a translation small
against the camera distance. Because C is orthonormal, independent N(0, σ²) noise on the
points stays independent N(0, σ²) noise on the contrasts: a fusion over contrasts with
unit weights is the weighted least squares of the points themselves (differences to
point 0 would be correlated, σ²(I + 11ᵀ), and unit weights would lose efficiency).

Validity: contrast i of a camera is valid only when every point it combines (coefficient
≠ 0) is valid there; a hidden point makes those contrasts weigh zero (never an error).
Contrast i (i = 1..K−1) combines points 0..i, so a hidden last point costs one
contrast, a hidden tool point (point 0) all of them.
"""

from __future__ import annotations

from functools import cache

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError

__all__ = ["contrast_points", "contrasts", "helmert"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@cache
def helmert(n_points: int) -> FloatArray:
    """(K − 1, K) the Helmert contrasts: row i − 1 is (1, ..., 1, −i, 0, ...)/√(i(i+1))."""
    if not (isinstance(n_points, int) and n_points >= 2):
        raise ConfigError("marks.n_points", n_points, "an integer >= 2 (orientation needs >= 3)")
    C = np.zeros((n_points - 1, n_points))
    for i in range(1, n_points):
        C[i - 1, :i] = 1.0
        C[i - 1, i] = -float(i)
        C[i - 1] /= np.sqrt(i * (i + 1.0))
    C.setflags(write=False)
    return C


def contrast_points(n_points: int) -> BoolArray:
    """(K − 1, K) which points each contrast combines."""
    return np.asarray(helmert(n_points) != 0)


def contrasts(points_px: FloatArray, valid: BoolArray) -> tuple[FloatArray, BoolArray]:
    """Contrasts of K points per camera.

    Args:
        points_px: (B, J, K, 2) images of the K points of a mark, px (NaN where unseen).
        valid: (B, J, K) points seen.

    Returns:
        (B, J, K − 1, 2) contrasts, px (0 where invalid), and (B, J, K − 1) validity.
    """
    K = points_px.shape[2]
    C, uses = helmert(K), contrast_points(K)
    clean = np.where(valid[..., None], points_px, 0.0)
    out = np.einsum("ik,bjkc->bjic", C, clean)
    ok = np.all(valid[:, :, None, :] | ~uses[None, None], axis=-1)
    return np.where(ok[..., None], out, 0.0), ok
