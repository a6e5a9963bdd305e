"""The goal contrasts corrected for the perspective of Δc (core/orientation/offset.py)."""

import numpy as np
from scipy.spatial.transform import Rotation

from eyefuse.core.orientation.offset import (
    FixedGoal,
    OffsetCorrected,
    measure_offset_shift,
    offset_corrected,
)
from eyefuse.core.orientation.views import OrientationView
from eyefuse.sim import paper_cameras
from eyefuse.sim.pose import PoseScenario, PoseSimWorld, axis_marks

OFFSET = np.array([0.0, 0.0, -95.0])


def _at_goal(B: int, seed: int, distance_mm: float = 1500.0) -> PoseSimWorld:
    """Noise-free runs with the tool exactly at the goal pose: the target's frame,
    Δc = OFFSET (in that frame) from the target point."""
    rng = np.random.default_rng(seed)
    R = Rotation.random(B, random_state=seed)
    target = rng.uniform(-50, 50, (B, 3))
    start = target + R.apply(OFFSET)
    scenario = PoseScenario(start, target, R, R)
    cameras = paper_cameras(3, distance_mm=distance_mm)
    return PoseSimWorld(cameras, scenario, axis_marks(80.0, 3), 0.0, rng)


def _offset(world) -> np.ndarray:
    """(B, 3) the tool point's offset from the target point, base frame."""
    return np.einsum("bij,j->bi", world.orientation(), OFFSET)


def _z(world) -> np.ndarray:
    obs = OrientationView(world).observe()
    return np.linalg.norm(obs.tool_px - obs.target_px, axis=-1)  # (B, J(K-1))


def test_the_correction_removes_most_of_the_offsets_perspective():
    world = _at_goal(50, 3)
    before = _z(world)
    corrected = offset_corrected(world, _offset(world), test_mm=35.0, frames=1)
    after = _z(corrected)
    # at the goal pose the uncorrected contrasts disagree by the offset's perspective
    assert np.median(before) > 0.3
    assert np.median(after) < 0.1 * np.median(before)
    assert np.max(after) < 0.2 * np.max(before)


def test_the_measurement_leaves_the_tool_where_it_was():
    world = _at_goal(5, 1)
    start, R = world.position_mm(), world.orientation()
    measure_offset_shift(world, _offset(world), test_mm=35.0, frames=2)
    np.testing.assert_allclose(world.position_mm(), start, atol=1e-9)
    np.testing.assert_allclose(world.orientation(), R, atol=1e-12)


def test_an_unmeasured_point_is_invalid_as_a_target_point():
    world = _at_goal(4, 2)
    shift, measured = measure_offset_shift(world, _offset(world), test_mm=35.0, frames=1)
    measured = measured.copy()
    measured[1, 2, 2] = False  # run 1, camera 2: point 2's shift not measured
    measured[2, 0, 0] = False  # run 2, camera 0: point 0's
    p = OffsetCorrected(world, shift, measured).observe_points()
    np.testing.assert_array_equal(p.target_valid[1, 2], [True, True, False])
    np.testing.assert_array_equal(p.target_valid[2, 0], [False, True, True])
    assert p.target_valid[0].all() and p.target_valid[1, :2].all() and p.target_valid[3].all()
    assert p.tool_valid.all()
    obs = OrientationView(OffsetCorrected(world, shift, measured)).observe()
    np.testing.assert_array_equal(obs.target_valid[1, 4:], [True, False])  # camera 2
    np.testing.assert_array_equal(obs.target_valid[2, :2], [False, False])  # camera 0


def test_a_hidden_point_drops_out_of_the_corrected_view_with_weight_zero():
    world = _at_goal(3, 4)
    view = offset_corrected(world, _offset(world), test_mm=35.0, frames=1)

    class Hiding:
        """The world with tool point 2 hidden in camera 0 (run 0)."""

        def __getattr__(self, name):
            return getattr(view, name)

        def observe_points(self):
            p = view.observe_points()
            p.tool_valid[0, 0, 2] = False
            p.tool_px[0, 0, 2] = np.nan
            return p

    obs = OrientationView(Hiding()).observe()
    # contrast 2 of camera 0 uses point 2: invalid there, the others unchanged
    assert not obs.tool_valid[0, 1] and obs.tool_valid[0, 0]
    assert obs.tool_valid[1:].all()
    assert np.isfinite(obs.tool_px[obs.tool_valid]).all()


def test_fixed_goal_images_replace_the_tracked_target():
    world = _at_goal(3, 5)
    goal = world.observe_points().tool_px  # the tool's own images: it is at its goal
    known = np.ones(goal.shape[:3], dtype=bool)
    known[1, 2, 0] = False  # run 1, camera 2: the goal image of point 0 not known
    fixed = FixedGoal(world, goal, known)
    p = fixed.observe_points()
    np.testing.assert_array_equal(p.target_px, goal)
    np.testing.assert_array_equal(p.target_valid, known)
    obs = OrientationView(fixed).observe()
    ok = obs.tool_valid & obs.target_valid
    assert not ok[1, 4] and ok.sum() == ok.size - 2  # both of camera 2's contrasts use point 0
    np.testing.assert_allclose((obs.tool_px - obs.target_px)[ok], 0.0, atol=1e-9)
    world.move(np.full((3, 3), 10.0), np.ones(3, dtype=bool))
    np.testing.assert_array_equal(fixed.observe_points().target_px, goal)  # fixed
