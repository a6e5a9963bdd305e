"""The simulated world with true poses (sim/pose.py)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyefuse.core.termination import Termination
from eyefuse.errors import ConfigError
from eyefuse.methods import make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import FAULTS, SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.camera import PinholeCamera, look_at
from eyefuse.sim.pose import (
    PoseScenario,
    PoseSimWorld,
    TrackMarks,
    axis_marks,
    sample_pose_scenario,
)


def _pose_scenario_like(scenario, B):
    identity = Rotation.identity(B)
    return PoseScenario(scenario.start, scenario.target, identity, identity)


@pytest.mark.parametrize("fault", [None, "wrong_matches", "frozen", "intermittent_dropout"])
def test_one_point_and_no_rotation_reproduces_simworld(fault):
    """K = 1: the point servo gets the same numbers as from SimWorld, same seed."""
    B = 40
    cameras = paper_cameras(3, distance_mm=2200)
    faults = None if fault is None else {1: FAULTS[fault]}
    results = []
    for make in ("sim", "pose"):
        rng = np.random.default_rng(5)
        scenario = sample_scenario(B, rng)
        if make == "sim":
            world = SimWorld(cameras, scenario, np.sqrt(5), rng, faults)
        else:
            marks = TrackMarks(np.zeros((1, 3)), np.zeros((1, 3)))
            world = PoseSimWorld(
                cameras, _pose_scenario_like(scenario, B), marks, np.sqrt(5), rng, faults
            )
        r = servo(
            world,
            make_estimator("paper-kf"),
            ServoConfig(termination=Termination.parse("5p|5mm", 60)),
        )
        results.append((r.status, r.trajectory_mm, r.log.z, world.residual_mm()))
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


def test_rotate_turns_about_the_tool_point_in_the_tool_frame():
    rng = np.random.default_rng(0)
    scenario = sample_pose_scenario(5, rng, rotation_error_deg=25.0)
    world = PoseSimWorld(paper_cameras(2), scenario, axis_marks(), 0.0, rng)
    before = world.tool_points()
    np.testing.assert_allclose(world.orientation_error_deg(), 25.0)
    # the turn that undoes the error, in the tool's own frame
    fix = (scenario.start_rotation.inv() * scenario.target_rotation).as_rotvec(degrees=True)
    world.rotate(fix, np.ones(5, bool))
    after = world.tool_points()
    np.testing.assert_allclose(after[:, 0], before[:, 0])  # the tool point stays
    np.testing.assert_allclose(world.orientation_error_deg(), 0.0, atol=1e-9)
    target = world._target_points - world.target[:, None] + world.tool[:, None]
    np.testing.assert_allclose(after, target, atol=1e-9)
    # inactive runs do not turn
    world.rotate(np.full((5, 3), 10.0), np.array([True, False, False, False, False]))
    assert world.orientation_error_deg()[0] > 1 and np.all(world.orientation_error_deg()[1:] < 1e-9)


def test_a_hidden_point_is_invalid_for_that_camera_only():
    """A point outside a camera's image is not seen there: validity False, no error."""
    camera = PinholeCamera(look_at(np.array([0.0, -2000.0, 0.0]), np.zeros(3)),
                           np.array([0.0, -2000.0, 0.0]), resolution=(640, 480))  # fmt: skip
    far = np.array([[0.0, 0.0, 0.0], [600.0, 0.0, 0.0], [0.0, 0.0, 60.0]])  # 600 mm: outside
    marks = TrackMarks(far, far.copy())
    scenario = PoseScenario(
        np.zeros((1, 3)), np.zeros((1, 3)), Rotation.identity(1), Rotation.identity(1)
    )
    world = PoseSimWorld(
        [camera, paper_cameras(2)[1]], scenario, marks, 1.0, np.random.default_rng(0)
    )
    p = world.observe_points()
    assert p.tool_valid[0, 0].tolist() == [True, False, True]
    assert p.tool_valid[0, 1].all()
    assert p.target_valid[0, 0].tolist() == [True, False, True]


def test_bad_marks_and_scenarios_are_refused_with_the_key():
    with pytest.raises(ConfigError, match=r"marks\.tool_mm"):
        TrackMarks(np.ones((3, 3)), np.ones((3, 3)))  # point 0 not at the origin
    with pytest.raises(ConfigError, match=r"marks\.target_mm"):
        TrackMarks(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(ConfigError, match=r"scenario\.start_rotation"):
        PoseScenario(np.zeros((2, 3)), np.zeros((2, 3)), Rotation.identity(3), Rotation.identity(2))
    with pytest.raises(ConfigError, match="rotation_error_deg"):
        sample_pose_scenario(3, np.random.default_rng(0), rotation_error_deg=float("nan"))
