"""Nothing a camera reports crashes the camera monitor: huge but finite pixels, NaN, inf."""

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eyefuse.core.estimators import LeastSquares
from eyefuse.core.health import CameraMonitor, CameraState, Evidence, HealthSettings, checks
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.faults import CameraMeasurement, Fault

RUNS, BAD_RUN = 12, 3


@dataclass(frozen=True)
class OnePixel(Fault):
    """The tool image of one run in one frame reads `value` px (both coordinates)."""

    frame: int
    run: int
    value: float

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        if frame != self.frame:
            return measurement
        tool = measurement.tool_px.copy()
        tool[self.run] = self.value
        return CameraMeasurement(tool, measurement.target_px, measurement.valid)


def _run(n_cameras: int, fault: Fault | None):
    rng = np.random.default_rng(1)
    faults = {0: fault} if fault is not None else None
    world = SimWorld(paper_cameras(n_cameras), sample_scenario(RUNS, rng), 5**0.5, rng, faults)
    return servo(world, LeastSquares(), ServoConfig(health=HealthSettings()))


@pytest.mark.parametrize("value", [1e5, 65535.0, 1e200, np.inf, np.nan])
@pytest.mark.parametrize("frame", [0, 1, 2, 9])  # 0-6: the test moves of J = 3
def test_one_huge_pixel_affects_only_its_run(value, frame):
    clean = _run(3, None)
    result = _run(3, OnePixel(frame, BAD_RUN, value))
    others = np.arange(RUNS) != BAD_RUN
    np.testing.assert_array_equal(result.status[others], clean.status[others])
    np.testing.assert_array_equal(result.trajectory_mm[:, others], clean.trajectory_mm[:, others])
    assert np.all(np.isfinite(result.trajectory_mm[:, BAD_RUN]))


def test_a_huge_pixel_in_the_test_moves_takes_its_camera_out_of_that_run():
    result = _run(3, OnePixel(1, BAD_RUN, 1e5))
    assert result.camera_state[BAD_RUN, 0] != CameraState.IN_USE
    assert np.all(result.camera_state[np.arange(RUNS) != BAD_RUN] == CameraState.IN_USE)


def test_cross_check_gives_no_evidence_where_the_numbers_are_not_finite():
    B, J = 4, 3
    rng = np.random.default_rng(0)
    H = rng.normal(0, 30, (B, 2 * J, 3))
    z = rng.normal(0, 5, (B, 2 * J))
    H[1, 0:2] = 1e200  # overflows to inf in the covariance
    H[2, 2, 1] = np.nan
    z[3, 4] = np.inf
    ones = np.ones((B, J))
    with np.errstate(over="ignore", invalid="ignore"):  # the overflow is the point
        t = checks.cross_check(H, z, ones, ones > 0, np.full((B, J), 2.0), 1.0, 0.25, 0.05)
    assert np.all(np.isfinite(t[0]))
    assert not np.isfinite(t[1:]).all()


def test_test_move_strength_is_nan_where_h_is_not_finite():
    H = np.random.default_rng(0).normal(0, 30, (3, 6, 3))
    H[1, 0, 0], H[2, 3, 2] = np.nan, np.inf
    strength = checks.test_move_strength(H)
    assert np.all(np.isfinite(strength[0]))
    assert np.isnan(strength[1, 0]) and np.isfinite(strength[1, 1])
    assert np.isnan(strength[2, 1]) and np.isfinite(strength[2, 0])


_PIXELS = st.sampled_from(
    [0.0, -1.0, 1.5, 640.0, 65535.0, 1e5, 1e12, 1e200, np.inf, -np.inf, np.nan]
)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    garbage=st.lists(st.tuples(st.integers(0, 4), st.integers(0, 2), _PIXELS), max_size=12),
)
def test_no_pixel_crashes_the_monitor(seed, garbage):
    """Any mix of garbage pixels in test moves and frames: weights finite in [0, 1]."""
    rng = np.random.default_rng(seed)
    B, J = 5, 3
    D = 50.0 * np.eye(3)
    H = rng.normal(0, 30, (B, 2 * J, 3))
    frames = rng.normal(300, 50, (7, B, J, 2))
    for b, j, value in garbage[: len(garbage) // 2]:
        H.reshape(B, J, 2, 3)[b, j, 0, 0] = value
        frames[1, b, j] = value
    monitor = CameraMonitor(HealthSettings(), B, J, D)
    valid = rng.random((B, J)) > 0.1
    with np.errstate(all="ignore"):
        monitor.calibrate(frames, np.ones((7, B, J), bool), H, valid, np.ones(B, bool), 0)
        tool, target = rng.normal(300, 50, (2, B, J, 2))
        for k in range(4):
            previous_tool, previous_target = tool, target
            tool, target = rng.normal(300, 50, (2, B, J, 2))
            for b, j, value in garbage[len(garbage) // 2 :]:
                (tool if k % 2 else target)[b, j] = value
            z = (tool - target).reshape(B, 2 * J)
            health = monitor.assess(
                Evidence(
                    iteration=k, tool_px=tool, target_px=target, valid=valid,
                    previous_tool_px=previous_tool, previous_target_px=previous_target,
                    previous_valid=valid, moved_mm=rng.normal(0, 20, (B, 3)),
                    affine=(H.reshape(B, J, 2, 3) / 50.0), H=H, z=z,
                    running=np.ones(B, bool),
                )
            )  # fmt: skip
            assert np.all(np.isfinite(health.weights))
            assert np.all((health.weights >= 0) & (health.weights <= 1))
