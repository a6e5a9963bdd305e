"""Failure injection in the simulated world, and what the servo makes of each failure."""

import numpy as np
import pytest

from eyefuse.core.estimators import KalmanFilter
from eyefuse.core.health import CameraState, Decision, HealthSettings
from eyefuse.core.status import Status
from eyefuse.errors import ConfigError
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.faults import (
    FAULTS,
    Bumped,
    Dropout,
    Frozen,
    HugePixels,
    IntermittentDropout,
    NaNBurst,
    Noisy,
    RandomValidity,
    SameDifferentPoints,
    SamePoint,
    SwappedCameras,
    WrongMatches,
)

SIGMA = 5**0.5


def _world(seed, n_runs=200, faults=None, noise=SIGMA, cameras=3):
    rng = np.random.default_rng(seed)
    return SimWorld(paper_cameras(cameras), sample_scenario(n_runs, rng), noise, rng, faults)


def _frames(world, n):
    return [world.observe() for _ in range(n)]


# -- the world ---------------------------------------------------------------------------


def test_no_fault_world_draws_exactly_what_it_drew_before():
    a, b = _world(3), _world(3, faults={})
    for fa, fb in zip(_frames(a, 5), _frames(b, 5), strict=True):
        np.testing.assert_array_equal(fa.tool_px, fb.tool_px)


def test_same_point_reports_one_point_for_tool_and_target():
    world = _world(1, 10, {2: SamePoint((100.0, 50.0))})
    for obs in _frames(world, 3):
        np.testing.assert_array_equal(obs.tool_px[:, 2], np.tile([100.0, 50.0], (10, 1)))
        np.testing.assert_array_equal(obs.target_px[:, 2], obs.tool_px[:, 2])
        assert obs.valid[:, 2].all()
        assert np.all(obs.tool_px[:, 0] != obs.target_px[:, 0])  # the others are untouched


def test_same_different_points_reports_a_constant_pair():
    world = _world(1, 10, {0: SameDifferentPoints((1.0, 2.0), (30.0, 40.0))})
    for obs in _frames(world, 3):
        np.testing.assert_array_equal(obs.tool_px[:, 0], np.tile([1.0, 2.0], (10, 1)))
        np.testing.assert_array_equal(obs.target_px[:, 0], np.tile([30.0, 40.0], (10, 1)))


def test_noisy_camera_has_the_extra_variance():
    quiet, loud = _world(2, 4000, noise=0.0), _world(2, 4000, {1: Noisy(10.0)}, noise=0.0)
    a, b = quiet.observe(), loud.observe()
    np.testing.assert_array_equal(a.tool_px[:, 0], b.tool_px[:, 0])
    assert np.std(b.tool_px[:, 1] - a.tool_px[:, 1]) == pytest.approx(10.0, rel=0.05)


def test_dropout_loses_exactly_its_frames():
    world = _world(1, 5, {1: Dropout(start_frame=2, end_frame=4)})
    lost = [not obs.valid[:, 1].any() for obs in _frames(world, 6)]
    assert lost == [False, False, True, True, False, False]
    world = _world(1, 5, {1: Dropout(start_frame=1)})
    obs = _frames(world, 3)[2]
    assert not obs.valid[:, 1].any() and np.isnan(obs.tool_px[:, 1]).all()


def test_intermittent_dropout_loses_its_share_of_frames():
    world = _world(1, 2000, {0: IntermittentDropout(0.3)})
    valid = np.stack([obs.valid[:, 0] for obs in _frames(world, 5)])
    assert valid.mean() == pytest.approx(0.7, abs=0.02)


def test_wrong_matches_jump_by_the_given_distances():
    clean, bad = _world(4, 4000, noise=0.0), _world(4, 4000, {2: WrongMatches(0.2, (50, 300))}, 0)
    jump = np.linalg.norm(bad.observe().tool_px[:, 2] - clean.observe().tool_px[:, 2], axis=-1)
    moved = jump > 0
    assert moved.mean() == pytest.approx(0.2, abs=0.03)
    assert jump[moved].min() >= 50 and jump[moved].max() <= 300


def test_bumped_camera_changes_pose_at_its_frame():
    plain, bumped = _world(5, 3, noise=0.0), _world(5, 3, {0: Bumped(frame=2)}, noise=0.0)
    a, b = _frames(plain, 4), _frames(bumped, 4)
    np.testing.assert_array_equal(a[1].tool_px, b[1].tool_px)
    assert np.linalg.norm(a[2].tool_px[:, 0] - b[2].tool_px[:, 0], axis=-1).min() > 5
    np.testing.assert_array_equal(a[2].tool_px[:, 1:], b[2].tool_px[:, 1:])


@pytest.mark.parametrize(
    ("make", "key"),
    [
        (lambda: Noisy(-1.0), "sigma_px"),
        (lambda: Dropout(start_frame=5, end_frame=5), "start_frame"),
        (lambda: IntermittentDropout(1.5), "probability"),
        (lambda: WrongMatches(distance_px=(10.0, 5.0)), "distance_px"),
        (lambda: SamePoint((np.nan, 0.0)), "point_px"),
        (lambda: Bumped(frame=-1), "frame"),
        (lambda: Frozen(frame=-1), "fault.frame"),
        (lambda: NaNBurst(start_frame=-2), "start_frame"),
        (lambda: NaNBurst(frames=0), "frames"),
        (lambda: HugePixels(value_px=np.inf), "value_px"),
        (lambda: RandomValidity(-0.1), "probability"),
        (lambda: SwappedCameras(_world(1, 2), 0, 0), "swap.second"),
        (lambda: SwappedCameras(_world(1, 2), 0, 3), "swap.second"),
    ],
)
def test_bad_fault_settings_are_refused_by_name(make, key):
    with pytest.raises(ConfigError, match=key):
        make()


def test_a_fault_on_a_camera_that_does_not_exist_is_refused():
    with pytest.raises(ConfigError, match="faults"):
        _world(1, 2, {3: Noisy()})


# -- the servo ---------------------------------------------------------------------------


def _run(fault, detect, seed=11, n_runs=200):
    """The paper's procedure (fixed rank check, no longer test moves), detection on or off."""
    world = _world(seed, n_runs, {2: fault} if fault is not None else None)
    config = ServoConfig(health=HealthSettings() if detect else None, test_move_growth=0)
    return world, servo(world, KalmanFilter(), config)


@pytest.mark.parametrize("mode", sorted(FAULTS))
@pytest.mark.parametrize("detect", [False, True])
def test_no_failure_ever_gives_a_nan_or_unbounded_move(mode, detect):
    world, result = _run(FAULTS[mode], detect)
    moves = result.log.move_mm
    assert np.all(np.isfinite(moves)) and np.all(np.isfinite(result.trajectory_mm))
    assert np.linalg.norm(moves, axis=-1).max() <= ServoConfig().safety.max_step_mm
    assert np.all(np.isfinite(world.residual_mm()))


@pytest.mark.parametrize("mode", ["same_point", "same_different_points", "noisy", "wrong_matches"])
def test_detection_takes_the_failing_camera_out(mode):
    _, result = _run(FAULTS[mode], detect=True)
    isolated = result.isolated_at()
    assert np.mean(isolated[:, 2] >= 0) > 0.9
    assert np.mean(isolated[:, :2] >= 0) < 0.02  # healthy cameras are (nearly) never hit
    log = result.log
    assert np.all(log.weights[log.camera_state != CameraState.IN_USE] == 0)


def test_stuck_cameras_are_found_blind_at_the_test_moves():
    _, result = _run(FAULTS["same_point"], detect=True)
    ev = result.events
    first = (ev.camera == 2) & (ev.decision == Decision.BLIND)
    assert np.all(ev.iteration[first] == 0) and first.sum() == 200


def test_dropped_frames_carry_no_weight():
    _, result = _run(Dropout(start_frame=8), detect=True)
    assert np.all(result.log.weights[4:, :, 2] == 0)  # frame 8 = iteration 4
    assert np.all(result.log.camera_state[4:, :, 2] == CameraState.UNSEEN)


def test_noisy_camera_without_detection_hurts_and_detection_repairs_it():
    world_off, _ = _run(FAULTS["noisy"], detect=False)
    world_on, on = _run(FAULTS["noisy"], detect=True)
    world_two = SimWorld(
        paper_cameras(3)[:2], sample_scenario(200, np.random.default_rng(11)), SIGMA,
        np.random.default_rng(11),
    )  # fmt: skip
    servo(world_two, KalmanFilter(), ServoConfig(test_move_growth=0))
    assert world_off.residual_mm().mean() > 2 * world_two.residual_mm().mean()
    assert world_on.residual_mm().mean() < 1.25 * world_two.residual_mm().mean()
    assert on.count(Status.DIVERGED) == 0


def test_repeated_test_moves_average_the_noise_of_H():
    def spread(repeats):
        world = _world(9, 400, {2: Noisy(20.0)}, noise=0.0)
        result = servo(world, KalmanFilter(), ServoConfig(test_repeats=repeats))
        clean = _world(9, 400, noise=0.0)
        reference = servo(clean, KalmanFilter(), ServoConfig()).H
        return np.std(result.H[:, 4:] - reference[:, 4:])

    # 2k - 1 = 9 legs there and back share their frames: variance (4k - 3) / (2k - 1)²
    one, five = spread(1), spread(5)
    assert five == pytest.approx(one * np.sqrt(17 / 81), rel=0.1)
    assert ServoConfig(test_repeats=5).h_noise == pytest.approx(17 / 81)


def test_a_bumped_camera_does_not_derail_the_approach():
    world, result = _run(FAULTS["bumped"], detect=True)
    assert result.count(Status.DIVERGED) == 0
    assert world.residual_mm().mean() < 15
