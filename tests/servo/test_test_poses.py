"""The servo hands an estimator the tool's images at the test-move poses (`test_poses`)."""

from __future__ import annotations

import numpy as np
import pytest

from eyefuse.core.estimators import EstimatorWrapper
from eyefuse.core.termination import Termination
from eyefuse.methods import make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.world import WorldWrapper


class Poses(EstimatorWrapper):
    def __init__(self) -> None:
        super().__init__(make_estimator("km-rls"))
        self.got: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def test_poses(self, offsets_mm, tool_px, valid) -> None:
        self.got.append((offsets_mm.copy(), tool_px.copy(), valid.copy()))
        super().test_poses(offsets_mm, tool_px, valid)


class NoLowerCorners(WorldWrapper):
    """Run 0's robot says it cannot move down (below where the test moves ended)."""

    def can_move(self, delta_mm, active):
        return ~((np.arange(len(active)) == 0) & (delta_mm[:, 2] < 0)) | ~active


def run(tour: bool, world_type: type | None = None) -> tuple[Poses, SimWorld]:
    rng = np.random.default_rng(2)
    cams = paper_cameras(2)
    world = SimWorld(cams, sample_scenario(3, rng), 0.0, rng)
    if world_type is not None:
        world = world_type(world)
    est = Poses()
    cfg = ServoConfig(termination=Termination((), 3), health=None, calibration_moves=tour,
                      test_move_growth=0)  # fmt: skip
    servo(world, est, cfg)
    return est, world


def test_the_poses_of_the_test_moves_reach_the_estimator() -> None:
    est, _ = run(False)
    ((offsets, px, valid),) = est.got
    D = np.asarray(ServoConfig().test_moves_mm).T
    assert offsets.shape == (4, 3, 3) and px.shape == (4, 3, 2, 2) and valid.all()
    assert np.allclose(offsets[0], -D.sum(axis=1))  # relative to where the tests ended
    assert np.allclose(offsets[-1], 0.0)


def test_the_calibration_tour_adds_six_poses_and_comes_back() -> None:
    est, _ = run(True)
    ((offsets, _, valid),) = est.got
    assert offsets.shape[0] == 10 and valid.all()
    assert np.allclose(offsets[3], 0.0) and np.allclose(offsets[-1], 0.0)
    corners = {tuple(np.rint(o / 50).astype(int)) for o in (offsets[:, 0] - offsets[0, 0])}
    assert len(corners) == 8  # every corner of the test moves' box


def test_a_run_whose_robot_cannot_reach_a_corner_skips_the_tour() -> None:
    """The tour is asked about corner by corner (`World.can_move`); run 0 cannot reach the
    lower corners, so it stays where the test moves ended; the others make it."""
    est, _ = run(True, NoLowerCorners)
    ((offsets, _, valid),) = est.got
    assert offsets.shape[0] == 10 and valid.all()
    assert np.allclose(offsets[3:, 0], 0.0)  # run 0: no tour
    for b in (1, 2):
        corners = {tuple(np.rint(o / 50).astype(int)) for o in (offsets[:, b] - offsets[0, b])}
        assert len(corners) == 8


class Lengths(WorldWrapper):
    """The largest displacement along an axis between two frames (a test move and the
    way back are made in pieces of at most `max_step_mm`, a frame after the last)."""

    def __init__(self, world):
        super().__init__(world)
        self.since = np.zeros(3)
        self.largest = 0.0

    def move(self, delta_mm, active):
        self.since = self.since + np.abs(delta_mm).max(axis=0)
        super().move(delta_mm, active)

    def observe(self):
        self.largest, self.since = max(self.largest, float(self.since.max())), np.zeros(3)
        return super().observe()


def _grown(cap: float | None) -> float:
    """The longest move of a servo whose H is far too noisy for its 20 mm test moves (so
    they are made again, twice as long each time), with the cap `cap`."""
    from eyefuse.core.safety import SafetyLimits

    rng = np.random.default_rng(5)
    world = Lengths(SimWorld(paper_cameras(2), sample_scenario(8, rng), 10.0, rng))
    D = ((20.0, 0.0, 0.0), (0.0, 20.0, 0.0), (0.0, 0.0, 20.0))
    cfg = ServoConfig(test_moves_mm=D, termination=Termination((), 5), health=None,
                      safety=SafetyLimits(max_step_mm=30.0, max_test_move_mm=cap))  # fmt: skip
    servo(world, make_estimator("km-rls"), cfg)
    return world.largest


def test_grown_test_moves_stop_at_their_cap() -> None:
    """20 mm test moves grow to 160 mm (three doublings) without a cap, to 80 mm under a
    cap of 90 mm (a doubling more would pass it); the orientation stage caps its test
    turns at a quarter turn."""
    from eyefuse.servo.pose import MAX_TEST_TURN_DEG, orientation_config

    assert _grown(None) == pytest.approx(160.0)
    assert _grown(90.0) == pytest.approx(80.0)
    assert orientation_config().safety.longest_test_move_mm == MAX_TEST_TURN_DEG == 90.0
