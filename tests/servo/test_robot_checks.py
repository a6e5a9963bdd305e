"""The servo checks the robot after every move: wrong motion stops the run, with a reason."""

import numpy as np
import pytest

import eyefuse
from eyefuse.sim import robot_faults as arm
from eyefuse.world import WorldWrapper

BOX = eyefuse.SafetyLimits(workspace_min_mm=(-500.0,) * 3, workspace_max_mm=(500.0,) * 3)


def _run(fault, runs=50, seed=1, **config):
    rng = np.random.default_rng(seed)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(3), eyefuse.sample_scenario(runs, rng), 1.0, rng)
    world = sim if fault is None else arm.MisbehavingRobot(sim, fault, rng)
    result = eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig(safety=BOX, **config))
    return result, sim


@pytest.mark.parametrize(
    ("fault", "status", "axis"),
    [
        (arm.Stalled(), eyefuse.Status.STALLED, "x"),
        (arm.Scaled(0.5), eyefuse.Status.ROBOT_MISMATCH, "x"),
        (arm.AxisFlipped(1), eyefuse.Status.ROBOT_MISMATCH, "y"),
        (arm.AxesSwapped(0, 2), eyefuse.Status.ROBOT_MISMATCH, "xz"),
        (arm.Rotated((0.0, 0.0, 20.0)), eyefuse.Status.ROBOT_MISMATCH, "y"),
    ],
)
def test_an_arm_that_misbehaves_from_the_first_test_move_is_stopped_there(fault, status, axis):
    result, sim = _run(fault)
    assert result.statuses() == [status] * sim.n_runs
    assert all(any(f"along {a}" in reason for a in axis) for reason in result.reasons)
    # at most the three test moves were made; after the one it got wrong, none
    moves_made = np.any(np.diff(result.trajectory_mm, axis=0) != 0, axis=2).sum(axis=0)
    assert moves_made.max() <= 3


def test_an_arm_that_moves_ten_times_too_far_after_the_test_moves_gets_one_move_only():
    result, _sim = _run(arm.Scaled(10.0, after=3))
    assert set(result.statuses()) == {eyefuse.Status.ROBOT_MISMATCH}
    # start, three test moves, the first correction; then never commanded again
    assert (result.trajectory_mm[4:] == result.trajectory_mm[4]).all()
    assert len(result.trajectory_mm) == 5
    assert "moved" in result.reasons[0] and "commanded" in result.reasons[0]


def test_an_arm_that_stalls_midway_stops_where_it_stalled_and_never_claims_convergence():
    result, _sim = _run(arm.Stalled(after=6))
    assert set(result.statuses()) == {eyefuse.Status.STALLED}
    assert not any(s.converged for s in result.statuses())


def test_lost_steps_stop_the_runs_that_lost_one():
    result, sim = _run(arm.LostSteps(0.2))
    statuses = result.statuses()
    stalled = [s == eyefuse.Status.STALLED for s in statuses]
    assert sum(stalled) > 0.5 * sim.n_runs  # nearly every run loses a move before it is done
    assert all(not s.converged or r == "" for s, r in zip(statuses, result.reasons, strict=True))


def test_an_honest_arm_is_not_stopped_and_the_trajectory_is_what_it_reported():
    result, sim = _run(None)
    assert all(s.converged for s in result.statuses())
    assert result.reasons == ("",) * sim.n_runs
    np.testing.assert_array_equal(result.trajectory_mm[-1], sim.position_mm())


class _Imprecise:
    """A world whose arm lands within ±0.3 mm of every commanded pose."""

    def __init__(self, world, stated):
        self.world, self.rng = world, np.random.default_rng(0)
        if stated is not None:
            self.repeatability_mm = stated

    n_runs = property(lambda self: self.world.n_runs)
    n_cameras = property(lambda self: self.world.n_cameras)

    def observe(self):
        return self.world.observe()

    def move(self, delta_mm, active):
        self.world.move(delta_mm + self.rng.uniform(-0.3, 0.3, delta_mm.shape), active)

    def position_mm(self):
        return self.world.position_mm()


@pytest.mark.parametrize(("stated", "stopped"), [(None, True), (0.15, False)])
def test_the_tolerance_is_the_stated_repeatability(stated, stopped):
    rng = np.random.default_rng(2)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(3), eyefuse.sample_scenario(20, rng), 1.0, rng)
    result = eyefuse.servo(_Imprecise(sim, stated), eyefuse.KalmanFilter(), eyefuse.ServoConfig())
    mismatched = eyefuse.Status.ROBOT_MISMATCH in result.statuses()
    assert mismatched == stopped


def test_a_position_report_of_the_wrong_shape_is_refused_by_name():
    class Broken(_Imprecise):
        def position_mm(self):
            return np.zeros(3)

    rng = np.random.default_rng(3)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(2), eyefuse.sample_scenario(4, rng), 1.0, rng)
    with pytest.raises(eyefuse.MeasurementError, match="position_mm"):
        eyefuse.servo(Broken(sim, 0.0), eyefuse.KalmanFilter())


class _Refusing(WorldWrapper):
    """A robot that says it cannot move along +x (a joint limit there) and records every
    move it is given."""

    def __init__(self, world, answer=None):
        super().__init__(world)
        self.moves, self.answer = [], answer

    def can_move(self, delta_mm, active):
        return self.answer if self.answer is not None else ~(delta_mm[:, 0] > 0) | ~active

    def move(self, delta_mm, active):
        self.moves.append(delta_mm.copy())
        super().move(delta_mm, active)


def test_a_test_move_the_robot_cannot_make_is_made_the_other_way():
    """Noise-free cameras: the -x test move measures the same H (negated back), and the
    runs reach the target as they do with +x."""
    rng = np.random.default_rng(4)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(2), eyefuse.sample_scenario(6, rng), 0.0, rng)
    world = _Refusing(sim)
    config = eyefuse.ServoConfig(safety=BOX, termination=eyefuse.Termination((), 30), health=None)
    result = eyefuse.servo(world, eyefuse.LeastSquares(), config)
    x_test = world.moves[0]  # the first test move, along x
    assert np.all(x_test[:, 0] < 0) and np.allclose(x_test[:, 1:], 0.0)
    assert result.statuses() == [eyefuse.Status.MAX_ITERATIONS] * 6
    assert sim.residual_mm().max() < 0.2  # from 375 mm (pinhole cameras: H is a secant)


def test_a_test_move_the_robot_can_make_neither_way_makes_no_move():
    rng = np.random.default_rng(4)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(2), eyefuse.sample_scenario(3, rng), 0.5, rng)
    world = _Refusing(sim, answer=np.zeros(3, dtype=bool))
    result = eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig(safety=BOX))
    assert result.statuses() == [eyefuse.Status.ABORTED] * 3
    assert all("possible neither way" in reason for reason in result.reasons)
    assert not any(np.any(m != 0) for m in world.moves)


@pytest.mark.parametrize("answer", [np.ones(3), np.ones(2, dtype=bool), "yes"])
def test_a_reach_answer_that_is_not_one_boolean_a_run_is_refused_by_name(answer):
    rng = np.random.default_rng(4)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(2), eyefuse.sample_scenario(3, rng), 0.5, rng)
    with pytest.raises(eyefuse.MeasurementError, match="can_move"):
        eyefuse.servo(_Refusing(sim, answer=answer), eyefuse.KalmanFilter(),
                      eyefuse.ServoConfig(safety=BOX))  # fmt: skip
