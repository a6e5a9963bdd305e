"""The survey (scene.survey): the tool found by its motion, the cameras self-calibrated,
the target marked in one view and carried into the others; and epipolar transfer's
refusals on doctored images (vision.epipolar)."""

import numpy as np
import pytest

from eyefuse.errors import ConfigError
from eyefuse.scene._schema import convert
from eyefuse.scene.config import DemoConfig, MarkingConfig, SceneConfig
from eyefuse.scene.survey import survey_moves
from eyefuse.scene.world import SceneWorld
from eyefuse.vision.epipolar import EpipolarConfig, epipolar_line, transfer
from eyefuse.vision.features import GREEN_MARK
from eyefuse.vision.marks import MarkTracker
from eyefuse.vision.motion import find_tool

pytestmark = pytest.mark.scene


@pytest.fixture(scope="module")
def surveyed():
    """The default scene marked with the target in camera 0 only and the tool by its
    motion (the full pipeline: survey, motion, self-calibration, transfer)."""
    marking = MarkingConfig(target="one-view", tool="motion")
    cfg = DemoConfig(marking=marking)
    with SceneWorld(cfg.scene, np.random.default_rng(3), cfg.tracking, marking) as w:
        yield w


def _true_cameras(world):
    world._mj.mj_forward(world.model, world.data)
    start = world.position_mm()[0]
    origin = np.asarray(world.config.task_origin_mm)
    return [world.rig.true_camera(world.data, j, origin, start) for j in range(world.n_cameras)]


def test_true_camera_is_the_scene_projection(world):
    cams = _true_cameras(world)
    start = world.position_mm()[0]
    points = np.asarray(world.config.hole_mm) + np.array([[0, 0, 0], [40, -30, -90.0]])
    for j, cam in enumerate(cams):
        np.testing.assert_allclose(
            cam.project(points - start), world.project_true(j, points), atol=1e-6
        )
        ideal = cam.undistort(world.project_true(j, points))
        np.testing.assert_allclose(cam.distort(ideal), world.project_true(j, points), atol=1e-6)


def test_the_survey_marks_every_camera_without_the_tool_colour(surveyed):
    report = surveyed.marking
    assert report is not None and report.marked.all(), report.problems
    # the arm is back at the start, the trackers made from the survey's last frame
    np.testing.assert_allclose(report.positions_mm[-1], 0.0, atol=0.05)
    assert all(m.marked and m.refused is None for m in surveyed.marks)
    # the tool was found by its motion, tracked in a colour channel learnt from it
    for tracker in surveyed.marks:
        assert tracker.tool is not None and tracker.tool.colour.name.startswith("tool (learnt")
    err = np.linalg.norm(report.tool_px - report.tool_true_px, axis=2)
    assert np.nanmax(err) < 1.5 and np.isfinite(err).sum(axis=0).min() >= 8


def test_one_view_target_lands_near_the_truth(surveyed):
    report = surveyed.marking
    assert report.target_view == 0
    for t in report.transfers:
        assert t.found, t.reason
        assert np.linalg.norm(t.px - report.target_true_px[t.camera]) < 1.5
        if t.camera != report.target_view:
            assert t.confirmed_by  # a third view agreed
    # the servo's first observation sees both marks in every camera
    obs = surveyed.observe()
    assert obs.valid.all()


def test_survey_moves_stay_in_the_box_and_return():
    from eyefuse.core.safety import SafetyLimits

    limits = SafetyLimits(workspace_min_mm=(-150, 180, -200), workspace_max_mm=(250, 450, 150))
    start = np.array([190.0, 250.0, 0.0])
    moves = survey_moves(100.0, start, limits)
    path = start + np.cumsum(moves, axis=0)
    assert np.all(path >= np.array(limits.workspace_min_mm) - 1e-9)
    assert np.all(path <= np.array(limits.workspace_max_mm) + 1e-9)
    np.testing.assert_allclose(path[-1], start, atol=1e-9)
    assert moves[1, 0] == -100.0  # +x would leave the box: flipped
    corners = {tuple(np.round(p - start)) for p in path}
    assert len(corners) == 8  # every corner of the box
    with pytest.raises(ConfigError, match=r"marking\.survey_mm"):
        survey_moves(
            100.0,
            start,
            SafetyLimits(workspace_min_mm=(150, 200, -50), workspace_max_mm=(230, 300, 50)),
        )


def test_transfer_refuses_a_hidden_target(world):
    images = [im.copy() for im in world.frames.first]
    cams = _true_cameras(world)
    found = MarkTracker._target(images[0])
    assert not isinstance(found, str)
    px, size, _ = found
    # view 1's target painted over with the wood's colour: no match on its line
    t1 = world.project_true(1, np.asarray(world.config.hole_mm))[0].astype(int)
    images[1][t1[1] - 30 : t1[1] + 30, t1[0] - 30 : t1[0] + 30] = (150, 110, 60)
    result = transfer(images, cams, 0, px, float(max(size)), GREEN_MARK)
    assert not result[1].found and np.all(np.isnan(result[1].px))
    assert "no match" in result[1].reason
    assert result[2].found and not result[2].confirmed_by  # nobody left to confirm it


def test_the_full_marking_is_taken_where_the_ring_is_whole(world):
    from eyefuse.scene.survey import _full_target

    image = world.frames.first[1]
    whole = MarkTracker._target(image, True)
    assert not isinstance(whole, str)
    t1 = np.rint(whole[0]).astype(int)
    hidden = image.copy()  # a corner of the ring hidden, as by the arm in a last frame
    hidden[t1[1] - 30 : t1[1], t1[0] : t1[0] + 30] = (150, 110, 60)
    assert isinstance(MarkTracker._target(hidden, True), str)
    np.testing.assert_array_equal(_full_target([image, hidden], True), whole[0])
    np.testing.assert_array_equal(_full_target([hidden, image], True), whole[0])
    assert np.isnan(_full_target([hidden, hidden], True)).all()


def test_transfer_refuses_two_targets_on_the_line(world):
    images = [im.copy() for im in world.frames.first]
    cams = _true_cameras(world)
    px, size, _ = MarkTracker._target(images[0])
    # a second annulus on view 1's epipolar line, 60 px along it
    t1 = np.rint(world.project_true(1, np.asarray(world.config.hole_mm))[0]).astype(int)
    line = epipolar_line(cams[0], cams[1], cams[0].undistort(px))
    step = np.rint(60 * np.array([-line[1], line[0]])).astype(int)
    half = 28
    patch = images[1][t1[1] - half : t1[1] + half, t1[0] - half : t1[0] + half].copy()
    c = t1 + step
    images[1][c[1] - half : c[1] + half, c[0] - half : c[0] + half] = patch
    result = transfer(images, cams, 0, px, float(max(size)), GREEN_MARK)
    assert not result[1].found
    assert "ambiguous" in result[1].reason


def test_transfer_refuses_bad_input(world):
    cams = _true_cameras(world)
    images = world.frames.first
    with pytest.raises(ConfigError, match="marked_px"):
        transfer(images, cams, 0, np.array([np.nan, 3.0]), 20.0)
    with pytest.raises(ConfigError, match="marked"):
        transfer(images, cams, 5, np.array([10.0, 3.0]), 20.0)
    with pytest.raises(ConfigError, match="cameras"):
        transfer(images, cams[:2], 0, np.array([10.0, 3.0]), 20.0)
    with pytest.raises(ConfigError, match=r"epipolar\.band_px"):
        EpipolarConfig(band_px=0.0)


def test_find_tool_refuses_frames_without_motion(world):
    frames = [world.frames.first[0]] * 6
    why = find_tool(frames, np.zeros((6, 3)))
    assert isinstance(why, str) and "three independent moves" in why
    assert isinstance(find_tool(frames[:2], np.zeros((2, 3))), str)


def test_marking_config_is_checked():
    with pytest.raises(ConfigError, match=r"marking.target .*one of 'every-view', 'one-view'"):
        convert({"marking": {"target": "both"}}, DemoConfig)
    with pytest.raises(ConfigError, match=r"marking\.target_view"):
        convert({"marking": {"target_view": 3}}, DemoConfig)
    assert not MarkingConfig().surveys and MarkingConfig(tool="motion").surveys
    with pytest.raises(ConfigError, match=r"marking.centres"):
        convert({"marking": {"centres": "centroid"}}, DemoConfig)


def test_outline_centres_aim_at_the_ring_and_keep_the_goal():
    from msgspec.structs import replace

    from eyefuse.scene.mjcf import TARGET_MARK_CENTRE_MM
    from eyefuse.scene.procedure import _aim

    plain = DemoConfig()
    aim, proc = _aim(plain)
    assert proc is plain.procedure and np.allclose(aim, plain.scene.hole_mm)
    outline = replace(plain, marking=MarkingConfig(centres="outline"))
    aim, proc = _aim(outline)
    up = np.array([0.0, 0.0, TARGET_MARK_CENTRE_MM])  # task z points down
    np.testing.assert_allclose(aim, np.asarray(plain.scene.hole_mm) - up)
    goal = np.asarray(plain.scene.hole_mm) + np.asarray(plain.procedure.goal_offset_mm)
    np.testing.assert_allclose(aim + np.asarray(proc.goal_offset_mm), goal)


def test_default_marking_makes_no_survey(world):
    assert world.marking is None and SceneConfig().n_cameras == 3


def test_table4_options_reach_the_sweep(tmp_path, monkeypatch, capsys):
    from eyefuse.cli import main
    from eyefuse.experiments.paper import table4

    seen = {}

    def record(runs, seed, out, progress, pool, resume, base=None, eyefuse=True):
        seen.update(base=base, eyefuse=eyefuse)
        return table4.Report("", (), {})

    monkeypatch.setattr(table4, "run_table4", record)
    args = ["reproduce", "table4", "--runs", "1", "--out", str(tmp_path), "--no-progress"]
    assert main([*args, "--target", "one-view", "--tool", "motion", "--method", "selfcal"]) == 0
    assert seen["base"].marking == MarkingConfig(target="one-view", tool="motion")
    assert seen["eyefuse"] == "selfcal" and seen["base"].procedure.estimator == "kalman"
    assert main([*args, "--method", "selfcal", "--no-paper"]) == 0
    assert seen["eyefuse"] is False and seen["base"].procedure.estimator == "selfcal"
    assert seen["base"].procedure.calibration_moves and not seen["base"].marking.surveys
    assert main([*args, "--method", "selfcal", "--no-paper", "--centres", "outline"]) == 0
    assert seen["base"].marking == MarkingConfig(centres="outline")
    assert not seen["base"].marking.surveys  # a centre model needs no survey
    # another experiment does not take them
    assert (
        main(["reproduce", "table1", "--runs", "1", "--target", "one-view", "--out", str(tmp_path)])
        == 2
    )
    assert "only with table4" in capsys.readouterr().err
