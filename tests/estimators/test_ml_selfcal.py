"""`ml-selfcal`: the maximum-likelihood estimate for CRB_self's model. Exact without noise,
its scatter on CRB_self with noise (the fit itself, known frames), km-rls's estimate where
the frames do not determine it, Δc applied in 3-D."""

from __future__ import annotations

import numpy as np

from eyefuse.baselines.calibrated import CameraRig
from eyefuse.bounds import mean_distance, self_calibration_bound
from eyefuse.core.estimators.ml_selfcal import MaximumLikelihoodSelfCalibration
from eyefuse.core.termination import Termination
from eyefuse.experiments.beyond.selfcal import arc_cameras
from eyefuse.methods import make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, sample_scenario

D = ((50.0, 0.0, 0.0), (0.0, 50.0, 0.0), (0.0, 0.0, 50.0))


def config(moves: int = 30, tour: bool = True, offset=(0.0, 0.0, 0.0)) -> ServoConfig:
    return ServoConfig(
        test_moves_mm=D, gain=1.0, termination=Termination((), moves), health=None,
        calibration_moves=tour, goal_offset_mm=offset,
    )  # fmt: skip


def world(noise: float, runs: int = 8, distance: float = 500.0, seed: int = 1) -> SimWorld:
    rng = np.random.default_rng(seed)
    scenario = sample_scenario(runs, rng, 150.0, 25.0)
    return SimWorld(arc_cameras(2, distance, 90.0), scenario, noise, rng)


def fitted(noise: float, runs: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The fit alone on known frames at 3 m, 30°: 60 tool frames (20 spread over 400 mm,
    40 near the target) and 60 target frames. Returns ĝ, g and CRB_self's mean distance."""
    rng = np.random.default_rng(seed)
    cameras = arc_cameras(2, 3000.0, 30.0)
    rig = CameraRig(cameras)
    X = np.array([300.0, -100.0, 150.0]) + rng.uniform(-200.0, 200.0, (runs, 60, 3))
    X[:, 20:] = rng.uniform(-10.0, 10.0, (runs, 40, 3))
    g = rng.uniform(-20.0, 20.0, (runs, 3))
    est = MaximumLikelihoodSelfCalibration()
    est.reset(runs, 2)
    for k in range(60):
        px, _ = rig.project(X[:, k])
        est._add_tool(X[:, k], px + noise * rng.standard_normal(px.shape), np.ones((runs, 2)))
        pg, _ = rig.project(g)
        est.target.add(pg + noise * rng.standard_normal(pg.shape), np.ones((runs, 2)))
    g_hat, _, ok = est._solve(g + rng.normal(0.0, 3.0, (runs, 3)))  # a km-rls-like start
    assert ok.all()
    P = np.broadcast_to(np.stack([c.projection_matrix for c in cameras]), (runs, 2, 3, 4))
    bound = mean_distance(self_calibration_bound(P, X, g, np.array([60]), max(noise, 1e-9)))
    return g_hat, g, bound[:, 0]


def test_noise_free_fit_is_exact() -> None:
    g_hat, g, _ = fitted(0.0, 10)
    assert np.abs(g_hat - g).max() < 1e-6


def test_noisy_fit_sits_on_the_self_calibration_bound() -> None:
    g_hat, g, bound = fitted(2.0, 200)
    ratio = np.linalg.norm(g_hat - g, axis=1).mean() / bound.mean()
    assert 0.85 < ratio < 1.15  # the mean of 200 runs: a standard error of about 4 %


def test_noise_free_servo_reaches_the_target_also_with_an_offset() -> None:
    for offset in ((0.0, 0.0, 0.0), (5.0, -8.0, 12.0)):
        w = world(0.0)
        est = make_estimator("ml-selfcal")
        servo(w, est, config(offset=offset))
        assert isinstance(est, MaximumLikelihoodSelfCalibration)
        assert est.used.all()
        assert np.linalg.norm(w.tool - (w.target + np.asarray(offset)), axis=1).max() < 1e-3


def test_without_the_tour_it_is_km_rls_until_determined() -> None:
    w = world(2.0, runs=6)
    est = make_estimator("ml-selfcal")
    affine = make_estimator("km-rls-s1")
    w2 = world(2.0, runs=6)
    r1 = servo(w, est, config(moves=3, tour=False))
    r2 = servo(w2, affine, config(moves=3, tour=False))
    assert isinstance(est, MaximumLikelihoodSelfCalibration)
    # the four test-move poses and three frames: fewer than 8 points a camera
    assert not est.used.any()
    assert np.array_equal(w.tool, w2.tool)
    assert np.isfinite(r1.log.mode).all() and len(r2.log.mode) == len(r1.log.mode)
