"""The paper's Kalman filter: against an independent covariance-form filter, and R -> 0."""

import numpy as np
import pytest

from _linear_cases import start
from eyefuse.core.estimators import Frame, KalmanFilter, KalmanSettings, LeastSquares
from eyefuse.errors import ConfigError


def _frame(z, weights):
    B, J = weights.shape
    blank = np.zeros((B, J, 2))
    return Frame(z=z, tool_px=blank, goal_px=blank, weights=weights, moved_mm=np.zeros((B, 3)))


def _textbook_kf(H, zs, p0, q, r, xi0):
    """Covariance-form KF (gain K = P Hᵀ (H P Hᵀ + R)⁻¹), one run, all rows used."""
    xi, P = np.array(xi0, float), np.eye(3) * p0
    out = []
    for z in zs:
        P = P + np.eye(3) * q
        S = H @ P @ H.T + np.eye(len(z)) * r
        K = P @ H.T @ np.linalg.inv(S)
        xi = xi + K @ (z - H @ xi)
        P = (np.eye(3) - K @ H) @ P
        out.append(xi.copy())
    return np.array(out)


def test_information_form_equals_textbook_filter(rng):
    H = rng.normal(size=(1, 4, 3)) * 30
    D = np.eye(3) * 50
    zs = rng.normal(size=(12, 4)) * 20
    kf = KalmanFilter()
    start(kf, H, D)
    ours = np.array([kf.update(_frame(z[None], np.ones((1, 2)))).xi[0] for z in zs])
    s = KalmanSettings()
    expected = _textbook_kf(H[0], zs, s.p0, s.q, s.r, s.xi0)
    np.testing.assert_allclose(ours, expected, rtol=1e-9, atol=1e-12)


def test_r_to_zero_is_least_squares(rng):
    """The paper: for R -> 0 the Kalman filter degenerates to a least-squares solution."""
    H = rng.normal(size=(50, 6, 3)) * 30
    D = np.eye(3) * 50
    kf = KalmanFilter(KalmanSettings(r=1e-10))
    ls = LeastSquares()
    for est in (kf, ls):
        start(est, H, D)
    for _ in range(5):
        frame = _frame(rng.normal(size=(50, 6)) * 20, np.ones((50, 3)))
        np.testing.assert_allclose(kf.update(frame).xi, ls.update(frame).xi, rtol=1e-6, atol=1e-8)


def test_large_r_trusts_the_prior(rng):
    H = rng.normal(size=(3, 4, 3)) * 30
    kf = KalmanFilter(KalmanSettings(r=1e12))
    start(kf, H, np.eye(3) * 50)
    xi = kf.update(_frame(rng.normal(size=(3, 4)) * 100, np.ones((3, 2)))).xi
    np.testing.assert_allclose(xi, 1.0, atol=1e-6)


def test_zero_weight_camera_is_ignored(rng):
    H = rng.normal(size=(2, 6, 3)) * 30
    z = rng.normal(size=(2, 6)) * 20
    w = np.array([[1.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    z2 = z.copy()
    z2[:, 2:4] = 1e8
    results = []
    for zz in (z, z2):
        kf = KalmanFilter()
        start(kf, H, np.eye(3) * 50)
        results.append(kf.update(_frame(zz, w)).xi)
    np.testing.assert_allclose(results[0], results[1], rtol=1e-12)


def test_error_is_linear_combination_of_test_moves(rng):
    """Eq. (5): d_e = Σ ξ_i d_i."""
    D = rng.normal(size=(3, 3)) * 50
    ls = LeastSquares()
    start(ls, rng.normal(size=(4, 4, 3)), D)
    est = ls.update(_frame(rng.normal(size=(4, 4)), np.ones((4, 2))))
    np.testing.assert_allclose(est.error_mm, est.xi @ D.T)
    np.testing.assert_allclose(est.error_mm[0], sum(est.xi[0, i] * D[:, i] for i in range(3)))


@pytest.mark.parametrize(("key", "value"), [("p0", 0.0), ("q", -1.0), ("r", float("nan"))])
def test_invalid_settings_are_refused(key, value):
    with pytest.raises(ConfigError, match=f"kalman.{key}"):
        KalmanSettings(**{key: value})
