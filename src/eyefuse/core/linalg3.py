"""Closed-form batched 3x3 linear algebra.

numpy's batched `inv` and `eigvalsh` pay a LAPACK call per matrix; for (B, 3, 3) stacks
with B = 1000 the closed forms below are 10-20x faster, and the servo loop calls them
every iteration.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["det3", "eigvalsh3", "inv3"]

FloatArray = NDArray[np.float64]


# cofactor C[r, c] = a[i] a[j] - a[k] a[l] (indices into the flattened 3x3 matrix), in
# the order C00, C01, ..., C22; rows i, j, k, l
_COFACTOR_TERMS = np.array(
    [
        [4, 5, 3, 2, 0, 1, 1, 2, 0],
        [8, 6, 7, 7, 8, 6, 5, 3, 4],
        [5, 3, 4, 1, 2, 0, 2, 0, 1],
        [7, 8, 6, 8, 6, 7, 4, 5, 3],
    ]
)


def _cofactors(A: FloatArray) -> FloatArray:
    """(B, 3, 3) cofactor matrix C, with A @ C.T = det(A) I (all nine at once).

    C has A's memory layout: the einsum and matmul that use it (and the inverse made
    from it) round as they always did only with the same strides.
    """
    t = A.reshape(-1, 9)[:, _COFACTOR_TERMS]
    C = np.empty_like(A)
    C[...] = (t[:, 0] * t[:, 1] - t[:, 2] * t[:, 3]).reshape(-1, 3, 3)
    return C


def det3(A: FloatArray) -> FloatArray:
    """(B,) determinants of (B, 3, 3) matrices."""
    C = _cofactors(A)
    return np.einsum("bi,bi->b", A[:, 0], C[:, 0])


def inv3(A: FloatArray) -> FloatArray:
    """(B, 3, 3) inverses by the adjugate; singular matrices give inf/NaN entries."""
    C = _cofactors(A)
    det = np.einsum("bi,bi->b", A[:, 0], C[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.swapaxes(C, 1, 2) / det[:, None, None]


def eigvalsh3(A: FloatArray) -> FloatArray:
    """(B, 3) ascending eigenvalues of symmetric (B, 3, 3) matrices (trigonometric method)."""
    q = np.trace(A, axis1=1, axis2=2) / 3.0
    p1 = A[:, 0, 1] ** 2 + A[:, 0, 2] ** 2 + A[:, 1, 2] ** 2
    d = A - q[:, None, None] * np.eye(3)
    p2 = d[:, 0, 0] ** 2 + d[:, 1, 1] ** 2 + d[:, 2, 2] ** 2 + 2.0 * p1
    p = np.sqrt(p2 / 6.0)
    safe = np.where(p > 0, p, 1.0)
    r = np.clip(det3(d / safe[:, None, None]) / 2.0, -1.0, 1.0)
    phi = np.arccos(r) / 3.0
    big = q + 2.0 * p * np.cos(phi)
    small = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    mid = 3.0 * q - big - small
    return np.stack([small, mid, big], axis=1)
