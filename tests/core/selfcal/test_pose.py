"""The target's pose from self-calibrated cameras and the goal images (core/selfcal/pose.py):
synthetic pinhole cameras with lens distortion, the tool's marks at known poses."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyefuse.core.selfcal import CalibrationSettings, calibrate
from eyefuse.core.selfcal.pose import (
    MAX_RIGID_RMS_MM,
    calibrate_from_poses,
    fit_frame,
    goal_images,
    mark_points_mm,
    noise_rms_mm,
    target_pose,
    triangulate,
)
from eyefuse.errors import ConfigError, MeasurementError
from eyefuse.sim.camera import PinholeCamera, look_at

LAYOUT = np.array([[0.0, 0.0, 0.0], [80.0, 0.0, 0.0], [-40.0, 69.282, 0.0]])
"""The keyed scene's marks: the tool point and two balls 80 mm out, 120° apart."""
OFFSET = np.array([0.0, 0.0, -95.0])
PRINCIPAL = (320.0, 240.0)


def cameras(k1: tuple[float, float, float] = (0.0, -0.2, 0.0)) -> list[PinholeCamera]:
    """Three cameras 1.5 m from the origin, the second with barrel distortion."""
    out = []
    for azimuth, elevation, k in zip((-60.0, 55.0, 170.0), (40.0, 42.0, 50.0), k1, strict=True):
        a, e = np.deg2rad(azimuth), np.deg2rad(elevation)
        centre = 1500.0 * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
        out.append(
            PinholeCamera(look_at(centre, np.zeros(3)), centre, k1=k, principal_px=PRINCIPAL)
        )
    return out


def scene(seed: int, frames: int = 40, noise_px: float = 0.0):
    """A target frame (turned, tilted) and the tool's marks at `frames` poses about the
    goal pose (±40 mm, turns up to 20°, as the servo's test moves and turns spread them),
    seen by `cameras()`, the tool's images with Gaussian pixel noise (the target's exact:
    what is tested is the calibration, not a triangulation of noisy pixels)."""
    rng = np.random.default_rng(seed)
    R_g = Rotation.from_euler("zx", [rng.uniform(-45, 45), rng.uniform(0, 15)], degrees=True)
    R_g = R_g.as_matrix()
    g0 = rng.uniform(-30, 30, 3)
    goal = g0 + R_g @ OFFSET
    positions = goal + rng.uniform(-40, 40, (frames, 3))
    turns = Rotation.from_rotvec(np.deg2rad(rng.uniform(-20, 20, (frames, 3)))).as_matrix()
    rotations = R_g @ turns
    points = mark_points_mm(positions, rotations, LAYOUT)
    cams = cameras()
    tool_px = np.stack([c.project(points)[0] for c in cams], axis=1)  # (T, J, K, 2)
    tool_px += rng.normal(0.0, noise_px, tool_px.shape)
    target = g0 + LAYOUT @ R_g.T
    target_px = np.stack([c.project(target)[0] for c in cams])  # (J, K, 2)
    return cams, points, tool_px, target_px, g0, R_g


def angle_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.rad2deg(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1.0, 1.0))))


@pytest.mark.parametrize(("seed", "noise_px"), [(1, 0.0), (2, 0.0), (3, 0.1), (4, 0.1)])
def test_goal_images_are_the_true_projections(seed: int, noise_px: float) -> None:
    cams, points, tool_px, target_px, g0, R_g = scene(seed, noise_px=noise_px)
    ok = np.ones(tool_px.shape[:3], dtype=bool)
    calibrations = calibrate_from_poses(points, tool_px, ok, centres_px=np.array([PRINCIPAL] * 3))
    assert all(c.determined for c in calibrations), [c.reason for c in calibrations]
    pose = target_pose(calibrations, target_px, np.ones((3, 3), dtype=bool), LAYOUT)
    # the model's distortion is the simulator's (k on normalised radii about the centre;
    # the DLT's focal length, the radius unit, is a few px off: k2 takes up the rest)
    model = pose.models[1]
    assert model is not None
    assert abs(model.k[0] - (-0.2)) < (0.005 if noise_px == 0 else 0.15)
    # noise-free exact; at 0.1 px (8 seeds) the worst was 0.11 mm, 0.065°, 0.08 px
    tol = (
        {"mm": 1e-3, "deg": 1e-3, "px": 1e-3}
        if noise_px == 0
        else {"mm": 0.3, "deg": 0.2, "px": 0.25}
    )
    np.testing.assert_allclose(pose.origin_mm, g0, atol=tol["mm"])
    assert angle_deg(pose.rotation, R_g) < tol["deg"]
    assert pose.rigid_rms_mm < tol["mm"]
    at = g0 + R_g @ OFFSET  # the goal pose: the tool's frame on the target's, Δc back
    px, known = goal_images(pose.models, at, pose.rotation, LAYOUT)
    assert known.all()
    truth = np.stack([c.project(at + LAYOUT @ R_g.T)[0] for c in cams])
    assert np.abs(px - truth).max() < tol["px"]


def test_the_fit_rms_expected_from_the_noise_is_what_noisy_pixels_give() -> None:
    """`noise_rms_mm` against a Monte Carlo: the target's pixels with Gaussian noise σ,
    triangulated and fitted 300 times; the rms fit's root mean square is the predicted
    one (within 10 %; the predicted is a linearisation, the sample's own error ~4 %)."""
    _, points, tool_px, target_px, _, _ = scene(6)
    ok = np.ones(tool_px.shape[:3], dtype=bool)
    calibrations = calibrate_from_poses(points, tool_px, ok, centres_px=np.array([PRINCIPAL] * 3))
    seen = np.ones((3, 3), dtype=bool)
    pose = target_pose(calibrations, target_px, seen, LAYOUT)
    sigma = 0.5
    predicted = noise_rms_mm(pose.models, [sigma] * 3, pose.points_mm, seen)
    rng = np.random.default_rng(7)
    rms = []
    for _ in range(300):
        px = target_px + rng.normal(0.0, sigma, target_px.shape)
        X = np.stack([triangulate(pose.models, px[:, k], seen[:, k]) for k in range(3)])
        rms.append(fit_frame(X, LAYOUT)[2])
    assert predicted > 0
    assert abs(float(np.sqrt(np.mean(np.square(rms)))) / predicted - 1) < 0.1
    # the pose reports it from the calibrations' own noise estimates
    noise = [c.noise_px for c in calibrations]
    assert pose.noise_rms_mm == pytest.approx(
        noise_rms_mm(pose.models, noise, pose.points_mm, seen)
    )


def test_the_distortion_left_out_costs_the_lens_camera_its_goal() -> None:
    """The model must carry the lens: a pinhole fit (k fixed near 0 by a tight prior) of
    the distorted camera puts its goal images visibly off, the others' not."""

    cams, points, tool_px, _, g0, R_g = scene(5)
    ok = np.ones(tool_px.shape[:3], dtype=bool)
    centres = np.array([PRINCIPAL] * 3)
    at = g0 + R_g @ OFFSET
    truth = np.stack([c.project(at + LAYOUT @ R_g.T)[0] for c in cams])
    errors = []
    for settings in (None, CalibrationSettings(k_prior=1e-6)):
        cal = calibrate_from_poses(points, tool_px, ok, settings, centres)
        models = [c.model for c in cal]
        px, _ = goal_images(models, at, R_g, LAYOUT)
        errors.append(np.abs(px - truth).max(axis=(1, 2)))
    with_k, pinhole = errors
    assert with_k.max() < 0.01
    assert pinhole[1] > 10 * with_k.max()


def test_fit_frame_recovers_a_rigid_motion_and_reports_its_rms() -> None:
    rng = np.random.default_rng(7)
    R = Rotation.random(random_state=7).as_matrix()
    origin = rng.uniform(-100, 100, 3)
    points = origin + LAYOUT @ R.T
    o, R_fit, rms = fit_frame(points, LAYOUT)
    np.testing.assert_allclose(o, origin, atol=1e-9)
    np.testing.assert_allclose(R_fit, R, atol=1e-12)
    assert rms < 1e-9
    moved = points.copy()
    moved[1] += 3.0 * R[:, 0]  # point 1 3 mm further out: no rigid motion fits that
    assert fit_frame(moved, LAYOUT)[2] > 0.5


@pytest.mark.parametrize(
    ("points", "layout", "message"),
    [
        (LAYOUT[:2], LAYOUT[:2], "K >= 3"),
        (LAYOUT, LAYOUT[:2], "the same"),
        (
            np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]),
            np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]]),
            "collinear",
        ),
        (np.where(np.eye(3, dtype=bool), np.nan, LAYOUT), LAYOUT, "non-finite"),
    ],
)
def test_fit_frame_refuses_what_fixes_no_frame(points, layout, message) -> None:
    with pytest.raises(MeasurementError, match=message):
        fit_frame(points, layout)


def test_too_few_frames_calibrate_no_camera_and_say_so() -> None:
    _, points, tool_px, target_px, _, _ = scene(8, frames=2)  # 6 points a camera
    calibrations = calibrate_from_poses(points, tool_px, np.ones(tool_px.shape[:3], dtype=bool))
    assert not any(c.determined for c in calibrations)
    with pytest.raises(MeasurementError, match="0 calibrated cameras, need 2"):
        target_pose(calibrations, target_px, np.ones((3, 3), dtype=bool), LAYOUT)


def test_a_camera_that_did_not_calibrate_drops_out_of_the_goal_images() -> None:
    _, points, tool_px, target_px, g0, R_g = scene(9)
    ok = np.ones(tool_px.shape[:3], dtype=bool)
    ok[:, 2] = False  # camera 2 never saw the tool
    calibrations = calibrate_from_poses(points, tool_px, ok)
    assert [c.determined for c in calibrations] == [True, True, False]
    pose = target_pose(calibrations, target_px, np.ones((3, 3), dtype=bool), LAYOUT)
    assert pose.models[2] is None
    px, known = goal_images(pose.models, g0 + R_g @ OFFSET, pose.rotation, LAYOUT)
    assert known[:2].all() and not known[2].any() and np.isnan(px[2]).all()


def test_a_target_point_seen_once_is_not_triangulated() -> None:
    _, points, tool_px, target_px, _, _ = scene(10)
    calibrations = calibrate_from_poses(points, tool_px, np.ones(tool_px.shape[:3], dtype=bool))
    seen = np.ones((3, 3), dtype=bool)
    seen[1:, 2] = False  # point 2 only in camera 0
    models = [c.model for c in calibrations]
    assert np.isnan(triangulate(models, target_px[:, 2], seen[:, 2])).all()
    with pytest.raises(MeasurementError, match=r"target points \[2\] not triangulated"):
        target_pose(calibrations, target_px, seen, LAYOUT)


def test_a_mistracked_target_point_is_refused() -> None:
    _, points, tool_px, target_px, _, _ = scene(11)
    calibrations = calibrate_from_poses(points, tool_px, np.ones(tool_px.shape[:3], dtype=bool))
    wrong = target_px.copy()
    wrong[:, 1] += 25.0  # point 1 mistracked alike in every camera: 20-30 mm off its place
    with pytest.raises(MeasurementError, match=f"> {MAX_RIGID_RMS_MM} mm"):
        target_pose(calibrations, wrong, np.ones((3, 3), dtype=bool), LAYOUT)


def test_shapes_that_do_not_match_are_refused_by_name() -> None:
    _, points, tool_px, target_px, _, _ = scene(12, frames=10)
    ok = np.ones(tool_px.shape[:3], dtype=bool)
    with pytest.raises(MeasurementError, match="expected"):
        calibrate_from_poses(points[:, :2], tool_px, ok)
    with pytest.raises(MeasurementError, match="centres_px"):
        calibrate_from_poses(points, tool_px, ok, centres_px=np.zeros((2, 2)))
    with pytest.raises(ConfigError, match="centre_px"):
        calibrate(points.reshape(-1, 3), tool_px[:, 0].reshape(-1, 2), centre_px=[np.nan, 1.0])
    with pytest.raises(MeasurementError, match="expected"):
        mark_points_mm(np.zeros((4, 3)), np.zeros((3, 3, 3)), LAYOUT)
    calibrations = calibrate_from_poses(points, tool_px, ok)
    with pytest.raises(MeasurementError, match="expected J"):
        target_pose(calibrations[:2], target_px, np.ones((3, 3), dtype=bool), LAYOUT)
    with pytest.raises(MeasurementError, match="layout"):
        target_pose(calibrations, target_px, np.ones((3, 3), dtype=bool), LAYOUT[:, :2])
    with pytest.raises(MeasurementError, match="expected"):
        goal_images([c.model for c in calibrations], np.zeros(2), np.eye(3), LAYOUT)
