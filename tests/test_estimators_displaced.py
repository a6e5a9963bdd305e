"""New test moves move the tool outside `Frame.moved_mm`: known-motion estimators hear of it."""

import numpy as np
import pytest

from eyefuse.core.estimators import Frame, KalmanFilter, KnownMotionKalman


def _frame(z, weights, moved):
    B, J = weights.shape
    px = np.zeros((B, J, 2))
    return Frame(z=z, tool_px=px + z.reshape(B, J, 2), goal_px=px, weights=weights, moved_mm=moved)


@pytest.mark.parametrize("estimator", [KnownMotionKalman])
def test_displacement_moves_the_error_estimate_by_exactly_that(rng, estimator):
    # (KnownMotionRLS returns NaN for a frame that determines nothing, so the blind-frame
    # probe below does not apply to it; it forwards the displacement to its prediction)
    B, J = 4, 2
    D = np.eye(3) * 50
    H = np.tile(np.array([[0.7, 0, 0], [0, 0, 0.7], [0, 0.7, 0], [0, 0, 0.7]]) * 50, (B, 1, 1))
    est = estimator()
    est.reset(B)
    est.set_jacobian(H, D)
    for _ in range(5):
        before = est.update(
            _frame(rng.normal(size=(B, 2 * J)) * 30, np.ones((B, J)), np.zeros((B, 3)))
        ).error_mm
    delta = np.array([[-50.0, 0, 0], [0, 50, 0], [0, 0, 0], [50, -50, 50]])  # one flipped
    est.displaced(delta)
    est.set_jacobian(H, D)
    blind = np.zeros((B, J))  # a frame that says nothing: the estimate only moves along
    after = est.update(_frame(np.zeros((B, 2 * J)), blind, np.zeros((B, 3)))).error_mm
    np.testing.assert_allclose(after - before, delta, atol=1e-6)


def test_estimators_without_motion_model_ignore_it(rng):
    kf = KalmanFilter()
    kf.reset(2)
    kf.set_jacobian(rng.normal(size=(2, 4, 3)), np.eye(3))
    kf.displaced(np.ones((2, 3)))  # the default: nothing to do, nothing raised
