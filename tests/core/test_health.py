"""The camera monitor: noise estimates, checks, isolation, re-admission, the event log."""

import numpy as np
import pytest

from eyefuse.core.estimators import KalmanFilter, LeastSquares
from eyefuse.core.health import CameraMonitor, CameraState, Check, Decision, HealthSettings, checks
from eyefuse.core.status import Status
from eyefuse.core.termination import Termination
from eyefuse.errors import ConfigError
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.faults import Fault, Noisy, WrongMatches

SIGMA = 5**0.5


def test_noise_estimate_recovers_sigma_and_respects_the_floor(rng):
    sigma = np.array([[1.0, 3.0, 0.0]])
    steps = rng.normal(0, 1, (30, 2000, 3, 2)) * np.sqrt(2) * sigma[..., None]
    est, n = checks.noise_from_target_steps(np.sum(steps**2, -1), 0.5, prior_steps=0.0)
    np.testing.assert_allclose(est.mean(axis=0), [1.0, 3.0, 0.5], rtol=0.05)
    assert np.all(n == 30)


def test_noise_estimate_shrinks_a_lonely_camera_towards_the_run():
    steps2 = np.full((30, 1, 3), np.nan)
    median = 2 * 2 * np.log(2)  # of |Δg|² / σ²
    steps2[:, 0, :2] = median * 4.0  # σ = 2 px for cameras 0 and 1
    steps2[0, 0, 2] = median * 400.0  # one step of a σ = 20 px camera
    est, n = checks.noise_from_target_steps(steps2, 0.5, prior_steps=3.0)
    assert est[0, 0] == pytest.approx(2.0)
    assert 2.0 < est[0, 2] < 20.0 and n[0, 2] == 4.0


def test_target_step_statistic_is_chi2_with_two_dof(rng):
    sigma = 2.0
    a, b = rng.normal(0, sigma, (2, 100_000, 1, 2))
    t = checks.target_step(a, b, np.ones((100_000, 1), bool), np.full((100_000, 1), sigma))
    assert np.mean(t > 13.8) == pytest.approx(0.001, abs=0.0005)
    assert np.mean(t) == pytest.approx(2.0, rel=0.02)


def test_cross_check_points_at_the_camera_that_disagrees(rng):
    B, J = 500, 3
    R = rng.normal(0, 0.7, (B, J, 2, 3))
    H = (R * 50.0).reshape(B, 2 * J, 3)  # test moves 50 mm along the axes
    xi = rng.normal(0, 3, (B, 3))
    z = np.einsum("bri,bi->br", H, xi) + rng.normal(0, 2.0, (B, 2 * J))
    z[:, 4:6] += 80.0  # camera 2 is off by a lot
    t = checks.cross_check(
        H, z, np.ones((B, J)), np.ones((B, J), bool), np.full((B, J), 2.0), 0.0, 0.0, 0.05
    )
    ok = np.isfinite(t).all(axis=1)
    assert ok.mean() > 0.9
    assert np.mean(np.argmax(t[ok], axis=1) == 2) > 0.9


def test_test_move_strength_sees_a_frozen_camera():
    H = np.zeros((1, 6, 3))
    H[0, :4] = np.array([[35.0, 0, 0], [0, 0, 35.0], [0, 35.0, 0], [0, 0, 35.0]])
    strength = checks.test_move_strength(H)
    assert strength[0, 2] == 0.0 and strength[0, :2].min() > 30


DETECT = HealthSettings()


def _servo(faults=None, n_runs=200, seed=5, settings=DETECT, cameras=3, **kwargs):
    rng = np.random.default_rng(seed)
    world = SimWorld(paper_cameras(cameras), sample_scenario(n_runs, rng), SIGMA, rng, faults)
    return world, servo(world, KalmanFilter(), ServoConfig(health=settings, **kwargs))


def test_healthy_cameras_are_left_alone():
    world, on = _servo()
    rng = np.random.default_rng(5)
    plain = SimWorld(paper_cameras(3), sample_scenario(200, rng), SIGMA, rng)
    servo(plain, KalmanFilter(), ServoConfig())
    assert len(on.events) <= 2  # a false alarm now and then, not more
    assert np.mean(on.log.camera_state[on.log.active] == CameraState.IN_USE) > 0.995
    assert world.residual_mm().mean() == pytest.approx(plain.residual_mm().mean(), rel=0.05)


def test_detection_off_is_the_papers_loop():
    rng = np.random.default_rng(8)
    a = SimWorld(paper_cameras(3), sample_scenario(50, rng), SIGMA, rng, {2: Noisy(20.0)})
    rng = np.random.default_rng(8)
    b = SimWorld(paper_cameras(3), sample_scenario(50, rng), SIGMA, rng, {2: Noisy(20.0)})
    off = servo(a, LeastSquares(), ServoConfig(health=HealthSettings(detect=False)))
    none = servo(b, LeastSquares(), ServoConfig(health=None))
    np.testing.assert_array_equal(off.trajectory_mm, none.trajectory_mm)
    assert len(off.events) == 0 and np.all(off.log.weights[off.log.active] <= 1.0)
    assert np.all(np.isin(off.log.camera_state, [CameraState.IN_USE, CameraState.UNSEEN]))


class _Spell(Fault):
    """Wrong matches on every frame in [start, end), clean otherwise."""

    def __init__(self, start, end):
        self.start, self.end, self.inner = start, end, WrongMatches(1.0, (80.0, 200.0))

    def corrupt(self, measurement, frame, rng):
        if self.start <= frame < self.end:
            return self.inner.corrupt(measurement, frame, rng)
        return measurement


def test_a_spell_of_bad_frames_is_isolated_then_readmitted():
    _, result = _servo({0: _Spell(8, 14)}, n_runs=100, termination=Termination(max_iterations=30))
    ev = result.events
    cam0 = ev.camera == 0
    isolated = cam0 & (ev.decision == Decision.ISOLATE)
    back = cam0 & (ev.decision == Decision.READMIT)
    assert np.unique(ev.run[isolated]).size > 90
    assert np.all(ev.iteration[isolated] >= 4) and np.all(ev.iteration[isolated] <= 10)
    # every isolated camera of a run that went on long enough came back
    long_runs = result.iterations >= 20
    readmitted = np.isin(np.arange(100), ev.run[back])
    isolated_runs = np.isin(np.arange(100), ev.run[isolated])
    assert np.all(readmitted[long_runs & isolated_runs])
    assert np.all(ev.reason[isolated] != Check.NONE)


def test_states_and_weights_agree_in_every_frame():
    _, result = _servo({1: WrongMatches(0.3)}, n_runs=100)
    log = result.log
    assert np.all(log.weights[log.camera_state != CameraState.IN_USE] == 0)
    assert np.all(log.weights[log.camera_state == CameraState.IN_USE] > 0)
    assert np.all(log.flags[log.camera_state == CameraState.REJECTED] != 0)


def test_two_cameras_never_isolate_each_other():
    _, result = _servo({1: WrongMatches(0.5)}, cameras=2, n_runs=100)
    assert not np.any(result.events.decision == Decision.ISOLATE)
    assert result.count(Status.DIVERGED) == 0


def test_held_runs_stop_with_a_clear_status_when_no_quorum_returns():
    from eyefuse.core.safety import SafetyLimits

    _, result = _servo(
        {1: _Spell(6, 10**6)}, cameras=2, n_runs=20, safety=SafetyLimits(hold_iterations=3)
    )
    assert np.all(result.status == Status.UNDETERMINED)
    assert np.all(np.isfinite(result.trajectory_mm))


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"chi2": 0.0}, "chi2"),
        ({"weight_ratio": 0.5}, "weight_ratio"),
        ({"noise_ratio": 1.5}, "noise_ratio"),
        ({"isolate_after": 6}, "isolate_after"),
        ({"readmit_after": 0}, "readmit_after"),
        ({"model_tolerance": -0.1}, "model_tolerance"),
    ],
)
def test_bad_health_settings_are_refused_by_name(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        HealthSettings(**kwargs)


def test_monitor_without_detection_weighs_valid_cameras_one():
    monitor = CameraMonitor(HealthSettings(detect=False), 2, 3, np.eye(3) * 50)
    assert monitor.events().iteration.size == 0
