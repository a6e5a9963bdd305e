"""The remaining silent wrong answers of issue 9, each through the real servo."""

import numpy as np
import pytest

import eyefuse
from eyefuse.sim import Scenario, pair_apart


def test_test_moves_of_a_nanometre_are_refused_saying_longer_moves_would_help():
    rng = np.random.default_rng(1)
    world = eyefuse.SimWorld(eyefuse.paper_cameras(3), eyefuse.sample_scenario(20, rng), 1.0, rng)
    tiny = ((1e-6, 0.0, 0.0), (0.0, 1e-6, 0.0), (0.0, 0.0, 1e-6))
    with pytest.raises(eyefuse.RankDeficientError, match="longer or repeated test moves"):
        eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig(test_moves_mm=tiny))


def test_a_goal_outside_the_box_is_not_reported_as_reached_at_the_wall():
    rng = np.random.default_rng(2)
    scenario = eyefuse.sample_scenario(30, rng, travel_mm=300.0)
    box = eyefuse.SafetyLimits(
        workspace_min_mm=tuple(np.minimum(scenario.start.min(0), 0.0) - 10.0),
        workspace_max_mm=tuple(scenario.start.max(0) + 10.0),
    )
    # every target 120 mm beyond the box's lower z wall
    target = scenario.target.copy()
    target[:, 2] = box.workspace_min_mm[2] - 120.0
    world = eyefuse.SimWorld(eyefuse.paper_cameras(3), Scenario(scenario.start, target), 1.0, rng)
    result = eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig(safety=box))
    assert not any(s.converged for s in result.statuses())
    assert np.all(result.trajectory_mm[..., 2] >= box.workspace_min_mm[2] - 1e-9)


def test_two_cameras_fifteen_degrees_apart_are_judged_by_their_noise_not_refused():
    rng = np.random.default_rng(3)
    world = eyefuse.SimWorld(pair_apart(15.0), eyefuse.sample_scenario(200, rng), np.sqrt(5), rng)
    result = eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig())
    undetermined = sum(s == eyefuse.Status.UNDETERMINED for s in result.statuses())
    assert undetermined < 0.05 * 200  # the fixed threshold refused about 30 %
    rng = np.random.default_rng(3)
    world = eyefuse.SimWorld(pair_apart(15.0), eyefuse.sample_scenario(200, rng), np.sqrt(5), rng)
    paper = eyefuse.ServoConfig(test_move_growth=0, require_evidence=False)
    result = eyefuse.servo(world, eyefuse.KalmanFilter(), paper)
    assert sum(s == eyefuse.Status.UNDETERMINED for s in result.statuses()) > 0.2 * 200
