"""The fusion equation: least squares against independent solutions, weights, conditioning."""

import numpy as np
import pytest

from eyefuse.core.affine import affine_from_test_moves, project_displacement
from eyefuse.core.fusion import conditioning, image_error, stack_H, weighted_least_squares


def test_least_squares_equals_normal_equations_and_lstsq(rng):
    H = rng.normal(size=(20, 6, 3)) * 30
    z = rng.normal(size=(20, 6)) * 10
    xi = weighted_least_squares(H, z, np.ones((20, 3)))
    for b in range(20):
        normal = np.linalg.inv(H[b].T @ H[b]) @ H[b].T @ z[b]  # eq. (9) literally
        np.testing.assert_allclose(xi[b], normal, rtol=1e-10)
        np.testing.assert_allclose(xi[b], np.linalg.lstsq(H[b], z[b], rcond=None)[0], rtol=1e-10)


def test_zero_weight_removes_a_camera_exactly(rng):
    H = rng.normal(size=(5, 6, 3))
    z = rng.normal(size=(5, 6))
    w = np.ones((5, 3))
    w[:, 1] = 0.0
    z_garbage = z.copy()
    z_garbage[:, 2:4] = 1e9  # what camera 1 says must not matter
    xi = weighted_least_squares(H, z_garbage, w)
    keep = [0, 1, 4, 5]
    for b in range(5):
        expected = np.linalg.lstsq(H[b, keep], z[b, keep], rcond=None)[0]
        np.testing.assert_allclose(xi[b], expected, rtol=1e-9)


def test_weights_scale_rows_like_inverse_variances(rng):
    H = rng.normal(size=(1, 4, 3))
    z = rng.normal(size=(1, 4))
    w = np.array([[4.0, 0.25]])
    W = np.diag([4.0, 4.0, 0.25, 0.25])
    expected = np.linalg.solve(H[0].T @ W @ H[0], H[0].T @ W @ z[0])
    np.testing.assert_allclose(weighted_least_squares(H, z, w)[0], expected, rtol=1e-10)


def test_exact_solution_is_recovered(rng):
    H = rng.normal(size=(8, 4, 3))
    xi = rng.normal(size=(8, 3))
    z = np.einsum("bri,bi->br", H, xi)
    np.testing.assert_allclose(weighted_least_squares(H, z, np.ones((8, 2))), xi, atol=1e-10)


def test_singular_runs_give_nan_not_an_exception():
    H = np.zeros((2, 4, 3))
    H[1] = np.eye(4, 3)
    H[1, 3, 2] = 1.0
    xi = weighted_least_squares(H, np.ones((2, 4)), np.ones((2, 2)))
    assert np.all(np.isnan(xi[0]))
    assert np.all(np.isfinite(xi[1]))


def test_conditioning_detects_rank_two_and_single_camera():
    F = np.zeros((3, 2, 2, 3))
    F[:, 0] = [[1, 0, 0], [0, 0, 1]]  # camera 0 sees x and z
    F[0, 1] = [[0, 1, 0], [0, 0, 1]]  # run 0: camera 1 sees y and z -> full rank
    F[1, 1] = [[1, 0, 0], [0, 0, 1]]  # run 1: camera 1 parallel to camera 0 -> rank 2
    F[2, 1] = [[0, 1, 0], [0, 0, 1]]
    H = stack_H(F)
    w = np.ones((3, 2))
    w[2, 1] = 0.0  # run 2: only one camera in use
    c = conditioning(H, w)
    assert c[0] > 0.5
    assert c[1] < 1e-6
    assert c[2] < 1e-6


def test_image_error_is_zero_and_finite_where_invalid():
    tool = np.full((1, 2, 2), np.nan)
    tool[0, 0] = [10.0, 20.0]
    goal = np.zeros((1, 2, 2))
    z = image_error(tool, goal, np.array([[True, False]]))
    np.testing.assert_array_equal(z, [[10.0, 20.0, 0.0, 0.0]])


def test_affine_model_reproduces_its_own_test_moves(rng):
    R = rng.normal(size=(4, 3, 2, 3))
    D = np.diag([50.0, 40.0, 30.0]) + rng.normal(size=(3, 3))
    F = np.einsum("bjuk,ki->bjui", R, D)  # f_i^j = R^j d_i
    affine = affine_from_test_moves(stack_H(F), D)
    np.testing.assert_allclose(affine, R, atol=1e-10)
    np.testing.assert_allclose(project_displacement(affine, D[:, 0]), F[..., 0], atol=1e-9)


@pytest.mark.parametrize("j", [2, 3, 6])
def test_stack_order_is_camera_by_camera(j):
    F = np.arange(j * 6, dtype=float).reshape(1, j, 2, 3)
    H = stack_H(F)
    for cam in range(j):
        np.testing.assert_array_equal(H[0, 2 * cam : 2 * cam + 2], F[0, cam])


def test_rank_watch_equals_determinacy_as_cameras_come_and_go(rng):
    from eyefuse.core.rank import RankWatch, determinacy

    H = rng.normal(size=(50, 6, 3))
    watch = RankWatch(H)
    for step in range(10):
        if step == 5:
            H[:] = rng.normal(size=(50, 6, 3))  # new test moves, in place: told explicitly
            watch.new_jacobian(H)
        w = (rng.random((50, 3)) < 0.7).astype(float) * rng.uniform(0.5, 1, (50, 3))
        np.testing.assert_allclose(watch(w), determinacy(H, w), rtol=1e-12)
