"""Self-calibration: a known camera recovered, degenerate sets refused, honest covariance."""

from __future__ import annotations

import numpy as np
import pytest

from eyefuse.core.selfcal import (
    CalibrationSettings,
    CameraModel,
    calibrate,
    spread_moves,
)
from eyefuse.errors import ConfigError, MeasurementError
from eyefuse.sim.camera import PinholeCamera, look_at

CORNERS = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], dtype=float)


def camera(distance_mm: float = 1000.0, k1: float = -0.2) -> PinholeCamera:
    centre = distance_mm * np.array([0.8, -0.6, 0.4]) / np.linalg.norm([0.8, -0.6, 0.4])
    return PinholeCamera(look_at(centre, np.zeros(3)), centre, k1=k1)


def cube_points(rng: np.random.Generator, n: int = 20, half_mm: float = 60.0) -> np.ndarray:
    return np.vstack([(2 * CORNERS - 1) * half_mm, rng.uniform(-half_mm, half_mm, (n - 8, 3))])


def servo_path(D: np.ndarray) -> np.ndarray:
    """The test moves' four corners, then seven correction moves along one line."""
    tests = np.vstack([np.zeros(3), np.cumsum(D.T, axis=0)])
    line = tests[-1] + np.linspace(0, 1, 8)[1:, None] * np.array([-40.0, 30.0, -100.0])
    return np.vstack([tests, line])


@pytest.mark.parametrize("distance_mm", [500.0, 2000.0])
def test_recovers_a_known_pinhole_with_distortion(distance_mm: float) -> None:
    rng = np.random.default_rng(1)
    cam = camera(distance_mm, k1=-0.2)
    X = cube_points(rng)
    cal = calibrate(X, cam.project(X)[0])
    assert cal.determined, cal.reason
    assert cal.model is not None
    Xt = rng.uniform(-60, 60, (50, 3))
    # c stays at the start's principal point (2-3 px off here) and the prior on k pulls a
    # little: about 0.01 px of model error where the points are
    assert np.abs(cal.model.project(Xt) - cam.project(Xt)[0]).max() < 0.02
    assert np.linalg.norm(cal.model.centre() - cam.centre_mm) < 1e-3 * distance_mm
    assert abs(cal.model.k[0] - cam.k1) < 0.01
    assert cal.rms_px < 0.02
    # the true camera's Jacobian at the target (what the servo uses)
    J_true = cam.affine_at(np.zeros(3))
    k1 = cam.k1
    assert k1 != 0
    J = cal.model.jacobian(np.zeros(3))
    # the true camera's Jacobian with distortion, by central differences
    h = 1e-3
    J_fd = np.stack(
        [(cam.project(h * e)[0] - cam.project(-h * e)[0]) / (2 * h) for e in np.eye(3)], axis=-1
    )
    assert np.abs(J - J_fd).max() < 1e-4 * np.abs(J_true).max()


def test_distortion_round_trip_and_jacobians() -> None:
    rng = np.random.default_rng(2)
    cam = camera(800.0, k1=-0.2)
    cal = calibrate(cube_points(rng), cam.project(cube_points(np.random.default_rng(2)))[0])
    model = cal.model
    assert model is not None
    X = rng.uniform(-60, 60, (10, 3))
    px = model.project(X)
    assert np.allclose(model.undistort(px), model.project_undistorted(X), atol=1e-9)
    h = 1e-4
    J_fd = np.stack(
        [(model.project(X + h * e) - model.project(X - h * e)) / (2 * h) for e in np.eye(3)], -1
    )
    assert np.allclose(model.jacobian(X), J_fd, atol=1e-6)
    theta = np.concatenate([model.P.ravel(), model.k, model.c])
    G = model.parameter_jacobian(X)
    for i in [0, 5, 9, 11, 12, 13, 14, 15]:
        step = np.zeros(16)
        step[i] = 1e-6 * max(1.0, abs(theta[i]))

        def at(t: np.ndarray) -> np.ndarray:
            # projection with P unnormalised (the Jacobian is w.r.t. raw entries)
            m = CameraModel(t[:12].reshape(3, 4), t[12:14], t[14:], model.scale_px)
            return m.project(X)

        fd = (at(theta + step) - at(theta - step)) / (2 * step[i])
        assert np.allclose(G[..., i], fd, rtol=1e-4, atol=1e-6 * np.abs(G).max()), i


def test_fundamental_matrix_convention() -> None:
    rng = np.random.default_rng(3)
    a, b = camera(900.0, 0.0), camera(1500.0, 0.0)
    b = PinholeCamera(
        look_at(np.array([-700.0, -900.0, 600.0]), np.zeros(3)), np.array([-700.0, -900.0, 600.0])
    )
    X = cube_points(rng)
    ma, mb = calibrate(X, a.project(X)[0]).model, calibrate(X, b.project(X)[0]).model
    assert ma is not None and mb is not None
    F = ma.fundamental(mb)
    Xt = rng.uniform(-100, 100, (20, 3))
    xa = np.c_[ma.undistort(a.project(Xt)[0]), np.ones(20)]
    xb = np.c_[mb.undistort(b.project(Xt)[0]), np.ones(20)]
    lines = xa @ F.T  # l' = F x_self, one per row
    distance = np.abs(np.sum(lines * xb, axis=1)) / np.linalg.norm(lines[:, :2], axis=1)
    assert distance.max() < 1e-3  # px from the epipolar line
    wrong = np.abs(np.sum(lines * np.roll(xb, 1, axis=0), axis=1)) / np.linalg.norm(
        lines[:, :2], axis=1
    )
    assert np.median(wrong) > 1.0


@pytest.mark.parametrize(
    ("points", "needle"),
    [
        (np.zeros((5, 3)) + np.arange(5)[:, None], "at least 6"),
        (np.arange(10)[:, None] * np.array([[1.0, 2.0, 3.0]]), "collinear"),
        (np.c_[np.random.default_rng(4).uniform(-50, 50, (12, 2)), np.zeros(12)], "coplanar"),
        (np.vstack([np.zeros(3), np.cumsum(50 * np.eye(3), axis=0)]), "at least 6"),
        (servo_path(50 * np.eye(3)), "too little depth"),
    ],
    ids=["five points", "collinear", "coplanar", "test moves only", "servo path"],
)
def test_degenerate_sets_are_refused_with_a_reason(points: np.ndarray, needle: str) -> None:
    cam = camera(1000.0)
    px = cam.project(points)[0] + np.random.default_rng(5).normal(0, 0.5, (len(points), 2))
    cal = calibrate(points, px)
    assert not cal.determined
    assert needle in cal.reason


def test_spread_moves_make_the_servo_path_determined() -> None:
    D = 50 * np.eye(3)
    moves = spread_moves(D)
    assert np.allclose(moves.sum(axis=0), 0)
    corners = np.sum(D, axis=1) + np.cumsum(moves, axis=0)
    assert {tuple(c) for c in np.rint(corners / 50).astype(int)} >= {
        (0, 1, 0),
        (0, 0, 1),
        (0, 1, 1),
        (1, 0, 1),
    }
    path = servo_path(D)
    points = np.vstack([path[:4], corners, path[4:]])
    cam = camera(1000.0)
    px = cam.project(points)[0] + np.random.default_rng(6).normal(0, 0.5, (len(points), 2))
    cal = calibrate(points, px)
    assert cal.determined, cal.reason


def test_covariance_matches_the_monte_carlo_spread() -> None:
    rng = np.random.default_rng(7)
    cam = camera(1200.0, k1=-0.1)
    X = cube_points(rng, 30)
    clean = cam.project(X)[0]
    probes = np.array([[0.0, 0.0, 0.0], [80.0, -80.0, 80.0]])
    predicted, sigmas, covs = [], [], []
    for _ in range(300):
        cal = calibrate(X, clean + rng.normal(0, 1.0, clean.shape), noise_px=1.0)
        assert cal.model is not None
        predicted.append(cal.model.project(probes))
        covs.append(cal.image_covariance(probes))
        sigmas.append(calibrate(X, clean + rng.normal(0, 1.0, clean.shape)).noise_px)
    spread_mc = np.array([np.cov(np.array(predicted)[:, i].T) for i in range(2)])
    model_cov = np.mean(covs, axis=0)
    ratio = np.trace(spread_mc, axis1=1, axis2=2) / np.trace(model_cov, axis1=1, axis2=2)
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio
    assert abs(np.mean(sigmas) - 1.0) < 0.1


def test_a_gross_outlier_is_down_weighted() -> None:
    rng = np.random.default_rng(8)
    cam = camera(1000.0)
    X = cube_points(rng, 24)
    px = cam.project(X)[0] + rng.normal(0, 0.5, (24, 2))
    px[3] += 60.0
    cal = calibrate(X, px, noise_px=0.5)
    assert cal.model is not None and cal.n_outliers >= 1
    Xt = rng.uniform(-60, 60, (20, 3))
    assert np.abs(cal.model.project(Xt) - cam.project(Xt)[0]).max() < 3.0


def test_bad_input_is_refused_or_left_out() -> None:
    X = cube_points(np.random.default_rng(9))
    px = camera().project(X)[0]
    with pytest.raises(MeasurementError, match="shape"):
        calibrate(X[:, :2], px)
    with pytest.raises(MeasurementError, match="shape"):
        calibrate(X, px[:-1])
    with pytest.raises(ConfigError, match="noise_px"):
        calibrate(X, px, noise_px=-1.0)
    with pytest.raises(ConfigError, match="min_points"):
        CalibrationSettings(min_points=3)
    bad = px.copy()
    bad[0] = np.nan
    cal = calibrate(X, bad)
    assert cal.n_points == len(X) - 1 and cal.determined
    cal = calibrate(X, px, valid=np.arange(len(X)) < 4)
    assert not cal.determined and "4 valid points" in cal.reason
    with pytest.raises(ConfigError, match="signs"):
        spread_moves(np.eye(3), np.array([1.0, 0.0, 1.0]))


def test_the_batched_refinement_reaches_calibrate() -> None:
    from eyefuse.core.selfcal import BatchCameras

    rng = np.random.default_rng(10)
    cam = camera(900.0, k1=-0.2)
    X = cube_points(rng, 24)
    px = cam.project(X)[0] + rng.normal(0, 1.0, (24, 2))
    cal = calibrate(X, px, noise_px=1.0)
    assert cal.model is not None
    ones = np.ones((1, 24))
    batch = BatchCameras.start(X[None], px[None], ones, np.array([1.0]), 10)
    batch.refine(X[None], px[None], ones, np.array([1.0]), steps=20)
    assert np.abs(batch.project(X[None])[0] - cal.model.project(X)).max() < 1e-3
    cov = batch.covariance(X[None], ones, np.array([1.0]))[0]
    G = cal.model.parameter_jacobian(X)
    ratio = np.trace(G @ cov @ np.swapaxes(G, 1, 2), axis1=1, axis2=2) / np.trace(
        cal.image_covariance(X), axis1=1, axis2=2
    )
    assert np.allclose(ratio, 1.0, rtol=0.05)
