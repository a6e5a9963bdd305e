"""New test moves move the tool outside `Frame.moved_mm`: known-motion estimators hear of it."""

import numpy as np
import pytest

from _linear_cases import start
from eyefuse.core.estimators import Frame, KalmanFilter, KnownMotionKalman, KnownMotionRLS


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
    start(est, H, D)
    for _ in range(5):
        before = est.update(
            _frame(rng.normal(size=(B, 2 * J)) * 30, np.ones((B, J)), np.zeros((B, 3)))
        ).error_mm
    delta = np.array([[-50.0, 0, 0], [0, 50, 0], [0, 0, 0], [50, -50, 50]])  # one flipped
    est.new_test_moves(H, D, delta, np.zeros((B, J, 2)))
    blind = np.zeros((B, J))  # a frame that says nothing: the estimate only moves along
    after = est.update(_frame(np.zeros((B, 2 * J)), blind, np.zeros((B, 3)))).error_mm
    np.testing.assert_allclose(after - before, delta, atol=1e-6)


def test_estimators_without_motion_model_only_take_the_new_jacobian(rng):
    kf = KalmanFilter()
    start(kf, rng.normal(size=(2, 4, 3)), np.eye(3))
    H = rng.normal(size=(2, 4, 3))
    kf.new_test_moves(H, np.eye(3), np.ones((2, 3)), np.ones((2, 2, 2)))
    assert kf.H is H


def test_new_test_moves_rebase_the_goal_mean_instead_of_looking_like_bumped_cameras():
    """New test moves change R̂ and with it every goal image f_g + R̂ Δc at once; told so,
    km-rls moves its goal mean instead of screening every camera out as bumped."""
    rng = np.random.default_rng(0)
    J, dc = 3, np.array([0.0, 0.0, -50.0])
    D = 35.0 * np.eye(3)
    R_old = rng.normal(0, 1, (1, 2 * J, 3))
    R_new = R_old + rng.normal(0, 0.05, R_old.shape)  # the refined test moves
    target = rng.normal(300, 50, (1, J, 2))
    est = KnownMotionRLS()
    start(est, R_old @ D, D)
    p = np.array([[20.0, -10.0, 5.0]])

    def frame(R, moved):
        goal = target + (R @ dc).reshape(1, J, 2)
        tool = goal + (R @ p[0]).reshape(1, J, 2) + rng.normal(0, 0.02, (1, J, 2))
        return Frame((tool - goal).reshape(1, -1), tool, goal, np.ones((1, J)), moved)

    for _ in range(8):
        est.update(frame(R_old, np.zeros((1, 3))))
    old_mean = est.target.mean_px.copy()
    shift = ((R_new - R_old) @ dc).reshape(1, J, 2)
    est.new_test_moves(R_new @ D, D, np.zeros((1, 3)), shift)  # what the servo says
    np.testing.assert_allclose(est.target.mean_px, old_mean + shift, atol=1e-9)
    estimate = est.update(frame(R_new, np.zeros((1, 3))))
    assert np.all(np.isfinite(estimate.error_mm))  # no camera screened out as bumped


def test_relative_goal_with_new_test_moves_keeps_every_camera_in_km_rls():
    """End to end: new test moves near a relative goal re-project Δc; km-rls goes on."""
    from eyefuse.core.status import Status
    from eyefuse.core.termination import Termination
    from eyefuse.servo import ServoConfig, servo
    from eyefuse.sim import SimWorld, paper_cameras, sample_scenario

    rng = np.random.default_rng(5)
    world = SimWorld(paper_cameras(3, distance_mm=1500), sample_scenario(60, rng), 0.5, rng)
    offset = (0.0, 0.0, 50.0)
    config = ServoConfig(
        gain=0.5, goal_offset_mm=offset, retest_after=8, termination=Termination(max_iterations=40)
    )
    result = servo(world, KnownMotionRLS(), config)
    assert not np.any(result.status == Status.ABORTED)
    end = np.linalg.norm(world.tool - world.target - np.array(offset), axis=1)
    assert np.median(end) < 3.0
