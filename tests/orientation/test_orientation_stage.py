"""The orientation stage in THE servo loop (core/orientation, servo/pose.py)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyefuse.core.orientation import (
    OrientationView,
    RotationStep,
    ToolFrameView,
    contrasts,
    helmert,
)
from eyefuse.core.orientation.offset import FixedGoal
from eyefuse.core.status import Status
from eyefuse.core.termination import Progress, Termination
from eyefuse.errors import ConfigError
from eyefuse.methods import make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.servo.pose import orientation_config, pose_servo, rotation_rls
from eyefuse.sim import FAULTS, ParallelCamera, paper_cameras
from eyefuse.sim.pose import PoseSimWorld, TrackMarks, axis_marks, sample_pose_scenario


def test_helmert_contrasts_are_orthonormal_and_blind_to_translation():
    for K in (2, 3, 4, 6):
        C = helmert(K)
        np.testing.assert_allclose(C @ C.T, np.eye(K - 1), atol=1e-12)
        np.testing.assert_allclose(C.sum(axis=1), 0.0, atol=1e-12)
    rng = np.random.default_rng(0)
    points = rng.normal(size=(2, 3, 4, 2)) * 50
    valid = np.ones((2, 3, 4), bool)
    a, _ = contrasts(points, valid)
    b, _ = contrasts(points + np.array([13.0, -7.0]), valid)
    np.testing.assert_allclose(a, b, atol=1e-9)
    valid[0, 1, 3] = False  # the last point hidden: only the last contrast goes
    valid[1, 2, 0] = False  # point 0 hidden: every contrast of that camera goes
    _, ok = contrasts(points, valid)
    assert ok[0, 1].tolist() == [True, True, False]
    assert not ok[1, 2].any() and ok[1, :2].all()


def _parallel_cameras():
    R1 = 0.7 * np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    R2 = 0.7 * np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    R3 = 0.7 * np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return [ParallelCamera(R, np.array([320.0, 240.0])) for R in (R1, R2, R3)]


@pytest.mark.parametrize("method", ["paper-ls", "km-rls"])
def test_noise_free_orientation_stage_converges(method):
    """Exact parallel cameras, no noise: the loop turns the tool's frame onto the target's."""
    rng = np.random.default_rng(3)
    scenario = sample_pose_scenario(50, rng, position_error_mm=5.0, rotation_error_deg=30.0)
    world = PoseSimWorld(_parallel_cameras(), scenario, axis_marks(), 0.0, rng)
    estimator = rotation_rls() if method == "km-rls" else make_estimator(method)
    result = servo(
        OrientationView(world), estimator, orientation_config(20.0, gain=0.5, health=None)
    )
    assert np.all(result.status == Status.MAX_ITERATIONS)
    # the tool point never moved; the frames agree to a small fraction of a degree
    np.testing.assert_allclose(world.tool, scenario.start)
    assert world.orientation_error_deg().max() < 0.05


def test_a_robot_that_does_not_turn_is_stopped():
    rng = np.random.default_rng(3)
    world = PoseSimWorld(paper_cameras(2), sample_pose_scenario(4, rng), axis_marks(), 1.0, rng)
    world.rotate = lambda rotvec, active: None  # the wrist is stuck
    result = servo(OrientationView(world), make_estimator("paper-ls"), orientation_config())
    assert {str(s) for s in result.statuses()} <= {"STALLED", "ROBOT_MISMATCH"}


def test_orientation_view_needs_three_points_and_a_pose_world():
    rng = np.random.default_rng(0)
    two = TrackMarks(np.array([[0.0, 0, 0], [50, 0, 0]]), np.array([[0.0, 0, 0], [50, 0, 0]]))
    world = PoseSimWorld(paper_cameras(2), sample_pose_scenario(2, rng), two, 1.0, rng)
    with pytest.raises(ConfigError, match="n_points"):
        OrientationView(world)
    with pytest.raises(ConfigError, match="PoseWorld"):
        OrientationView(object())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="test_move_deg"):
        orientation_config(0.0)


def test_rotation_step_is_d3_in_degrees():
    step = RotationStep(0.5, count=2)
    assert step.label == "0.5deg" and step.deg == 0.5
    moves = np.array([[[0.1, 0.0, 0.0]], [[0.2, 0.2, 0.0]]])
    progress = Progress(2, np.zeros((1, 6, 2)), np.zeros((1, 6, 2)), np.ones((1, 6), bool), moves,
                        np.zeros((1, 6, 2, 3)))  # fmt: skip
    assert step.fired(progress).tolist() == [True]
    assert RotationStep(0.2, count=2).fired(progress).tolist() == [False]


def test_goal_offset_is_in_the_targets_frame():
    """Three stages, noise-free parallel cameras: the tool ends Δc from the target along the
    target's own (tilted) axes, its frame on the target's."""
    rng = np.random.default_rng(11)
    B = 20
    scenario = sample_pose_scenario(B, rng, position_error_mm=40.0, rotation_error_deg=20.0)
    world = PoseSimWorld(_parallel_cameras(), scenario, axis_marks(), 0.0, rng)
    offset = (0.0, 0.0, 50.0)  # "50 mm above the hole" along the target's z axis
    position = ServoConfig(
        termination=Termination((), 60), gain=0.5, health=None, goal_offset_mm=offset
    )
    turn = orientation_config(20.0, gain=0.5, health=None)
    ls = lambda: make_estimator("paper-ls")  # noqa: E731
    result = pose_servo(world, ls, ls, position, turn)
    assert len(result.stages) == 3
    goal = scenario.target + scenario.target_rotation.apply(np.array(offset))
    assert world.orientation_error_deg().max() < 0.05
    assert np.linalg.norm(world.tool - goal, axis=1).max() < 0.05
    # the base-frame offset would have been far off for tilted targets
    tilted = np.linalg.norm(
        scenario.target_rotation.apply(np.array(offset)) - np.array(offset), axis=1
    )
    assert tilted.max() > 10.0


def test_tool_frame_view_moves_and_reports_in_its_frame():
    rng = np.random.default_rng(0)
    world = PoseSimWorld(paper_cameras(2), sample_pose_scenario(3, rng), axis_marks(), 1.0, rng)
    view = ToolFrameView(world)
    R, start = world.orientation(), world.tool.copy()
    view.move(np.tile([10.0, 0.0, 0.0], (3, 1)), np.ones(3, bool))
    np.testing.assert_allclose(world.tool - start, 10.0 * R[:, :, 0])  # along the tool's x
    np.testing.assert_allclose(np.einsum("bij,bi->bj", R, world.tool), view.position_mm())


@pytest.mark.parametrize("mode", ["dropout", "wrong_matches", "frozen", "same_point"])
def test_a_failing_camera_does_not_crash_or_diverge(mode):
    rng = np.random.default_rng(2)
    cameras, scenario = paper_cameras(3, distance_mm=2200), sample_pose_scenario(60, rng)
    world = PoseSimWorld(cameras, scenario, axis_marks(), np.sqrt(5), rng, {0: FAULTS[mode]})
    result = servo(OrientationView(world), rotation_rls(), orientation_config())
    assert not np.any(result.status == Status.DIVERGED)
    assert np.all(np.isfinite(world.orientation_error_deg()))
    assert np.median(world.orientation_error_deg()) < 2.0


def test_orientation_error_is_exact_rotation_angle():
    rng = np.random.default_rng(0)
    scenario = sample_pose_scenario(4, rng, rotation_error_deg=12.5)
    world = PoseSimWorld(paper_cameras(2), scenario, axis_marks(), 1.0, rng)
    np.testing.assert_allclose(world.orientation_error_deg(), 12.5)
    assert Rotation.from_matrix(world.orientation()).magnitude().shape == (4,)


def test_relative_turn_matches_scipy():
    from eyefuse.core.orientation.views import relative_turn_deg

    a = Rotation.random(200, random_state=3)
    step = Rotation.from_rotvec(np.random.default_rng(1).normal(size=(200, 3)) * 0.6)
    b = a * step
    want = step.as_rotvec(degrees=True)
    got = relative_turn_deg(a.as_matrix(), b.as_matrix())
    np.testing.assert_allclose(got, want, atol=1e-9)
    tiny = Rotation.from_rotvec(np.tile([1e-9, 0.0, 0.0], (1, 1)))
    np.testing.assert_allclose(relative_turn_deg(np.eye(3)[None], tiny.as_matrix()),
                               tiny.as_rotvec(degrees=True), atol=1e-15)  # fmt: skip


def test_a_turn_the_robot_cannot_make_is_made_the_other_way():
    """A wrist that cannot turn positively about the tool's x (a joint limit): the x test
    turn goes the other way round and the stage still puts the frames together."""
    rng = np.random.default_rng(3)
    scenario = sample_pose_scenario(20, rng, position_error_mm=5.0, rotation_error_deg=30.0)
    world = PoseSimWorld(_parallel_cameras(), scenario, axis_marks(), 0.0, rng)
    turns = []
    turn = world.rotate

    def rotate(rotvec, active):
        turns.append(np.array(rotvec))
        turn(rotvec, active)

    world.rotate = rotate
    world.can_rotate = lambda rotvec, active: ~(rotvec[:, 0] > 0) | ~active
    result = servo(
        OrientationView(world), rotation_rls(), orientation_config(20.0, gain=0.5, health=None)
    )
    np.testing.assert_allclose(turns[0], np.tile([-20.0, 0.0, 0.0], (20, 1)))
    assert np.all(result.status == Status.MAX_ITERATIONS)
    assert world.orientation_error_deg().max() < 0.05


class _HiddenArms(FixedGoal):
    """The tool's track points 1 and 2 hidden from every camera: no contrast is seen."""

    def observe_points(self):
        p = self.world.observe_points()
        hidden = np.array(p.tool_valid, bool)
        hidden[:, :, 1:] = False
        return type(p)(p.tool_px, p.target_px, hidden, p.target_valid)


def test_a_refinement_whose_test_turns_determine_nothing_leaves_the_stage_before():
    """The refinement's test turns see no contrast (RankDeficientError in every run): the
    tool turns back to where that stage began and the poses end as without it."""
    ends = []
    for refine in (None, True):
        rng = np.random.default_rng(11)
        scenario = sample_pose_scenario(5, rng, position_error_mm=40.0, rotation_error_deg=20.0)
        world = PoseSimWorld(_parallel_cameras(), scenario, axis_marks(), 0.0, rng)
        position = ServoConfig(termination=Termination((), 30), gain=0.5, health=None)
        ls = lambda: make_estimator("paper-ls")  # noqa: E731
        hide = lambda w: _HiddenArms(w, np.zeros((5, 3, 3, 2)), np.zeros((5, 3, 3), bool))  # noqa: E731
        result = pose_servo(
            world, ls, ls, position, orientation_config(20.0, gain=0.5, health=None),
            refine_orientation=hide if refine else None, refinements=2,
        )  # fmt: skip
        assert result.n_orientation == 1 and len(result.stages) == 3
        assert ("does not determine" in result.unrefined) == bool(refine)
        ends.append((world.tool_rotation.as_matrix(), world.tool.copy()))
    np.testing.assert_allclose(ends[1][0], ends[0][0], atol=1e-9)
    np.testing.assert_allclose(ends[1][1], ends[0][1], atol=1e-6)
