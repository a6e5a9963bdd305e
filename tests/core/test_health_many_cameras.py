"""The camera monitor on rigs of many cameras, some of them frozen after the test moves."""

import numpy as np

from eyefuse.core.estimators import KalmanFilter
from eyefuse.core.health import CameraState, Check, Decision, HealthSettings
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, random_cameras, sample_scenario
from eyefuse.sim.faults import CameraMeasurement, Fault

TEST_MOVE_FRAMES = 7  # one frame before the test moves, then there and back three times


class Frozen(Fault):
    """From frame `start` on, repeats the image it took then (noise included)."""

    def __init__(self, start: int) -> None:
        self.start = start
        self.image: CameraMeasurement | None = None

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        if frame < self.start:
            return measurement
        if self.image is None:
            self.image = measurement
        return CameraMeasurement(
            self.image.tool_px.copy(), self.image.target_px.copy(), self.image.valid.copy()
        )


def _run(n_cameras: int, n_frozen: int, health: HealthSettings | None, runs: int = 40):
    rng = np.random.default_rng(1)
    cameras = random_cameras(n_cameras, rng=rng, min_angle_deg=5.0)
    faults = {j: Frozen(TEST_MOVE_FRAMES) for j in range(n_frozen)}
    world = SimWorld(cameras, sample_scenario(runs, rng), 5**0.5, rng, faults)
    return servo(world, KalmanFilter(), ServoConfig(health=health)), world


def test_frozen_cameras_of_a_large_rig_are_isolated_and_healthy_ones_kept():
    result, world = _run(12, 2, HealthSettings())
    frozen = result.camera_state[:, :2]
    assert np.mean(frozen != CameraState.IN_USE) > 0.95  # isolated, or rejected this frame
    ev = result.events
    healthy_isolated = (ev.decision == Decision.ISOLATE) & (ev.camera >= 2)
    # a frozen camera reports the noise floor; it must not make the healthy ones NOISE
    assert not np.any((ev.reason[healthy_isolated] & Check.NOISE) != 0)
    assert healthy_isolated.sum() < 0.05 * 40 * 10
    _, without = _run(12, 2, None)
    assert world.residual_mm().mean() < 0.5 * without.residual_mm().mean()


def test_the_monitor_costs_nothing_on_a_healthy_large_rig():
    on, world_on = _run(12, 0, HealthSettings())
    _, world_off = _run(12, 0, None)
    assert len(on.events) <= 2
    assert abs(world_on.residual_mm().mean() - world_off.residual_mm().mean()) < 0.1
