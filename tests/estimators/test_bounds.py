"""The Cramér–Rao bounds against a brute-force Fisher information, and against methods."""

import itertools

import numpy as np
import pytest

from eyefuse.baselines.calibrated import CameraRig
from eyefuse.bounds import (
    PINHOLE_MODELS,
    affine_bound,
    calibrated_bound,
    mean_distance,
    nominal_offsets,
    pinhole_tangents,
    self_calibration_bound,
)
from eyefuse.core.orientation.views import turn_matrix
from eyefuse.sim import PinholeCamera, paper_cameras
from eyefuse.sim.camera import look_at


def _fisher(mean, theta, eps=1e-6):
    """Gᵀ G for unit noise, G by central differences of mean(θ)."""
    G = np.stack(
        [(mean(theta + eps * e) - mean(theta - eps * e)) / (2 * eps) for e in np.eye(len(theta))],
        axis=1,
    )
    return G.T @ G


def test_affine_bound_equals_brute_force_fisher(rng):
    B, J, T, K = 2, 2, 3, 4
    R = rng.normal(0, 0.7, (B, J, 2, 3))
    tests = rng.normal(0, 100, (B, T, 3))
    offsets = rng.normal(0, 30, (B, K, 3))
    sigma = 2.5
    bound = affine_bound(R, tests, offsets, sigma)
    M = 2 * J
    for b in range(B):
        for n in range(1, K + 1):
            c = np.concatenate([tests[b], offsets[b, :n]]) - offsets[b, 0]

            def mean(theta, c=c, n=n):
                e, r, t = theta[:3], theta[3 : 3 + 3 * M].reshape(M, 3), theta[3 + 3 * M :]
                tool = t[None] + (e[None] + c) @ r.T  # (T + n, M)
                goal = np.repeat(t[None], n, axis=0)  # target seen in the n iteration frames
                return np.concatenate([tool.ravel(), goal.ravel()])

            theta = np.concatenate([offsets[b, 0], R[b].reshape(-1), rng.normal(size=M)])
            F = _fisher(mean, theta) / sigma**2
            np.testing.assert_allclose(bound[b, n - 1], np.linalg.inv(F)[:3, :3], rtol=1e-5)


def test_calibrated_bound_equals_brute_force_fisher(rng):
    cameras = paper_cameras(3)
    rig = CameraRig(cameras)
    g = rng.uniform(-50, 50, 3)
    c = np.cumsum(rng.normal(0, 60, (6, 3)), axis=0)  # 2 tool-only frames, then 4
    sigma = 1.7

    def mean(theta):
        o, t = theta[:3], theta[3:]
        tool, _ = rig.project(o + c)
        goal, _ = rig.project(np.repeat(t[None], 4, axis=0))
        return np.concatenate([tool.ravel(), goal.ravel()])

    o = g + np.array([200.0, -100.0, 50.0])
    F = _fisher(mean, np.concatenate([o, g])) / sigma**2
    L = np.hstack([np.eye(3), -np.eye(3)])
    expected = L @ np.linalg.inv(F) @ L.T
    _, A_g = rig.project(g[None])
    _, TJ = rig.project(o + c)
    got = calibrated_bound(A_g, TJ[None], np.array([4]), sigma)[0, 0]
    np.testing.assert_allclose(got, expected, rtol=1e-5)


def _projections(cameras):
    return np.stack([c.projection_matrix for c in cameras])


def _random_cameras(rng, n):
    """`n` cameras 0.6-3 m from the origin in random directions above the table, looking at
    a point near it, random focal length and principal point."""
    cameras = []
    for _ in range(n):
        direction = rng.normal(0, 1, 3)
        direction[2] = abs(direction[2]) + 0.3
        centre = rng.uniform(600, 3000) * direction / np.linalg.norm(direction)
        aim = rng.uniform(-50, 50, 3)
        cameras.append(
            PinholeCamera(
                look_at(centre, aim), centre, focal_mm=rng.uniform(8, 30),
                principal_px=tuple(rng.uniform(200, 400, 2)),
            )
        )  # fmt: skip
    return cameras


def test_projection_matrix_projects_as_the_camera(rng):
    camera = _random_cameras(rng, 1)[0]
    X = rng.uniform(-200, 200, (9, 3))
    h = np.c_[X, np.ones(9)] @ camera.projection_matrix.T
    np.testing.assert_allclose(h[:, :2] / h[:, 2:], camera.project(X)[0], atol=1e-9)


def _images(P, X):
    """(2N,) the pinhole images of points X (N, 3) under P (3, 4), px, flattened."""
    h = np.c_[X, np.ones(len(X))] @ P.T
    return (h[:, :2] / h[:, 2:]).ravel()


def _small_case(rng):
    """A target g and 11 tool positions: 8 spread ±150 mm about it, 3 near it."""
    g = rng.uniform(-50, 50, 3)
    return g, np.concatenate([g + rng.uniform(-150, 150, (8, 3)), g + rng.normal(0, 5, (3, 3))])


def _random_geometry(rng, B, T=10, K=6):
    """2-4 random cameras, their projections P (B, J, 3, 4), B targets g with T spread and
    K near tool frames (`_spread_frames`), checkpoints n_t = (1, 3, K) and CRB_cal there."""
    cameras = _random_cameras(rng, int(rng.integers(2, 5)))
    rig = CameraRig(cameras)
    g, tool = _spread_frames(rng, B, T, K)
    ns = np.array([1, 3, K])
    P = np.broadcast_to(_projections(cameras), (B, len(cameras), 3, 4))
    _, A = rig.project(g)
    _, TJ = rig.project(tool.reshape(-1, 3))
    cal = calibrated_bound(A, TJ.reshape(B, T + K, *A.shape[1:]), ns, 2.0)
    return cameras, P, g, tool, ns, cal


def _spread_frames(rng, B, T, K):
    """B targets (B, 3) and their tool frames (B, T + K, 3): T spread ±200 mm, K near g."""
    g = rng.uniform(-50, 50, (B, 3))
    spread = [rng.uniform(-200, 200, (B, T, 3)), rng.normal(0, 10, (B, K, 3))]
    return g, g[:, None] + np.concatenate(spread, axis=1)


def test_self_calibration_bound_equals_brute_force_fisher(rng):
    """Against a finite-difference Fisher information with a different gauge: each P_j's
    last entry held fixed, the other 11 perturbed in proportion to their size (P_j + S ⊙ δ;
    S floored where an entry is zero)."""
    cameras = paper_cameras(2)
    P0 = _projections(cameras)
    S = np.maximum(np.abs(P0), 1e-2 * np.abs(P0).max(axis=2, keepdims=True))
    g, tool = _small_case(rng)
    n_t, sigma = 3, 1.7

    def mean(theta):
        out = []
        for j in range(2):
            delta = np.append(theta[11 * j : 11 * (j + 1)], 0.0).reshape(3, 4)
            P = P0[j] + S[j] * delta
            out += [_images(P, tool), _images(P, np.repeat(theta[22:][None], n_t, axis=0))]
        return np.concatenate(out)

    F = _fisher(mean, np.concatenate([np.zeros(22), g]), eps=1e-5) / sigma**2
    expected = np.linalg.inv(F)[22:, 22:]
    got = self_calibration_bound(P0[None], tool[None], g[None], np.array([n_t]), sigma)
    np.testing.assert_allclose(got[0, 0], expected, rtol=1e-5)


def test_unknown_cameras_know_less_than_calibrated_ones(rng):
    """CRB_self ⪰ CRB_cal (PSD difference) on random geometries, for every n_t."""
    for _ in range(5):
        _, P, g, tool, ns, cal = _random_geometry(rng, 4)
        own = self_calibration_bound(P, tool, g, ns, 2.0)
        scale = np.linalg.eigvalsh(cal).max()
        assert np.all(np.linalg.eigvalsh(own - cal) > -1e-9 * scale)


def test_many_spread_tool_frames_calibrate_the_cameras(rng):
    """With many well-spread tool frames the P_j are known and CRB_self tends to the
    calibrated bound's target term σ² (n_t Σ_j A_jᵀ A_j)⁻¹, the excess shrinking as 1/T."""
    cameras = paper_cameras(3)
    rig = CameraRig(cameras)
    g = rng.uniform(-50, 50, (1, 3))
    P = _projections(cameras)[None]
    _, A = rig.project(g)
    n_t, sigma = 10, 2.0
    target_term = np.linalg.inv(n_t * np.einsum("jui,juk->ik", A[0], A[0])) * sigma**2
    excess = []
    for T in (200, 2000):
        tool = g[:, None] + rng.uniform(-300, 300, (1, T + n_t, 3))
        own = self_calibration_bound(P, tool, g, np.array([n_t]), sigma)[0, 0]
        assert np.all(np.linalg.eigvalsh(own - target_term) > -1e-12)
        excess.append(np.trace(own) / np.trace(target_term) - 1)
    assert excess[1] < 0.02
    assert excess[1] < 0.2 * excess[0]


def test_self_calibration_bound_ignores_the_gauge_and_the_frame(rng):
    """Scaling each P_j (by any non-zero factor) or shifting the frame (X → X + t, P_j →
    P_j [[I, −t], [0, 1]]) changes nothing."""
    cameras = paper_cameras(2)
    P = _projections(cameras)[None]
    g = rng.uniform(-50, 50, (1, 3))
    tool = g[:, None] + rng.uniform(-150, 150, (1, 12, 3))
    ns = np.array([2, 5])
    base = self_calibration_bound(P, tool, g, ns, 2.0)
    scaled = P * np.array([-3e-4, 7e2])[None, :, None, None]
    np.testing.assert_allclose(self_calibration_bound(scaled, tool, g, ns, 2.0), base, rtol=1e-9)
    t = np.array([400.0, -250.0, 1000.0])
    shift = np.eye(4)
    shift[:3, 3] = -t
    moved = self_calibration_bound(P @ shift, tool + t, g + t, ns, 2.0)
    np.testing.assert_allclose(moved, base, rtol=1e-9)


def _tangents(cameras, model):
    return pinhole_tangents(
        np.stack([c.intrinsics for c in cameras]),
        np.stack([c.rotation for c in cameras]),
        np.stack([c.centre_mm for c in cameras]),
        model,
    )


def _constrained_projection(camera, theta, model):
    """P(θ) of a constrained pinhole about `camera`, θ as in `pinhole_tangents`, built
    from scratch (K from f and the principal point, R turned by Rodrigues)."""
    f, (cx, cy) = camera.focal_px, camera.principal_px
    if model != "known-intrinsics":
        f, theta = f + theta[0], theta[1:]
    if model == "square-pixels":
        cx, cy, theta = cx + theta[0], cy + theta[1], theta[2:]
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    R = turn_matrix(np.rad2deg(theta[:3])) @ camera.rotation
    return K @ R @ np.c_[np.eye(3), -(camera.centre_mm + theta[3:6])]


@pytest.mark.parametrize("model", list(PINHOLE_MODELS))
def test_constrained_pinhole_bound_equals_brute_force_fisher(rng, model):
    """The constrained bound against a finite-difference Fisher information of the images
    in θ = (intrinsics, rotation vector, centre) per camera and g, P(θ) built from scratch."""
    cameras = _random_cameras(rng, 2)
    n_theta = PINHOLE_MODELS[model]
    g, tool = _small_case(rng)
    n_t, sigma = 3, 1.7

    def mean(theta):
        out = []
        for j, camera in enumerate(cameras):
            P = _constrained_projection(camera, theta[n_theta * j : n_theta * (j + 1)], model)
            out += [_images(P, tool), _images(P, np.repeat(theta[-3:][None], n_t, axis=0))]
        return np.concatenate(out)

    F = _fisher(mean, np.concatenate([np.zeros(2 * n_theta), g]), eps=1e-5) / sigma**2
    expected = np.linalg.inv(F)[-3:, -3:]
    P = _projections(cameras)[None]
    got = self_calibration_bound(
        P, tool[None], g[None], np.array([n_t]), sigma, _tangents(cameras, model)[None]
    )
    np.testing.assert_allclose(got[0, 0], expected, rtol=1e-5)


def test_constrained_pinholes_lie_between_the_calibrated_and_free_bounds(rng):
    """Nested models: CRB_cal ⪯ 6 dof ⪯ 7 ⪯ 9 ⪯ CRB_self (11) (PSD differences), on random
    geometries and for every n_t; the 6-dof one strictly above CRB_cal (the calibrated
    model is its sub-model with the rotations known and one shift shared by all centres)."""
    for _ in range(5):
        cameras, P, g, tool, ns, cal = _random_geometry(rng, 3)
        B = len(g)
        chain = [cal]
        for model in ("known-intrinsics", "known-principal-point", "square-pixels"):
            tangents = _tangents(cameras, model)
            tangents = np.broadcast_to(tangents, (B, *tangents.shape))
            chain.append(self_calibration_bound(P, tool, g, ns, 2.0, tangents))
        chain.append(self_calibration_bound(P, tool, g, ns, 2.0))
        scale = np.linalg.eigvalsh(chain[-1]).max()
        for lower, upper in itertools.pairwise(chain):
            assert np.all(np.linalg.eigvalsh(upper - lower) > -1e-9 * scale)
        trace = [np.trace(c, axis1=2, axis2=3) for c in chain[:2]]
        assert np.all(trace[1] > 1.001 * trace[0])


def test_constrained_bound_ignores_the_frame(rng):
    """Shifting the frame (X → X + t, the cameras' centres too) changes no constrained
    bound."""
    cameras = _random_cameras(rng, 3)
    g = rng.uniform(-50, 50, (1, 3))
    tool = g[:, None] + rng.uniform(-150, 150, (1, 12, 3))
    ns = np.array([2, 5])
    t = np.array([400.0, -250.0, 1000.0])
    moved = [PinholeCamera(c.rotation, c.centre_mm + t, c.focal_mm, c.px_per_mm,
                           c.principal_px) for c in cameras]  # fmt: skip
    for model in PINHOLE_MODELS:
        base = self_calibration_bound(
            _projections(cameras)[None], tool, g, ns, 2.0, _tangents(cameras, model)[None]
        )
        shifted = self_calibration_bound(
            _projections(moved)[None], tool + t, g + t, ns, 2.0, _tangents(moved, model)[None]
        )
        np.testing.assert_allclose(shifted, base, rtol=1e-8)


def test_affine_model_knows_less_than_calibrated_cameras(rng):
    """With the same (constant) Jacobians, the affine bound is the larger one."""
    B, J, K = 5, 3, 20
    R = rng.normal(0, 0.7, (B, J, 2, 3))
    tests, offsets = nominal_offsets(rng.normal(0, 200, (B, 3)), 50 * np.eye(3), 0.3, K)
    aff = affine_bound(R, tests, offsets, 2.0)
    TJ = np.broadcast_to(R[:, None], (B, 4 + K, J, 2, 3))
    cal = calibrated_bound(R, TJ, np.arange(1, K + 1), 2.0)
    assert np.all(np.linalg.eigvalsh(aff - cal) > -1e-9)
    # and both shrink with every frame
    assert np.all(np.diff(np.trace(aff, axis1=2, axis2=3), axis=1) < 0)


def test_nominal_offsets_follow_the_loop():
    tests, offsets = nominal_offsets(np.array([[100.0, 0, 0]]), 50 * np.eye(3), 0.5, 3)
    np.testing.assert_allclose(tests[0, 0], [100.0 - 50, -50, -50])
    np.testing.assert_allclose(tests[0, -1], [100.0, 0, 0])
    np.testing.assert_allclose(offsets[0, :, 0], [100.0, 50.0, 25.0])


def test_mean_distance_against_closed_forms_and_sampling(rng):
    # E‖x‖ for x ~ N(0, s² I₃) is s · 2√2/√π (the chi distribution with 3 degrees)
    got = mean_distance(np.eye(3)[None] * 4.0)
    assert got[0] == pytest.approx(2.0 * 2 * np.sqrt(2 / np.pi), rel=1e-8)
    # one direction only: E|z| s = s √(2/π)
    assert mean_distance(np.diag([9.0, 0, 0]))[()] == pytest.approx(3 * np.sqrt(2 / np.pi))
    # anisotropic and rotated: against 10⁶ samples
    Q = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    C = Q @ np.diag([5.0, 0.3, 0.01]) @ Q.T
    x = rng.multivariate_normal(np.zeros(3), C, 1_000_000)
    assert mean_distance(C)[()] == pytest.approx(np.linalg.norm(x, axis=1).mean(), rel=3e-3)


@pytest.mark.slow
@pytest.mark.parametrize("noise", [2.2, 5.0])
def test_no_method_beats_the_calibrated_bound(noise):
    """Every method's mean residual after n moves stays above the calibrated bound on the
    mean distance, up to three standard errors (a check on the methods and the bound)."""
    from eyefuse.experiments.beyond.compare import cell_rows, run_cell

    cell = run_cell("paper", 2, noise, 300, seed=11)
    rows, bounds = cell_rows(cell, {"cameras": 2, "placement": "paper", "noise_px": noise})
    for row in rows:
        for n in ("10", "20", "50"):
            floor = bounds["calibrated"][n]
            assert row["d_mean"][n] + 3 * row["d_se"][n] >= floor, (row["method"], n)
    # and the best eyefuse estimator is close to the affine bound (efficiency)
    rls = next(r for r in rows if r["method"] == "km-rls")
    assert rls["d_mean"]["50"] < 1.15 * bounds["affine"]["50"]


@pytest.mark.slow
def test_km_rls_attains_the_affine_bound_in_an_affine_world():
    """Where the affine model is exact, km-rls (κ = 0) is efficient: its mean error is
    within sampling error of the bound along its own trajectory, and never below it."""
    from eyefuse.core.estimators.rls import KnownMotionRLS, RLSSettings
    from eyefuse.core.termination import Termination
    from eyefuse.servo import ServoConfig, servo
    from eyefuse.sim import SimWorld, sample_scenario
    from eyefuse.sim.camera import ParallelCamera

    pinholes = paper_cameras(2)
    cameras = [ParallelCamera(c.affine_at(np.zeros(3))) for c in pinholes]
    rng = np.random.default_rng(5)
    scenario = sample_scenario(600, rng)
    world = SimWorld(cameras, scenario, 5.0, rng)
    # health=None: the bound assumes every camera at weight 1
    config = ServoConfig(gain=1.0, termination=Termination((), 30), health=None)
    result = servo(world, KnownMotionRLS(RLSSettings(curvature_px_per_mm2=0.0)), config)
    true = result.log.position_mm - scenario.target  # p_k at iteration frames
    err = np.linalg.norm(result.log.error_mm - true, axis=2)  # (K, B)
    start = result.trajectory_mm[0] - scenario.target
    tests = start[:, None] + np.cumsum(np.concatenate([np.zeros((1, 3)), 50 * np.eye(3)]), axis=0)
    R = np.broadcast_to(np.stack([c.R for c in cameras]), (600, 2, 2, 3))
    bound = affine_bound(R, tests, np.swapaxes(true, 0, 1), 5.0)
    for n in (5, 15, 30):
        floor = mean_distance(bound[:, n - 1]).mean()
        se = err[n - 1].std(ddof=1) / np.sqrt(err.shape[1])
        assert err[n - 1].mean() > floor - 3 * se
        assert err[n - 1].mean() < 1.05 * floor + 3 * se
