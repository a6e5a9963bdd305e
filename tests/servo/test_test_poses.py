"""The servo hands an estimator the tool's images at the test-move poses (`test_poses`)."""

from __future__ import annotations

import numpy as np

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
