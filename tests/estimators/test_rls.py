"""The online Jacobian refinement (km-rls) against closed-form regression."""

import numpy as np
import pytest

from _linear_cases import D, linear_case, start
from eyefuse.core.estimators.jacobian_prior import TEST_MOVE_NOISE, jacobian_prior
from eyefuse.core.estimators.rls import KnownMotionRLS, RLSSettings
from eyefuse.errors import ConfigError


def run(estimator, case, n=None):
    start(estimator, case.H, D)
    return [estimator.update(f) for f in case.frames[:n]]


def test_jacobian_prior_matches_definition(rng):
    H = rng.normal(size=(2, 4, 3))
    Dm = np.diag([50.0, 40.0, 30.0]) + 5.0
    R, C_r = jacobian_prior(H, Dm)
    np.testing.assert_allclose(R @ Dm, H, atol=1e-12)
    # Monte Carlo of r̂ = D⁻ᵀ h with h noise of covariance T
    noise = rng.multivariate_normal(np.zeros(3), TEST_MOVE_NOISE, 200_000)
    r_hat = noise @ np.linalg.inv(Dm)
    np.testing.assert_allclose(np.cov(r_hat.T), C_r, atol=3e-2 * np.abs(C_r).max())


def test_row_filters_equal_batch_regression(rng):
    """With κ = 0 each row's (f, r) is the regression of the tool image on the known
    position, with the test moves' R̂ as a Gaussian prior (closed form)."""
    case = linear_case(rng, noise=1.5, test_noise=3.0, K=10)
    est = KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0))
    run(est, case)
    R0, C_r = jacobian_prior(case.H, D)
    prior_info = np.linalg.inv(C_r)
    c = case.c
    n = len(case.frames) - 1
    B, M = case.b.shape
    for i in range(B):
        for row in range(M):
            # unknowns θ = (f_n, r): y_k = f_n + rᵀ(c_k − c_n); prior r ~ N(r̂₀, C_r);
            # prior f_0 = f_n − rᵀ(c_n − c_0) ~ N(0, 1e8)
            X = np.array([np.r_[1.0, c[k, i] - c[n, i]] for k in range(n + 1)])
            y = np.array([f.tool_px[i].ravel()[row] for f in case.frames])
            A = X.T @ X
            A[1:, 1:] += prior_info
            g = X.T @ y
            g[1:] += prior_info @ R0[i, row]
            a0 = np.r_[1.0, c[0, i] - c[n, i]]
            A += np.outer(a0, a0) / 1e8
            theta = np.linalg.solve(A, g)
            np.testing.assert_allclose(est.x[i, row], theta, rtol=1e-6, atol=1e-6)
            np.testing.assert_allclose(est.P[i, row], np.linalg.inv(A), rtol=1e-5, atol=1e-9)


def test_noise_free_is_exact(rng):
    case = linear_case(rng, noise=0.0)
    est = run(KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0)), case)[-1]
    np.testing.assert_allclose(est.error_mm, case.e + case.c[-1], atol=1e-6)


def test_moves_refine_a_noisy_jacobian(rng):
    """Every correction move is a measurement of R: the test moves' noisy R̂ improves."""
    case = linear_case(rng, B=20, noise=1.0, test_noise=1.4, K=40)
    est = KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0))
    run(est, case)
    before = np.linalg.norm(case.H @ np.linalg.inv(D) - case.R)
    after = np.linalg.norm(est.jacobian_px_per_mm - case.R)
    assert after < 0.5 * before  # without refinement: after == before


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="irls"):
        RLSSettings(irls_iterations=0)


def test_reported_covariance_is_consistent_in_the_loop():
    """NEES: E[(p̂ − p)ᵀ C⁻¹ (p̂ − p)] ≈ 3 when C is honest (the stopping rule relies on it)."""
    from eyefuse.core.termination import Termination
    from eyefuse.servo import ServoConfig, servo
    from eyefuse.sim import SimWorld, paper_cameras, sample_scenario

    rng = np.random.default_rng(8)
    scenario = sample_scenario(400, rng)
    world = SimWorld(paper_cameras(2), scenario, 2.2, rng)
    est = KnownMotionRLS()
    covariances = []
    update = est.update

    def recording(frame):
        estimate = update(frame)
        covariances.append(estimate.covariance_mm2)
        return estimate

    est.update = recording  # type: ignore[method-assign]
    config = ServoConfig(gain=0.45, termination=Termination((), 30), health=None)
    result = servo(world, est, config)
    error = result.log.error_mm - (result.log.position_mm - scenario.target)
    for k in (9, 29):
        nees = np.einsum("bi,bik,bk->b", error[k], np.linalg.inv(covariances[k]), error[k])
        assert 2.4 < nees.mean() < 4.0, (k, nees.mean())


def test_recovers_after_frames_that_determine_nothing(rng):
    """With one camera gone p is undetermined (NaN, the servo holds); it comes back."""
    case = linear_case(rng, noise=0.0, K=14)
    est = KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0))
    start(est, case.H, D)
    for k, frame in enumerate(case.frames):
        if 4 <= k < 8:
            weights = frame.weights.copy()
            weights[:, 1] = 0.0
            tool = frame.tool_px.copy()
            tool[:, 1] = np.nan
            frame = type(frame)(frame.z, tool, frame.goal_px, weights, frame.moved_mm)
        estimate = est.update(frame)
    np.testing.assert_allclose(estimate.error_mm, case.e + case.c[-1], atol=1e-6)


def _with_camera_change(case, camera, start, shift_px, once=False):
    """The frames with camera `camera`'s images shifted by `shift_px` from frame `start`
    (only in frame `start` with `once`: a wrong match of the goal)."""
    from eyefuse.core.estimators import Frame

    frames = []
    for k, f in enumerate(case.frames):
        if k >= start and (not once or k == start):
            tool, goal = f.tool_px.copy(), f.goal_px.copy()
            goal[:, camera] += shift_px
            if not once:
                tool[:, camera] += shift_px
            f = Frame(
                tool.reshape(len(tool), -1) - goal.reshape(len(goal), -1),
                tool,
                goal,
                f.weights,
                f.moved_mm,
            )
        frames.append(f)
    return frames


def _mean_error(case, chi2):
    est = KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0, jump_chi2=chi2))
    p = run(est, case)[-1].error_mm
    return np.linalg.norm(p - (case.e + case.c[-1]), axis=1).mean()


def test_a_moved_camera_restarts_its_rows(rng):
    """Tool and goal images of one camera jump together and stay (the camera was
    bumped): its rows restart; without the test p̂ stays biased."""
    case = linear_case(rng, B=40, J=3, noise=0.5, K=30)
    case.frames = _with_camera_change(case, 1, 12, np.array([60.0, -40.0]))
    assert _mean_error(case, 30.0) < 0.3 * _mean_error(case, np.inf)


def test_a_single_wrong_goal_image_is_left_out(rng):
    case = linear_case(rng, B=40, J=3, noise=0.5, K=30)
    clean = _mean_error(case, 30.0)
    case.frames = _with_camera_change(case, 1, 12, np.array([60.0, -40.0]), once=True)
    assert _mean_error(case, 30.0) < 1.05 * clean
    assert _mean_error(case, np.inf) > 2.0 * clean


def test_refit_jacobian_takes_the_plane_through_more_poses(rng):
    """Exact affine images at the ten poses of a tour: R̂ is the true Jacobian and its
    covariance is (Σ (X − X̄)(X − X̄)ᵀ)⁻¹ (plus the prior's drift); four poses or poses in
    a plane leave R̂ as it was."""
    B, J = 3, 2
    est = KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0))
    est.reset(B, J)
    R = rng.normal(size=(B, J, 2, 3))
    corners = 50.0 * np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [1, 1, 1], [0, 1, 1], [0, 1, 0], [0, 0, 0],
         [0, 0, 1], [1, 0, 1], [1, 1, 1]], dtype=float,
    )  # fmt: skip
    X = np.broadcast_to(corners[:, None, :], (len(corners), B, 3)) - 20.0
    px = 300.0 + np.einsum("bjui,lbi->lbju", R, X)
    valid = np.ones((len(corners), B, J), dtype=bool)
    before = est.x.copy()
    est.refit_jacobian(X[:4], px[:4], valid[:4])  # the test moves' four: not more
    np.testing.assert_array_equal(est.x, before)
    flat = X.copy()
    flat[..., 2] = 0.0
    est.refit_jacobian(flat, px, valid)  # coplanar: does not determine R
    np.testing.assert_array_equal(est.x, before)
    valid[:, 0, 1] = False  # run 0 camera 1 saw nothing: its rows stay
    est.refit_jacobian(X, px, valid)
    np.testing.assert_allclose(est.x[1:, :, 1:], R[1:].reshape(B - 1, 2 * J, 3), atol=1e-9)
    np.testing.assert_allclose(est.x[0, :2, 1:], R[0, 0], atol=1e-9)
    np.testing.assert_array_equal(est.x[0, 2:, 1:], before[0, 2:, 1:])
    Xc = corners - corners.mean(axis=0)
    np.testing.assert_allclose(est.P[1, 0, 1:, 1:], np.linalg.inv(Xc.T @ Xc), rtol=1e-9)
