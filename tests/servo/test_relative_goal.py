"""Relative goals, new test moves near the target, and new test moves that rescue a run."""

import numpy as np

from eyefuse.core.estimators import KalmanFilter, LeastSquares
from eyefuse.core.safety import SafetyLimits
from eyefuse.core.status import Status
from eyefuse.core.termination import Termination
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import Scenario, SimWorld, paper_cameras
from eyefuse.world import Observation

START, HOLE, OFFSET = (150.0, 250.0, 0.0), (-30.0, 340.0, 163.0), (0.0, 0.0, 50.0)


def _world(n=1, noise=0.0, rng=None):
    goal = np.add(HOLE, OFFSET)
    centre = tuple((np.asarray(START) + goal) / 2)
    cameras = paper_cameras(3, distance_mm=1500.0, centre_mm=centre)
    scenario = Scenario(np.tile(START, (n, 1)), np.tile(HOLE, (n, 1)))
    return SimWorld(cameras, scenario, noise, rng or np.random.default_rng(0)), goal


def _final_error(retest):
    world, goal = _world()
    config = ServoConfig(
        gain=0.45,
        goal_offset_mm=OFFSET,
        retest_after=9 if retest else None,
        termination=Termination(max_iterations=80),
    )
    servo(world, LeastSquares(), config)
    return float(np.linalg.norm(world.tool[0] - goal))


def test_new_test_moves_near_the_goal_shrink_the_projection_error_of_the_offset():
    without, with_new = _final_error(False), _final_error(True)
    assert without > 3.0  # R̂ from the start projects Δc wrongly near the goal
    assert with_new < without / 3


def test_no_criterion_fires_before_the_new_test_moves():
    world, _ = _world(n=50, noise=2.0, rng=np.random.default_rng(4))
    config = ServoConfig(goal_offset_mm=OFFSET, retest_after=9)
    result = servo(world, KalmanFilter(), config)
    assert np.all(result.iterations >= 9)
    # 3 + 3 test moves and at least 9 corrections per run
    assert result.trajectory_mm.shape[0] >= 1 + 3 + 9 + 3


class _SwapOnce:
    """Camera 1 reports its u and v swapped until frame `until` (a miswired camera whose
    H, measured then, points the loop the wrong way), then tells the truth."""

    def __init__(self, inner, until):
        self.inner, self.until, self.frame = inner, until, 0

    n_runs = property(lambda self: self.inner.n_runs)
    n_cameras = property(lambda self: self.inner.n_cameras)

    def observe(self):
        obs = self.inner.observe()
        self.frame += 1
        if self.frame > self.until:
            return obs
        tool, target = obs.tool_px.copy(), obs.target_px.copy()
        tool[:, 1], target[:, 1] = -tool[:, 1], -target[:, 1]  # mirrored: H sign flips
        return Observation(tool, target, obs.valid)

    def move(self, delta, active):
        self.inner.move(delta, active)

    def position_mm(self):
        return self.inner.position_mm()


def test_a_diverging_run_makes_new_test_moves_before_it_gives_up():
    rng = np.random.default_rng(2)
    cameras = paper_cameras(2)
    start = np.array([[300.0, -200.0, 100.0]])
    inner = SimWorld(cameras, Scenario(start, np.zeros((1, 3))), 0.5, rng)
    world = _SwapOnce(inner, until=4)  # the first test moves are made mirrored
    quick = SafetyLimits(divergence_window=3, divergence_factor=1.5, divergence_margin_mm=10.0)
    config = ServoConfig(termination=Termination.parse("5mm"), safety=quick)
    result = servo(world, LeastSquares(), config)
    assert result.status[0] == Status.CARTESIAN_STEP
    assert inner.residual_mm()[0] < 20  # 5mm stops a gain-0.3 loop some 15 mm out
    none = ServoConfig(held_retests=0, termination=Termination.parse("5mm"), safety=quick)
    inner2 = SimWorld(cameras, Scenario(start, np.zeros((1, 3))), 0.5, np.random.default_rng(2))
    result2 = servo(_SwapOnce(inner2, until=4), LeastSquares(), none)
    assert result2.status[0] == Status.DIVERGED
