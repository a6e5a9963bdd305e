"""The known-motion Kalman filter against closed-form least squares, and in closed loop."""

import numpy as np
import pytest

from _linear_cases import D, linear_case, start
from eyefuse.core.estimators.known_motion import KnownMotionKalman, KnownMotionSettings
from eyefuse.errors import ConfigError

PLAIN = dict(
    curvature_px_per_mm2=0.0, motion_noise=0.0, errors_in_variables=False, prior_std_mm=1e6
)


def run(estimator, case):
    start(estimator, case.H, D)
    return [estimator.update(f) for f in case.frames]


def test_without_target_equals_batch_least_squares(rng):
    case = linear_case(rng, noise=2.0)
    estimates = run(KnownMotionKalman(KnownMotionSettings(filter_target=False, **PLAIN)), case)
    for n in (0, 3, len(case.frames) - 1):
        # p_n = ê + c_n with ê = argmin Σ_k ‖z_k − R (e + c_k)‖²
        A = np.concatenate([case.R] * (n + 1), axis=1)
        y = np.concatenate(
            [
                f.z - np.einsum("bri,bi->br", case.R, case.c[k])
                for k, f in enumerate(case.frames[: n + 1])
            ],
            axis=1,
        )
        e_hat = np.stack([np.linalg.lstsq(A[i], y[i], rcond=None)[0] for i in range(len(A))])
        np.testing.assert_allclose(estimates[n].error_mm, e_hat + case.c[n], atol=1e-5)


def test_with_target_equals_joint_least_squares(rng):
    case = linear_case(rng, noise=2.0, K=8)
    estimates = run(KnownMotionKalman(KnownMotionSettings(filter_target=True, **PLAIN)), case)
    B, M = case.b.shape
    for i in range(B):
        rows, rhs = [], []
        for k, f in enumerate(case.frames):
            # unknowns (e, b): tool = b + R (e + c_k), goal = b
            rows.append(np.hstack([case.R[i], np.eye(M)]))
            rhs.append(f.tool_px[i].ravel() - case.R[i] @ case.c[k, i])
            rows.append(np.hstack([np.zeros((M, 3)), np.eye(M)]))
            rhs.append(f.goal_px[i].ravel())
        sol = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        np.testing.assert_allclose(estimates[-1].error_mm[i], sol[:3] + case.c[-1, i], atol=1e-5)


def test_noise_free_is_exact(rng):
    case = linear_case(rng, noise=0.0)
    for target in (False, True):
        est = run(KnownMotionKalman(KnownMotionSettings(filter_target=target)), case)[-1]
        np.testing.assert_allclose(est.error_mm, case.e + case.c[-1], atol=1e-6)


def test_covariance_is_psd_and_shrinks(rng):
    case = linear_case(rng, noise=2.0)
    estimates = run(KnownMotionKalman(), case)
    traces = [np.trace(e.covariance_mm2, axis1=1, axis2=2) for e in estimates]
    assert np.all(np.linalg.eigvalsh(estimates[-1].covariance_mm2) > 0)
    assert np.all(traces[-1] < traces[1])


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match="motion_noise"):
        KnownMotionSettings(motion_noise=-1.0)
    with pytest.raises(ConfigError, match="curvature"):
        KnownMotionSettings(curvature_px_per_mm2=float("nan"))
