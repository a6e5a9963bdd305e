"""Vision in the scene: marking and tracking against the true projection of the marks.

The true projection (`project_true`) is used here, in the test, and nowhere in the loop.
"""

import msgspec
import numpy as np
import pytest

from eyefuse.scene.config import SceneConfig
from eyefuse.scene.world import SceneWorld
from eyefuse.world import World

pytestmark = pytest.mark.scene


def _clean_config() -> SceneConfig:
    base = SceneConfig()
    cams = tuple(msgspec.structs.replace(c, k1=0.0, blur_sigma_px=0.0) for c in base.cameras)
    return msgspec.structs.replace(base, cameras=cams)


def test_scene_world_is_a_world(world):
    assert isinstance(world, World)
    obs = world.observe()
    assert obs.tool_px.shape == (1, 3, 2) and obs.valid.shape == (1, 3)
    assert obs.valid.all()


def test_tracking_follows_the_true_projection_sub_pixel():
    with SceneWorld(_clean_config(), np.random.default_rng(3)) as w:
        hole = np.asarray(w.config.hole_mm)
        first = w.observe()
        true0 = np.stack([w.project_true(j, w.tool_true_mm())[0] for j in range(3)])
        # the initial marking finds the ball's and the hole's image without a camera model
        np.testing.assert_array_less(np.abs(first.tool_px[0] - true0), 1.0)
        for j in range(3):
            np.testing.assert_array_less(
                np.abs(first.target_px[0, j] - w.project_true(j, hole)[0]), 0.6
            )
        errors = []
        for delta in ([15.0, 0, 0], [0, 12.5, 0], [0, 0, 17.3], [-20.0, -7.0, 9.0]):
            w.move(np.array([delta]), np.array([True]))
            obs = w.observe()
            assert obs.valid.all()
            true = np.stack([w.project_true(j, w.tool_true_mm())[0] for j in range(3)])
            # displacements from the first frame: the template keeps its offset
            errors.append((obs.tool_px[0] - first.tool_px[0]) - (true - true0))
        assert np.max(np.abs(errors)) < 0.5
        assert np.sqrt(np.mean(np.square(errors))) < 0.25


def test_same_seed_same_images():
    a = SceneWorld(SceneConfig(), np.random.default_rng(11))
    b = SceneWorld(SceneConfig(), np.random.default_rng(11))
    with a, b:
        for w in (a, b):
            w.move(np.array([[4.0, -3.0, 2.0]]), np.array([True]))
        oa, ob = a.observe(), b.observe()
        np.testing.assert_array_equal(oa.tool_px, ob.tool_px)
        np.testing.assert_array_equal(a.frames.last[1], b.frames.last[1])


def test_occluded_mark_makes_the_camera_invalid_not_a_wrong_match(world):
    """Hide the ball in camera 1 and paint a faint orange smudge of its shape nearby.

    A tracker that trusted correlation alone would lock onto the smudge (normalised
    correlation ignores amplitude); ours must report the camera invalid, keep the other
    cameras, and come back once the ball is visible again.
    """
    rig = world.rig
    render = rig.render
    j_bad = 1
    p = world.project_true(j_bad, world.tool_true_mm())[0]

    def occluding(data, j, rng):
        image = render(data, j, rng)
        if j != j_bad:
            return image
        u, v = int(p[0]), int(p[1])
        patch = image[v - 12 : v + 13, u - 12 : u + 13].copy()
        background = image[v - 12 : v + 13, u + 40 : u + 65].copy()
        image[v - 12 : v + 13, u - 12 : u + 13] = background  # the ball is hidden
        smudge = (0.35 * patch.astype(float) + 0.65 * background.astype(float)).astype(np.uint8)
        image[v + 20 : v + 45, u - 30 : u - 5] = smudge  # a faint look-alike
        return image

    before = world.observe()
    rig.render = occluding
    try:
        obs = world.observe()
    finally:
        rig.render = render
    assert not obs.valid[0, j_bad]
    assert np.all(np.isnan(obs.tool_px[0, j_bad]))
    assert obs.valid[0, [0, 2]].all()
    np.testing.assert_allclose(obs.tool_px[0, [0, 2]], before.tool_px[0, [0, 2]], atol=0.3)
    again = world.observe()
    assert again.valid.all()
    np.testing.assert_allclose(again.tool_px, before.tool_px, atol=0.3)


def test_marking_in_distorted_and_blurred_views_matches_the_true_projection():
    """The default views (noise, k1 = 0.25 in camera 1, blur in camera 2): the marking,
    with no camera model, lands on the true (distorted) image of the ball and the hole."""
    with SceneWorld(SceneConfig(), np.random.default_rng(5)) as w:
        hole = np.asarray(w.config.hole_mm)
        for j, (tool, target) in enumerate(w.trackers):
            assert tool is not None and target is not None
            ball = w.project_true(j, w.tool_true_mm())[0]
            np.testing.assert_array_less(np.abs(tool.position_px - ball), 0.4)
            np.testing.assert_array_less(
                np.abs(target.position_px - w.project_true(j, hole)[0]), 0.7
            )


def test_six_cameras_with_distortion_and_blur_all_see_both_marks():
    from eyefuse.scene.config import CameraConfig

    cams = (
        CameraConfig(azimuth_deg=-35.0, elevation_deg=35.0, roll_deg=4.0),
        CameraConfig(azimuth_deg=55.0, elevation_deg=42.0, distance_mm=1450.0, k1=0.25),
        CameraConfig(azimuth_deg=-110.0, elevation_deg=50.0, blur_sigma_px=1.5),
        CameraConfig(azimuth_deg=10.0, elevation_deg=25.0, distance_mm=1600.0, roll_deg=-8.0),
        CameraConfig(azimuth_deg=-70.0, elevation_deg=60.0, distance_mm=1400.0, k1=-0.15),
        CameraConfig(
            azimuth_deg=90.0, elevation_deg=30.0, blur_sigma_px=2.5, width=800, height=600
        ),
    )
    with SceneWorld(
        msgspec.structs.replace(SceneConfig(), cameras=cams), np.random.default_rng(2)
    ) as w:
        w.move(np.array([[-20.0, 10.0, 15.0]]), np.array([True]))
        obs = w.observe()
        assert obs.tool_px.shape == (1, 6, 2)
        assert obs.valid.all()
        for j in range(6):
            true = w.project_true(j, w.tool_true_mm())[0]
            np.testing.assert_array_less(np.abs(obs.tool_px[0, j] - true), 1.5)  # blur 2.5 px


def test_a_half_hidden_target_is_marked_only_once_it_is_in_full_view(monkeypatch):
    """Something covers part of the annulus in camera 1's first two frames: the camera is
    left unmarked (and invalid) instead of getting a template with the occluder in it."""
    from eyefuse.scene.cameras import CameraRig

    render = CameraRig.render
    calls = {"n": 0}

    def covered(self, data, j, rng):
        image = render(self, data, j, rng)
        if j == 1:
            calls["n"] += 1
            if calls["n"] <= 2:
                hole = w_holder["hole_px"]
                u, v = int(hole[0]), int(hole[1])
                image[v - 25 : v + 25, u - 30 : u - 8] = (40, 60, 160)  # a blue box in front
        return image

    cfg = SceneConfig()
    probe = SceneWorld(cfg, np.random.default_rng(1))
    w_holder = {"hole_px": probe.project_true(1, np.asarray(cfg.hole_mm))[0]}
    probe.close()
    monkeypatch.setattr(CameraRig, "render", covered)
    with SceneWorld(cfg, np.random.default_rng(1)) as w:
        assert w.marked_at[1] is None and w.marked_at[0] == 0 and w.marked_at[2] == 0
        first = w.observe()  # still covered: camera 1 invalid, the others fine
        assert not first.valid[0, 1] and first.valid[0, [0, 2]].all()
        w.observe()  # in full view: marked now, counts from the next frame
        assert w.marked_at[1] == 2
        third = w.observe()
        assert third.valid.all()
        hole = w.project_true(1, np.asarray(cfg.hole_mm))[0]
        np.testing.assert_array_less(np.abs(third.target_px[0, 1] - hole), 0.7)


def test_cameras_that_see_no_marks_are_refused_with_what_to_move():
    from eyefuse.scene.world import MarkingError

    cfg = msgspec.structs.replace(SceneConfig(), lookat_mm=(900.0, -900.0, 0.0))
    with pytest.raises(MarkingError, match=r"camera 0: the tool mark is not .*move the cameras"):
        SceneWorld(cfg, np.random.default_rng(0))


@pytest.mark.parametrize("seed", [0, 11, 2**40])
def test_camera_j_noise_is_the_scene_worlds_spawned_generator(seed):
    from eyefuse.scene.cameras import camera_noise

    spawned = np.random.default_rng(seed).spawn(4)
    for j in range(4):
        np.testing.assert_array_equal(camera_noise(seed, j).random(8), spawned[j].random(8))
    assert not np.array_equal(camera_noise(seed, 0).random(8), camera_noise(seed, 1).random(8))


def test_outline_centres_land_on_the_ball_and_the_ring_in_every_view():
    """With `marking.centres = "outline"` (vision.centres) the tracked points are the true
    images themselves, not displacements from a marking that is off: the ball's centre,
    and the ring's (TARGET_MARK_CENTRE_MM above the hole), in the sharp, the distorted
    and the blurred default views, from the start to the goal."""
    from eyefuse.scene.config import MarkingConfig
    from eyefuse.scene.mjcf import TARGET_MARK_CENTRE_MM

    config = SceneConfig()
    ring = np.asarray(config.hole_mm) - np.array([0.0, 0.0, TARGET_MARK_CENTRE_MM])
    goal = np.asarray(config.hole_mm) + np.array([0.0, 0.0, -50.0])
    marking = MarkingConfig(centres="outline")
    with SceneWorld(config, np.random.default_rng(5), marking=marking) as w:
        tool, target = [], []
        for f in (0.25, 0.5, 0.75, 1.0, 1.0, 1.0):
            aim = w.tool_true_mm() + f * (goal - w.tool_true_mm())
            if f == 1.0:
                aim = aim + np.random.default_rng(len(tool)).uniform(-6, 6, 3)
            for _ in range(4):  # in pieces the tracker follows
                w.move((aim - w.tool_true_mm())[None] / 2, np.array([True]))
            obs = w.observe()
            assert obs.valid.all()
            m = w.tool_true_mm()
            tool.append([obs.tool_px[0, j] - w.project_true(j, m)[0] for j in range(3)])
            target.append([obs.target_px[0, j] - w.project_true(j, ring)[0] for j in range(3)])
        tool_err = np.linalg.norm(tool, axis=2)
        target_err = np.linalg.norm(target, axis=2)
        assert all(m.outline_frames[0] >= 5 for m in w.marks)  # the coverage model in use
        # measured: tool 0.03-0.40 px (the largest in the blurred view near the goal),
        # target 0.02-0.17 px; the enclosing circles err 0.3-0.7 px on the target
        assert tool_err.max() < 0.5 and np.sqrt(np.mean(tool_err**2)) < 0.25
        assert target_err.max() < 0.3
