"""The baselines against their defining equations."""

import numpy as np
import pytest

from _linear_cases import D, linear_case, start
from eyefuse.baselines import (
    BroydenBaseline,
    BroydenSettings,
    CalibratedTriangulation,
    KalmanJacobianBaseline,
    KalmanJacobianSettings,
)
from eyefuse.baselines.calibrated import CameraRig, _linear, triangulate
from eyefuse.errors import ConfigError
from eyefuse.sim import PinholeCamera, paper_cameras, random_cameras


def _two_frames(est, case):
    start(est, case.H, D)
    est.update(case.frames[0])
    est.update(case.frames[1])


def test_broyden_update_is_the_secant_condition(rng):
    """α = 1: after the update Ĵ reproduces the observed step exactly (Ĵ Δm = Δf)."""
    case = linear_case(rng, noise=1.0, test_noise=5.0)
    est = BroydenBaseline(BroydenSettings(alpha=1.0, min_move_mm=0.0))
    _two_frames(est, case)
    step = (case.frames[1].tool_px - case.frames[0].tool_px).reshape(len(case.e), -1)
    np.testing.assert_allclose(
        np.einsum("bri,bi->br", est.jacobian, case.moves[1]), step, atol=1e-9
    )
    # and it changed Ĵ only along Δm: directions orthogonal to the move are untouched
    before = case.H @ np.linalg.inv(D)
    ortho = np.cross(case.moves[1], np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(
        np.einsum("bri,bi->br", est.jacobian - before, ortho), 0.0, atol=1e-9
    )


def test_kf_jacobian_matches_a_textbook_kalman_step(rng):
    case = linear_case(rng, noise=1.0, test_noise=5.0)
    s = KalmanJacobianSettings(p0=0.02, q=1e-4, r=3.0)
    est = KalmanJacobianBaseline(s)
    _two_frames(est, case)
    dm = case.moves[1]
    step = (case.frames[1].tool_px - case.frames[0].tool_px).reshape(len(case.e), -1)
    J0 = case.H @ np.linalg.inv(D)
    for i in range(len(dm)):
        P = np.eye(3) * (s.p0 + s.q)
        for row in range(J0.shape[1]):
            Hm = dm[i][None, :]
            K = P @ Hm.T / (Hm @ P @ Hm.T + s.r)
            expected = J0[i, row] + (K * (step[i, row] - Hm @ J0[i, row])).ravel()
            np.testing.assert_allclose(est.jacobian[i, row], expected, atol=1e-10)
            np.testing.assert_allclose(est.P[i, row], (np.eye(3) - K @ Hm) @ P, atol=1e-12)


@pytest.mark.parametrize(
    "cameras", [paper_cameras(2), random_cameras(4, rng=np.random.default_rng(2))]
)
def test_triangulation_is_exact_without_noise(rng, cameras):
    rig = CameraRig(cameras)
    X = rng.uniform(-300, 300, (50, 3))
    px, _ = rig.project(X)
    for start_mm in (None, X + 30.0):
        X_hat, info = triangulate(rig, px, np.ones((50, len(cameras))), start_mm=start_mm)
        np.testing.assert_allclose(X_hat, X, atol=1e-6)
    assert np.all(np.linalg.eigvalsh(info) > 0)


def test_rig_jacobian_is_the_camera_affine_at(rng):
    cameras = paper_cameras(3)
    X = rng.uniform(-200, 200, (5, 3))
    _, A = CameraRig(cameras).project(X)
    for b in range(5):
        for j, cam in enumerate(cameras):
            np.testing.assert_allclose(A[b, j], cam.affine_at(X[b]), rtol=1e-10)


def test_calibrated_refuses_distorted_cameras():
    cam = paper_cameras(2)[0]
    bent = PinholeCamera(cam.rotation, cam.centre_mm, k1=0.1)
    with pytest.raises(ConfigError, match="k1"):
        CalibratedTriangulation([cam, bent])


def test_bad_baseline_settings_are_refused():
    with pytest.raises(ConfigError, match="alpha"):
        BroydenSettings(alpha=0.0)
    with pytest.raises(ConfigError, match=r"kf_jacobian\.q"):
        KalmanJacobianSettings(q=-1.0)


def test_linear_triangulation_is_well_conditioned_under_noise(rng):
    """The unscaled DLT gave metres-off points for about one noisy frame in a thousand."""
    for seed in range(5):
        cameras = random_cameras(2, rng=np.random.default_rng(seed))
        rig = CameraRig(cameras)
        X = rng.uniform(-400, 400, (4000, 3))
        px, _ = rig.project(X)
        noisy = px + rng.normal(0, 5.0, px.shape)
        X_hat = _linear(rig, noisy, np.ones((4000, 2)))
        assert np.abs(X_hat - X).max() < 100.0


def test_the_oracles_gauss_newton_step_never_raises_on_a_singular_or_broken_system():
    from eyefuse.baselines import calibrated

    N = np.zeros((3, 3, 3))
    N[0] = 2.0 * np.eye(3)
    N[2] = np.nan  # run 1: singular (a camera of weight 0), run 2: garbage
    step = calibrated._solve(N, np.ones((3, 3)))
    np.testing.assert_allclose(step, [[0.5] * 3, [0.0] * 3, [0.0] * 3])


def _oracle_runs(B: int, poses: bool, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """The accumulating oracle on B runs of one geometry (two cameras 30° apart at 1 m,
    σ = 2 px): with `poses`, the tool first seen alone at 10 poses (`test_poses`), then
    12 frames of tool and target, the tool 85 mm from the target, then 1.2 mm for eleven.
    Returns p̂ − p (B, 3) after the last frame and the calibrated bound's covariance
    (3, 3) for the same frames."""
    from eyefuse.bounds import calibrated_bound
    from eyefuse.core.estimators import Frame
    from eyefuse.experiments.beyond.selfcal import arc_cameras

    cams = arc_cameras(2, 1000.0, 30.0)
    rig, noise, rng = CameraRig(cams), 2.0, np.random.default_rng(seed)
    target = np.array([10.0, -20.0, 5.0])
    poses_mm = rng.uniform(-60, 60, (10, 3)) + np.array([120.0, 0.0, 40.0])  # from the target
    approach = np.array([[80.0, 0, 30.0]] + [[1.0, 0.5, -0.5]] * 11)  # each frame's m - g
    est = CalibratedTriangulation(cams)
    est.reset(B, 2)
    est.new_test_moves(np.zeros((B, 4, 3)), 50 * np.eye(3), np.zeros((B, 3)), np.zeros((B, 2, 2)))

    def seen(X: np.ndarray) -> np.ndarray:
        px, _ = rig.project(np.broadcast_to(X, (B, 3)))
        return px + rng.normal(0, noise, px.shape)

    if poses:  # relative to where the first frame is taken
        offsets = np.stack([np.broadcast_to(q - approach[0], (B, 3)) for q in poses_mm])
        est.test_poses(offsets, np.stack([seen(target + q) for q in poses_mm]),
                       np.ones((10, B, 2), bool))  # fmt: skip
    for k, a in enumerate(approach):
        moved = np.broadcast_to(a - approach[max(k - 1, 0)], (B, 3))
        frame = Frame(np.zeros((B, 4)), seen(target + a), seen(target), np.ones((B, 2)), moved)
        estimate = est.update(frame)
    error = estimate.error_mm - approach[-1]
    _, A = rig.project(target + np.concatenate([poses_mm[: 10 * poses], approach]))
    _, A_target = rig.project(target[None])
    bound = calibrated_bound(A_target, A[None], np.array([len(approach)], float), noise)
    return error, bound[0, 0]


@pytest.mark.parametrize("poses", [True, False])
def test_the_calibrated_oracle_reaches_its_bound(poses):
    """The maximum-likelihood oracle: unbiased, and the spread of p̂ over 3000 runs is the
    calibrated Cramér–Rao bound for the same frames (within Monte Carlo error: the trace
    of a sample covariance of 3000 runs is within about 3 % of its expectation), with and
    without the tool-only poses; the poses make it better."""
    error, bound = _oracle_runs(3000, poses)
    cov = np.cov(error.T)
    assert np.all(np.abs(error.mean(axis=0)) < 4 * np.sqrt(np.diag(cov) / 3000))
    ratio = np.trace(cov) / np.trace(bound)
    assert 0.92 < ratio < 1.08
    if poses:
        without, _ = _oracle_runs(3000, False)
        assert np.trace(np.cov(without.T)) > 1.1 * np.trace(cov)
