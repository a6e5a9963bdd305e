"""The orientation bounds: calibrated (bounds.pose_information, orientation_bound) and
affine (orientation_affine_bound)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyefuse.baselines.calibrated import CameraRig
from eyefuse.bounds import (
    affine_bound,
    mean_distance,
    orientation_affine_bound,
    orientation_bound,
    pose_information,
)
from eyefuse.core.orientation.contrasts import contrasts, helmert
from eyefuse.errors import ConfigError
from eyefuse.sim import random_cameras


def _images(cameras, origin, R, local, params):
    """All points' images (J·K·2,) of a mark perturbed by (δx mm, δω rad, base frame)."""
    turn = Rotation.from_rotvec(params[3:]).as_matrix()
    points = origin + params[:3] + (turn @ R @ local.T).T
    return np.concatenate([c.project(points)[0].ravel() for c in cameras])


def test_pose_information_matches_finite_differences():
    rng = np.random.default_rng(4)
    cameras = random_cameras(3, rng=rng)
    origin = rng.normal(size=3) * 30
    R = Rotation.random(random_state=1).as_matrix()
    local = np.vstack([np.zeros(3), 100 * np.eye(3)])
    G = np.empty((3 * 4 * 2, 6))
    h = 1e-6
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        G[:, i] = (
            _images(cameras, origin, R, local, e) - _images(cameras, origin, R, local, -e)
        ) / (2 * h)
    brute = G.T @ G
    lever = (R @ local.T).T
    _, A = CameraRig(cameras).project(origin + lever)  # (K, J, 2, 3)
    info = pose_information(A.swapaxes(0, 1)[None], lever[None])[0]
    np.testing.assert_allclose(info, brute, rtol=1e-5, atol=1e-6 * np.abs(brute).max())


def test_bound_falls_with_frames_and_is_attained_by_averaging_a_static_mark():
    """Target only (a static mark, n frames, known cameras): the ML estimate averages the
    frames, and its rotation error matches the bound's target term (Monte Carlo)."""
    rng = np.random.default_rng(7)
    cameras = random_cameras(2, rng=rng)
    local = np.vstack([np.zeros(3), 100 * np.eye(3)])
    lever = local
    _, A = CameraRig(cameras).project(lever)
    info = pose_information(A.swapaxes(0, 1)[None], lever[None])  # (1, 6, 6)
    tool = np.repeat(info[:, None] * 1e12, 60, axis=1)  # a tool known exactly
    ns = np.array([5.0, 20.0, 50.0])
    cov = orientation_bound(tool, info, ns, noise_px=2.0)
    angle = mean_distance(cov)[0]
    assert angle[0] > angle[1] > angle[2]
    np.testing.assert_allclose(angle[0] / angle[2], np.sqrt(10.0), rtol=1e-6)
    # Gauss-Newton (linearised, exact here up to second order) on n = 20 noisy frames
    # the gradient of every point's image, built independently of pose_information
    arms = np.stack([np.cross(np.eye(3), arm).T for arm in lever])  # −[l]×, (K, 3, 3)
    basis = np.concatenate([np.broadcast_to(np.eye(3), (4, 3, 3)), arms], axis=-1)
    G = np.einsum("jkui,kil->jkul", A.swapaxes(0, 1), basis).reshape(-1, 6)
    errors = []
    for _ in range(400):
        y = rng.normal(0, 2.0, (20, G.shape[0])).mean(axis=0)
        theta = np.linalg.lstsq(G, y, rcond=None)[0]
        errors.append(np.rad2deg(np.linalg.norm(theta[3:])))
    mc = float(np.mean(errors))
    assert abs(mc / angle[1] - 1) < 0.08  # 400 draws: about 2.5 % standard error


def _contrast_images(cameras, origin, R, local, turn_deg):
    """(J·(K − 1)·2,) the contrasts of a mark turned by `turn_deg` (base frame, deg)."""
    turned = Rotation.from_rotvec(np.deg2rad(turn_deg)).as_matrix() @ R
    points = origin + (turned @ local.T).T
    px = np.stack([c.project(points)[0] for c in cameras])[None]  # (1, J, K, 2)
    c, ok = contrasts(px, np.ones(px.shape[:3], dtype=bool))
    assert ok.all()
    return c.ravel()


def test_affine_orientation_bound_is_the_affine_bound_of_the_contrast_rows():
    """Its rows are the contrasts' Jacobians per degree of turn (finite differences of the
    true pinhole images), and with them it is `affine_bound` (itself checked against a
    brute-force Fisher matrix in tests/estimators/test_bounds.py)."""
    rng = np.random.default_rng(5)
    cameras = random_cameras(2, rng=rng)
    origin = rng.normal(size=3) * 30
    R = Rotation.random(random_state=3).as_matrix()
    local = np.vstack([np.zeros(3), 100 * np.eye(3)])
    h = 1e-4  # deg
    rows = np.stack(
        [
            (
                _contrast_images(cameras, origin, R, local, h * e)
                - _contrast_images(cameras, origin, R, local, -h * e)
            )
            / (2 * h)
            for e in np.eye(3)
        ],
        axis=-1,
    )  # (J·(K − 1)·2, 3) px/deg
    lever = (R @ local.T).T
    _, A = CameraRig(cameras).project(origin + lever)  # (K, J, 2, 3)
    tests = rng.normal(size=(1, 16, 3)) * 20
    turns = rng.normal(size=(1, 30, 3)) * 3
    A = A.swapaxes(0, 1)[None]
    got = orientation_affine_bound(A, lever[None], helmert(4), tests, turns, 2.0)
    want = affine_bound(rows.reshape(1, -1, 2, 3), tests, turns, 2.0)
    np.testing.assert_allclose(got, want, rtol=2e-4)
    assert np.all(np.diff(np.trace(got[0], axis1=-2, axis2=-1)) < 0)  # more frames, less


def test_affine_orientation_bound_wants_white_contrasts():
    """Differences to point 0 are correlated (σ²(I + 11ᵀ)): the bound would be wrong."""
    differences = np.hstack([-np.ones((3, 1)), np.eye(3)])
    with pytest.raises(ConfigError, match="contrast"):
        orientation_affine_bound(
            np.zeros((1, 2, 4, 2, 3)), np.zeros((1, 4, 3)), differences,
            np.zeros((1, 4, 3)), np.zeros((1, 5, 3)), 1.0,
        )  # fmt: skip


class _AffineTurnWorld:
    """The affine model of the bound as a world: contrast rows exactly b + r·ω, ω the
    tool's body rotation vector relative to the target (deg), moved by the commanded
    turns (what the orientation stage sees when a turn's image has no curvature)."""

    repeatability_mm = 0.01

    def __init__(self, rows, goal, turn, noise, rng):
        self.rows, self.goal, self.turn, self.noise, self.rng = rows, goal, turn, noise, rng
        self.turned = np.zeros_like(turn)

    n_runs = property(lambda self: self.rows.shape[0])
    n_cameras = property(lambda self: self.rows.shape[1])

    def observe(self):
        from eyefuse.world import Observation

        tool = self.goal + np.einsum("bmui,bi->bmu", self.rows, self.turn)
        seen = np.ones(tool.shape[:2], dtype=bool)
        noisy = lambda x: x + self.rng.normal(0.0, self.noise, x.shape)  # noqa: E731
        return Observation(noisy(tool), noisy(self.goal), seen, seen)

    def move(self, delta, active):
        step = np.where(active[:, None], delta, 0.0)
        self.turn, self.turned = self.turn + step, self.turned + step

    def position_mm(self):
        return self.turned.copy()


def test_km_rls_comes_near_the_affine_bound_where_the_model_is_exact():
    """Contrasts exactly affine in the turn (the study's cameras, marks and start poses,
    σ = √5 px): km-rls (κ = 0) ends within a few per cent of the affine orientation bound
    along the nominal approach, as the position's km-rls does in its affine world; the
    bound is neither loose nor beaten."""
    from eyefuse.core.estimators.rls import KnownMotionRLS, RLSSettings
    from eyefuse.experiments.beyond.orientation_runs import SETTINGS, marks
    from eyefuse.servo import servo
    from eyefuse.servo.pose import orientation_config
    from eyefuse.sim import paper_cameras
    from eyefuse.sim.pose import sample_pose_scenario

    rng = np.random.default_rng(11)
    B, sigma, theta, s = 300, np.sqrt(5.0), 20.0, SETTINGS["gain"]
    scenario = sample_pose_scenario(B, rng, rotation_error_deg=30.0)
    goal = scenario.target_rotation.as_matrix()
    lever = np.einsum("bij,kj->bki", goal, marks().target_mm)
    rig = CameraRig(paper_cameras(2, distance_mm=SETTINGS["camera_distance_mm"]))
    px, A = rig.project((scenario.target[:, None] + lever).reshape(-1, 3))
    A = A.reshape(B, 4, 2, 2, 3).swapaxes(1, 2)
    px = px.reshape(B, 4, 2, 2).swapaxes(1, 2)
    rows = np.einsum("bjkui,bkil->bjkul", A, -np.cross(np.eye(3), lever[..., None, :]))
    rows = np.einsum("ik,bjkul,blm->bjium", helmert(4), rows, goal) * np.pi / 180  # body
    rows = rows.reshape(B, -1, 2, 3)
    target = np.einsum("ik,bjku->bjiu", helmert(4), px).reshape(B, -1, 2)
    start = (scenario.target_rotation.inv() * scenario.start_rotation).as_rotvec(degrees=True)
    world = _AffineTurnWorld(rows, target, start.copy(), sigma, rng)
    estimator = KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0))
    servo(world, estimator, orientation_config(theta, s, frames_per_pose=4))
    error = np.linalg.norm(world.turn, axis=1).mean()
    poses = start[:, None] + np.vstack([np.zeros(3), np.cumsum(theta * np.eye(3), 0)])[None]
    tests = np.repeat(poses, 4, axis=1)
    path = poses[:, -1:] * ((1 - s) ** np.arange(50))[None, :, None]
    bound = mean_distance(affine_bound(rows, tests, path, sigma)[:, -1]).mean()
    assert 0.95 < error / bound < 1.10, error / bound
