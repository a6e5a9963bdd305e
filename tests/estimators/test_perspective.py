"""The perspective mode (`selfcal`): it switches, it is exact without noise, Δc goes in 3-D,
a camera that disagrees is flagged, and the test-move poses reach it."""

from __future__ import annotations

import numpy as np
import pytest

from eyefuse.core.estimators.perspective import SelfCalibrating
from eyefuse.core.health.types import Check
from eyefuse.core.termination import Termination
from eyefuse.errors import ConfigError
from eyefuse.experiments.beyond.selfcal import arc_cameras
from eyefuse.methods import make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, sample_scenario
from eyefuse.sim.faults import Bumped

D = ((50.0, 0.0, 0.0), (0.0, 50.0, 0.0), (0.0, 0.0, 50.0))


def config(moves: int = 30, tour: bool = True, offset=(0.0, 0.0, 0.0)) -> ServoConfig:
    return ServoConfig(
        test_moves_mm=D, gain=0.5, termination=Termination((), moves), health=None,
        calibration_moves=tour, goal_offset_mm=offset,
    )  # fmt: skip


def world(noise: float, runs: int = 8, distance: float = 500.0, J: int = 2, seed: int = 1,
          faults: dict | None = None) -> SimWorld:  # fmt: skip
    rng = np.random.default_rng(seed)
    scenario = sample_scenario(runs, rng, 150.0, 25.0)
    return SimWorld(arc_cameras(J, distance, 90.0), scenario, noise, rng, faults=faults or {})


def test_noise_free_close_cameras_switch_and_converge() -> None:
    w = world(0.0)
    est = make_estimator("selfcal")
    result = servo(w, est, config())
    assert isinstance(est, SelfCalibrating)
    assert np.all(est.switched_at >= 0)  # every run switched, and the log says when
    mode = result.log.mode
    first = np.argmax(mode == 1, axis=0)
    assert np.array_equal(first, est.switched_at)
    assert np.all(mode[: first.min()] == 0)
    residual = np.linalg.norm(w.tool - w.target, axis=1)
    assert residual.max() < 1e-3


def test_goal_offset_is_applied_in_3d() -> None:
    offset = (5.0, -8.0, 12.0)
    w = world(0.0)
    servo(w, make_estimator("selfcal"), config(offset=offset))
    goal = w.target + np.asarray(offset)
    assert np.linalg.norm(w.tool - goal, axis=1).max() < 1e-3


def test_without_the_tour_it_stays_affine_until_determined_and_never_crashes() -> None:
    w = world(2.0, runs=6)
    est = make_estimator("selfcal")
    result = servo(w, est, config(moves=15, tour=False))
    assert np.all(np.isfinite(result.log.error_mm))
    assert set(np.unique(result.log.mode)) <= {0, 1}


def test_a_bumped_camera_is_flagged() -> None:
    w = world(1.0, runs=6, J=3, faults={2: Bumped(frame=25, rotation_deg=(0.0, 0.0, 3.0))})
    est = make_estimator("selfcal")
    result = servo(w, est, config(moves=30))
    flags = result.log.flags[-5:, :, :]
    flagged = (flags & int(Check.CALIBRATION)) != 0
    assert flagged[:, :, 2].any(axis=0).mean() >= 0.5  # the bumped camera, in most runs
    assert not flagged[:, :, :2].any()  # never the good ones
    residual = np.linalg.norm(w.tool - w.target, axis=1)
    assert np.median(residual) < 2.0


def test_settings_are_checked() -> None:
    from eyefuse.core.estimators.perspective import PerspectiveSettings

    with pytest.raises(ConfigError, match="consistency_p"):
        PerspectiveSettings(consistency_p=2.0)
    with pytest.raises(ConfigError, match="iterations"):
        PerspectiveSettings(iterations=0)


def test_it_switches_where_the_affine_model_fails_and_only_there() -> None:
    """Cameras half a metre away bend the images along the approach beyond what km-rls's
    own model allows (its innovations reject it); three metres away they do not, and
    selfcal is km-rls at s = 1 given the tour's better R̂ (no run in pinhole mode)."""
    near, far = world(2.0, runs=8, distance=500.0), world(2.0, runs=8, distance=3000.0)
    cfg = ServoConfig(
        test_moves_mm=D, gain=1.0, termination=Termination((), 20), health=None,
        calibration_moves=True,
    )  # fmt: skip
    est_near, est_far = make_estimator("selfcal"), make_estimator("selfcal")
    servo(near, est_near, cfg)
    result = servo(far, est_far, cfg)
    assert isinstance(est_near, SelfCalibrating) and isinstance(est_far, SelfCalibrating)
    assert est_near.affine_rejected.mean() >= 0.75
    assert est_far.affine_rejected.mean() <= 0.25
    assert np.all(result.log.mode[:, ~est_far.affine_rejected] == 0)


def test_a_goal_offset_takes_it_to_the_pinhole_where_calibrated() -> None:
    """km-rls's model holds three metres away, but it can apply Δc only through R̂:
    with a goal offset the calibrated runs end in pinhole mode anyway."""
    w = world(2.0, runs=8, distance=3000.0)
    cfg = ServoConfig(
        test_moves_mm=D, gain=1.0, termination=Termination((), 20), health=None,
        calibration_moves=True, goal_offset_mm=(0.0, 0.0, 30.0),
    )  # fmt: skip
    est = make_estimator("selfcal")
    result = servo(w, est, cfg)
    assert isinstance(est, SelfCalibrating)
    assert est.affine_rejected.mean() <= 0.25
    assert (result.log.mode[-1] == 1).mean() >= 0.75
