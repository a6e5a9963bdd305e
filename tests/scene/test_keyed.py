"""The keyed peg (scene/keyed.py, keyed_world.py, keyed_run.py): the block's pose sampler,
the track points' colours, a hidden point, the insertion along an axis, one whole run."""

from types import SimpleNamespace

import numpy as np
import pytest
from msgspec.structs import replace

from eyefuse.core.status import Status
from eyefuse.errors import ConfigError
from eyefuse.scene.config import SceneConfig
from eyefuse.scene.frames import R_TASK, task_to_world
from eyefuse.scene.keyed import (
    GOAL_ABOVE_MM,
    HOLE_DEPTH_MM,
    TARGET_COLOURS,
    TOOL_COLOURS,
    BlockPose,
    goal_offset_mm,
    sample_block_pose,
)
from eyefuse.scene.keyed_run import INSERT_TILT_DEG, READY_FRAMES, inner_box, ready_to_insert

pytestmark = pytest.mark.scene


def angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def test_block_poses_are_turned_and_tilted_within_their_ranges():
    rng = np.random.default_rng(3)
    poses = [sample_block_pose(rng) for _ in range(500)]
    yaw = np.array([p.yaw_deg for p in poses])
    tilt = np.array([p.tilt_deg for p in poses])
    assert np.all(np.abs(yaw) <= 45) and np.all((0 <= tilt) & (tilt <= 15))
    assert yaw.min() < -40 and yaw.max() > 40 and tilt.max() > 14  # the ranges are used
    for p in poses[:50]:
        R = p.rotation()
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        # the hole's axis (z) is tilted from the task's vertical by the tilt exactly
        assert np.degrees(np.arccos(R[2, 2])) == pytest.approx(p.tilt_deg, abs=1e-9)
    # the same seed, the same poses
    again = np.random.default_rng(3)
    assert [sample_block_pose(again) for _ in range(500)] == poses


def test_an_untilted_block_is_turned_about_the_vertical_only():
    R = BlockPose(yaw_deg=30.0).rotation()
    expected = np.array([[np.cos(np.pi / 6), -0.5, 0], [0.5, np.cos(np.pi / 6), 0], [0, 0, 1]])
    np.testing.assert_allclose(R, expected, atol=1e-12)


def test_a_bad_block_pose_is_refused_by_name():
    with pytest.raises(ConfigError, match=r"block\.tilt_deg"):
        BlockPose(tilt_deg=float("nan"))
    with pytest.raises(ConfigError, match="max_yaw_deg"):
        sample_block_pose(np.random.default_rng(0), max_yaw_deg=-1.0)


def test_the_goal_puts_the_tip_50mm_above_the_hole():
    from eyefuse.scene.keyed import TIP_MM

    assert np.asarray(goal_offset_mm())[2] + TIP_MM == -GOAL_ABOVE_MM


def test_each_track_point_lights_only_its_own_feature_channel():
    from eyefuse.scene.keyed import _TARGET, _TOOL

    colours = [c for _, c in _TOOL + _TARGET]
    # the keyed scene's other materials: tool grey, block, steel, table, floor, arm, white
    # (no wood: its hue is 12° from the orange point's, which is why the block is grey)
    others = [
        (0.45, 0.46, 0.5),
        (0.62, 0.6, 0.58),
        (0.6, 0.62, 0.66),
        (0.78, 0.76, 0.72),
        (0.32, 0.33, 0.36),
        (0.82, 0.82, 0.78),
        (1, 1, 1),
    ]
    for shade in (1.0, 0.6):  # lit and in half shadow
        patch = (np.array([colours + others]) * shade * 255).astype(np.uint8)
        for k, mark in enumerate(TOOL_COLOURS + TARGET_COLOURS):
            feature = mark.feature(patch)[0].astype(int)
            assert feature[k] > 200, (mark.name, shade, feature)
            assert np.delete(feature, k).max() < 20, (mark.name, shade, feature)


def test_the_inner_box_turned_into_the_task_frame_stays_in_the_task_box():
    lo, hi = np.array([-150.0, 180, -200]), np.array([250.0, 450, 150])
    rng = np.random.default_rng(1)
    for _ in range(50):
        R = BlockPose(*rng.uniform([-45, 0, 0], [45, 15, 360])).rotation()
        at = rng.uniform(lo + 20, hi - 20)
        low, high = map(np.asarray, inner_box(lo, hi, R, at))
        assert np.all(low <= R.T @ at) and np.all(R.T @ at <= high)
        corners = np.array(np.meshgrid(*zip(low, high, strict=True))).reshape(3, -1).T
        task = corners @ R.T
        assert np.all(task >= lo - 1e-9) and np.all(task <= hi + 1e-9)


def _stage(status, turns_deg, evidence):
    """An orientation stage's result as `ready_to_insert` reads it: its status and the
    estimated turn and evidence of each frame."""
    turns = np.asarray(turns_deg, float)
    error = np.zeros((len(turns), 1, 3))
    error[:, 0, 2] = turns
    log = SimpleNamespace(error_mm=error, evidence=np.asarray(evidence, bool).reshape(-1, 1))
    return SimpleNamespace(status=np.array([int(status)]), log=log)


def test_the_insertion_waits_for_an_orientation_good_enough_for_the_clearance():
    assert 2.5 < INSERT_TILT_DEG < 3.0  # atan(1.5 mm clearance / 30 mm depth)
    cycling = [0.3, 1.4, 0.8, 0.5, 1.3, 0.8]  # a turn that keeps jumping back
    n = len(cycling)
    assert ready_to_insert(_stage(Status.CARTESIAN_STEP, [0.05, 0.04], [True, True]))
    assert ready_to_insert(_stage(Status.MAX_ITERATIONS, cycling, [True] * n))
    assert not ready_to_insert(_stage(Status.MAX_ITERATIONS, [*cycling[:-1], 3.5], [True] * n))
    assert not ready_to_insert(_stage(Status.MAX_ITERATIONS, cycling, [True] * (n - 1) + [False]))
    few = [0.1] * (READY_FRAMES - 1)
    assert not ready_to_insert(_stage(Status.MAX_ITERATIONS, few, [True] * len(few)))
    for stopped in (Status.DIVERGED, Status.UNDETERMINED, Status.ABORTED, Status.STALLED):
        assert not ready_to_insert(_stage(stopped, cycling, [True] * n))


@pytest.fixture(scope="module")
def keyed_world():
    from eyefuse.scene.keyed_world import KeyedWorld

    with KeyedWorld(SceneConfig(), BlockPose(30.0, 12.0, 45.0), np.random.default_rng(2)) as w:
        yield w


def test_a_hidden_point_is_invalid_alone(keyed_world):
    w = keyed_world
    obs = w.observe_points()
    j = int(np.flatnonzero(obs.tool_valid[0].all(axis=1))[0])  # a camera seeing all three
    images = w.render_all()
    mask = TOOL_COLOURS[1].feature(images[j]) > 0  # paint the yellow ball over
    images[j][mask] = (90, 90, 95)
    px, ok, _ = w._track(images)
    assert not ok[j, 1]  # that point is not seen there: invalid, NaN
    assert np.isnan(px[j, 1]).all()
    assert ok[j, 0] and ok[j, 2] and ok[j, 3:].all()  # every other point still is


def test_the_block_marks_are_centred_on_their_outlines(keyed_world):
    """Each camera's block marks from their outlines (the median of the first frames'
    fits) lie within 0.15 px of the true images of their slabs' middles; the template's
    points (cut at the feature centroid) are the fallback where no frame fitted."""
    from eyefuse.scene.keyed import MARK_CENTRE_MM, mark_layout_mm
    from eyefuse.scene.keyed_goal import target_pixels
    from eyefuse.scene.keyed_world import OUTLINE_FRAMES

    w = keyed_world
    for _ in range(3):
        w.observe_points()
    px, count = w.target_centres()
    assert count.max() <= OUTLINE_FRAMES
    fitted = count > 0
    assert fitted.sum(axis=1).max() == 3 and fitted.any(axis=1).sum() >= 2
    centres = (
        np.asarray(w.config.hole_mm)
        + (mark_layout_mm() - [0.0, 0.0, MARK_CENTRE_MM]) @ w.target_rotation.T
    )
    for j, k in zip(*np.nonzero(fitted), strict=True):
        true = w.project_true(int(j), centres)[k]
        assert np.linalg.norm(px[j, k] - true) < 0.15, (j, k, px[j, k], true)
    used, seen = target_pixels(w)
    np.testing.assert_array_equal(used[fitted], px[fitted])
    assert np.isfinite(used[seen]).all()


def _place_at(w, position_mm, R_task):
    """Put the arm at rest at a tool pose (test set-up, through the IK)."""
    R_world = R_TASK @ R_task
    q = w.arm.ik(
        task_to_world(position_mm, w.config.task_origin_mm), w.data.qpos.copy(), orientation=R_world
    )
    w.arm.reset(q)
    w.arm.orientation = R_world
    w.arm.settle()


def test_the_insertion_goes_along_the_given_axis(keyed_world):
    w = keyed_world
    R_g, hole = w.target_rotation, np.asarray(w.config.hole_mm)
    goal = hole + R_g @ np.asarray(goal_offset_mm())
    _place_at(w, goal, R_g)
    assert w.orientation_error_deg() < 1e-3
    np.testing.assert_allclose(w.tip_true_mm(), hole - GOAL_ABOVE_MM * R_g[:, 2], atol=1e-3)
    done = w.insert(direction=R_g[:, 2])  # along the hole's tilted axis
    assert done.inserted and done.depth_mm > HOLE_DEPTH_MM - 2 and done.lateral_mm < 1e-2
    # straight down instead of along the 12°-tilted axis, the peg lands on the block
    _place_at(w, goal, R_g)
    down = w.insert(direction=np.array([0.0, 0.0, 1.0]))
    assert not down.inserted and down.depth_mm < 0


@pytest.mark.parametrize("perspective", ["calibrated", "secant"])
def test_one_keyed_run_at_small_resolution(perspective):
    """The whole procedure at 320x240 (a quarter of the pixels): every stage converges,
    the frame ends within 4° of the block's (from 26° off; 2.8° measured with the secant),
    the tool point within 8 mm of its goal (5.0 mm), and the guarded move along the tool's axis
    is made. (At this resolution
    the lateral error can exceed the 1.5 mm clearance: whether the peg goes in is the
    sweep's measure, `reproduce keyed`, not this test's.)"""
    from eyefuse.experiments.beyond.keyed import base_config
    from eyefuse.scene.keyed_run import run_keyed

    cfg = base_config()
    cams = tuple(replace(c, width=320, height=240) for c in cfg.scene.cameras)
    cfg = replace(cfg, scene=replace(cfg.scene, cameras=cams))
    res = run_keyed(
        cfg, BlockPose(-20.0, 10.0, 200.0), np.random.default_rng(4), perspective=perspective
    )
    assert len(res.stages) == 6  # position, orientation and its two refinements, position x2
    assert res.orientation_status.converged and res.status.converged, res.stages
    assert res.orientation_error_deg < 4.0
    assert res.residual_mm < 8.0
    assert np.isfinite(res.depth_mm)  # the insertion was made
    assert res.inserted or res.contact_force_n > cfg.scene.contact_force_n
    assert res.valid_fraction.shape == (3, 6) and res.valid_fraction[:, 0].min() > 0.5
    if perspective == "calibrated":  # each refined stage's goal from the calibrated cameras
        assert len(res.targets) == 3 and not res.refused, res.refused
        assert all(t.rigid_rms_mm < 2.0 for t in res.targets)
        # each stage used its own calibration's pose or the stage before's
        assert len(res.calibrated) == 3
        assert res.targets[0] is res.calibrated[0]
        for i in (1, 2):
            assert any(res.targets[i] is t for t in (res.calibrated[i], res.targets[i - 1]))
            assert np.isfinite(res.calibrated[i].noise_rms_mm)


def test_a_refinement_keeps_the_earlier_pose_only_where_its_fit_is_beyond_its_noise():
    from eyefuse.core.selfcal.pose import TargetPose
    from eyefuse.scene.keyed_goal import fitting_best

    def pose(rms, noise):
        return TargetPose(np.zeros((3, 3)), np.zeros(3), np.eye(3), rms, (None,) * 3, noise)

    earlier = pose(0.11, 0.2)
    # worse than before and than its noise explains (chi2 = 3 (0.9/0.2)^2 = 61 > 11.3)
    assert fitting_best(pose(0.9, 0.2), earlier) is earlier
    # worse than before, but within its noise (chi2 = 3 (0.3/0.2)^2 = 6.75 < 11.3)
    within = pose(0.3, 0.2)
    assert fitting_best(within, earlier) is within
    better = pose(0.05, 0.01)  # better than before: the new one, whatever its noise
    assert fitting_best(better, earlier) is better
    assert fitting_best(pose(0.9, 0.2), None).rigid_rms_mm == 0.9  # nothing to keep


def test_an_unknown_perspective_is_refused_by_name():
    from eyefuse.scene.keyed_goal import Perspective

    assert Perspective.of("secant") is Perspective.SECANT
    with pytest.raises(ConfigError, match="perspective"):
        Perspective.of("oracle")
