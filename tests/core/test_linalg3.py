"""Closed-form 3x3 algebra against numpy's LAPACK routines."""

import numpy as np

from eyefuse.core.linalg3 import det3, eigvalsh3, inv3


def test_inverse_and_determinant_match_numpy(rng):
    A = rng.normal(size=(500, 3, 3)) * rng.uniform(0.01, 100, size=(500, 1, 1))
    np.testing.assert_allclose(det3(A), np.linalg.det(A), rtol=1e-9)
    np.testing.assert_allclose(inv3(A) @ A, np.tile(np.eye(3), (500, 1, 1)), atol=1e-7)


def test_eigenvalues_match_numpy_including_degenerate_cases(rng):
    M = rng.normal(size=(500, 4, 3)) * 30
    A = np.swapaxes(M, 1, 2) @ M
    A[0] = np.diag([5.0, 5.0, 5.0])  # triple eigenvalue
    A[1] = np.zeros((3, 3))
    v = np.array([1.0, 2.0, 2.0])
    A[2] = np.outer(v, v)  # rank one
    np.testing.assert_allclose(eigvalsh3(A), np.linalg.eigvalsh(A), atol=1e-6 * A.max())
