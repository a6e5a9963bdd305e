"""The one servo loop in simulated worlds: exactness, model error, failures that must be clear."""

import numpy as np
import pytest

from eyefuse.core.estimators import KalmanFilter, LeastSquares
from eyefuse.core.status import Status
from eyefuse.core.termination import Termination
from eyefuse.errors import ConfigError, MeasurementError, RankDeficientError
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import (
    ParallelCamera,
    PinholeCamera,
    SimWorld,
    look_at,
    paper_cameras,
    sample_scenario,
)
from eyefuse.world import Observation


def _parallel_cameras(rng):
    return [
        ParallelCamera(rng.normal(size=(2, 3)) * 0.7, rng.normal(size=2) * 100) for _ in range(2)
    ]


@pytest.mark.parametrize("estimator", [LeastSquares, KalmanFilter])
def test_noise_free_parallel_cameras_converge_exactly(rng, estimator):
    scenario = sample_scenario(50, rng)
    world = SimWorld(_parallel_cameras(rng), scenario, 0.0, rng)
    config = ServoConfig(gain=0.5, termination=Termination(max_iterations=120))
    result = servo(world, estimator(), config)
    assert np.all(result.status == Status.MAX_ITERATIONS)
    assert world.residual_mm().max() < 1e-6


def test_least_squares_with_full_gain_lands_in_one_move_on_parallel_cameras(rng):
    world = SimWorld(_parallel_cameras(rng), sample_scenario(10, rng), 0.0, rng)
    from eyefuse.core.safety import SafetyLimits

    config = ServoConfig(
        gain=1.0, termination=Termination(max_iterations=1), safety=SafetyLimits(max_step_mm=2000.0)
    )
    servo(world, LeastSquares(), config)
    assert world.residual_mm().max() < 1e-9


def test_noise_free_perspective_cameras_converge_within_model_error(rng):
    """The parallel model is wrong for pinholes, but the fixed point z = 0 is exact."""
    world = SimWorld(paper_cameras(2), sample_scenario(200, rng), 0.0, rng)
    config = ServoConfig(gain=0.3, termination=Termination(max_iterations=200))
    servo(world, LeastSquares(), config)
    assert world.residual_mm().max() < 1e-3


def test_residual_decreases_in_closed_loop(rng):
    world = SimWorld(paper_cameras(2), sample_scenario(200, rng), np.sqrt(5), rng)
    start = world.residual_mm().mean()
    result = servo(world, KalmanFilter(), ServoConfig(termination=Termination.parse("5p|5mm")))
    assert world.residual_mm().mean() < 0.1 * start
    assert result.iterations.min() >= 1
    assert np.all(np.isin(result.status, [Status.IMAGE_STEP, Status.CARTESIAN_STEP]))


def test_one_camera_is_refused_with_the_reason(rng):
    world = SimWorld(paper_cameras(2)[:1], sample_scenario(3, rng), 1.0, rng)
    with pytest.raises(RankDeficientError, match="at least two cameras"):
        servo(world, LeastSquares())


def test_parallel_optical_axes_are_refused_with_the_reason(rng):
    centre = np.zeros(3)
    cams = [
        PinholeCamera(look_at(c, centre), c)
        for c in (np.array([0.0, -2000.0, 0.0]), np.array([10.0, -2500.0, 0.0]))
    ]
    world = SimWorld(cams, sample_scenario(5, rng, travel_mm=50, target_spread_mm=0), 1.0, rng)
    with pytest.raises(RankDeficientError, match="wider baseline between the optical axes"):
        servo(world, LeastSquares())
    # the paper's fixed threshold refuses it too, even without noise
    world = SimWorld(cams, sample_scenario(5, rng, travel_mm=50, target_spread_mm=0), 0.0, rng)
    with pytest.raises(RankDeficientError, match="optical axes"):
        servo(world, LeastSquares(), ServoConfig(test_move_growth=0))


class _NaNWorld:
    """A world whose camera 1 returns NaN from frame `bad_from` on; camera 2 always NaN
    from frame `all_bad_from` on."""

    def __init__(self, inner, bad_from, all_bad_from=10**9):
        self.inner, self.frames = inner, 0
        self.bad_from, self.all_bad_from = bad_from, all_bad_from
        self.moves = []

    n_runs = property(lambda self: self.inner.n_runs)
    n_cameras = property(lambda self: self.inner.n_cameras)

    def observe(self):
        obs = self.inner.observe()
        tool = obs.tool_px.copy()
        if self.frames >= self.bad_from:
            tool[:, 0] = np.nan
        if self.frames >= self.all_bad_from:
            tool[:] = np.nan
        self.frames += 1
        return Observation(tool, obs.target_px, obs.valid)

    def move(self, delta, active):
        self.moves.append(np.array(delta))
        self.inner.move(delta, active)

    def position_mm(self):
        return self.inner.position_mm()


def test_nan_measurements_never_become_a_nan_move(rng):
    inner = SimWorld(paper_cameras(3), sample_scenario(20, rng), 2.0, rng)
    world = _NaNWorld(inner, bad_from=10)
    result = servo(world, KalmanFilter(), ServoConfig(termination=Termination(max_iterations=60)))
    moves = np.stack(world.moves)
    assert np.all(np.isfinite(moves))
    assert np.all(result.log.weights[7:, :, 0] == 0)  # camera 1 carries no weight once NaN
    assert inner.residual_mm().mean() < 20


def test_all_cameras_lost_stops_safely_without_moving(rng):
    inner = SimWorld(paper_cameras(2), sample_scenario(4, rng), 1.0, rng)
    world = _NaNWorld(inner, bad_from=10**9, all_bad_from=8)
    result = servo(world, LeastSquares(), ServoConfig(termination=Termination(max_iterations=50)))
    assert np.all(result.status == Status.UNDETERMINED)
    assert np.all(np.isfinite(np.stack(world.moves)))
    assert np.all(result.iterations == 4)  # frames 4..7 were usable, frame 8 was not


def test_malformed_observation_is_refused(rng):
    class Broken(_NaNWorld):
        def observe(self):
            obs = self.inner.observe()
            return Observation(obs.tool_px[:, :1], obs.target_px, obs.valid)

    world = Broken(SimWorld(paper_cameras(2), sample_scenario(2, rng), 1.0, rng), 0)
    with pytest.raises(MeasurementError, match="tool_px has shape"):
        servo(world, LeastSquares())


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"gain": 0.0}, "gain"),
        ({"gain": 1.5}, "gain"),
        ({"gain": float("nan")}, "gain"),
        ({"test_repeats": 0}, "test_repeats"),
        ({"retest_after": 0}, "retest_after"),
        ({"goal_offset_mm": (0.0, float("inf"), 0.0)}, "goal_offset_mm"),
        ({"test_moves_mm": ((50, 0, 0), (0, 50, 0), (50, 50, 0))}, "test_moves_mm"),
    ],
)
def test_invalid_settings_name_the_key(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        ServoConfig(**kwargs)


def test_every_move_respects_the_step_limit_and_the_box(rng):
    from eyefuse.core.safety import SafetyLimits

    scenario = sample_scenario(100, rng)
    box = (tuple(scenario.start.min(0) - 60), tuple(scenario.start.max(0) + 60))
    limits = SafetyLimits(max_step_mm=20.0, workspace_min_mm=box[0], workspace_max_mm=box[1])
    world = SimWorld(paper_cameras(2), scenario, 3.0, rng)
    result = servo(world, KalmanFilter(), ServoConfig(gain=0.9, safety=limits))
    steps = np.linalg.norm(np.diff(result.trajectory_mm[3:], axis=0), axis=-1)
    assert steps.max() <= 20.0 + 1e-9
    assert np.all(result.trajectory_mm >= np.array(box[0]) - 1e-9)
    assert np.all(result.trajectory_mm <= np.array(box[1]) + 1e-9)


def test_same_seed_gives_identical_results():
    def run(seed):
        rng = np.random.default_rng(seed)
        world = SimWorld(paper_cameras(3), sample_scenario(30, rng), np.sqrt(5), rng)
        result = servo(world, KalmanFilter(), ServoConfig())
        return result.trajectory_mm, result.status

    a, b, c = run(7), run(7), run(8)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])


def test_goal_offset_is_reached_through_the_affine_model(rng):
    world = SimWorld(_parallel_cameras(rng), sample_scenario(10, rng), 0.0, rng)
    offset = (0.0, 0.0, -50.0)
    config = ServoConfig(
        gain=0.5, goal_offset_mm=offset, termination=Termination(max_iterations=80)
    )
    servo(world, LeastSquares(), config)
    np.testing.assert_allclose(world.tool - world.target, np.tile(offset, (10, 1)), atol=1e-6)


class _InPlaceEditingWorld(SimWorld):
    """An adapter that converts the commanded move to metres in place (and clears
    `active`): the servo's own record must not change with it."""

    def move(self, delta_mm, active):
        super().move(delta_mm, active)
        delta_mm /= 1000.0
        active[:] = False


def test_a_world_editing_the_commanded_move_in_place_does_not_corrupt_the_servo():
    config = ServoConfig(gain=0.5, termination=Termination((), 15))
    results, tools = [], []
    for cls in (SimWorld, _InPlaceEditingWorld):
        rng = np.random.default_rng(2)
        world = cls(paper_cameras(2), sample_scenario(20, rng), 0.5, rng)
        results.append(servo(world, KalmanFilter(), config))
        tools.append(world.tool.copy())
    plain, edited = results
    assert np.array_equal(plain.trajectory_mm, edited.trajectory_mm)
    assert np.array_equal(plain.iterations, edited.iterations)
    assert np.array_equal(tools[0], tools[1])
    np.testing.assert_allclose(edited.trajectory_mm[-1], tools[1], atol=1e-9)


class _TargetHiddenDuringTestMoves(SimWorld):
    """Camera 0 does not see the target for the first `frames` frames (the tool it sees)."""

    def __init__(self, *args, frames, **kwargs):
        super().__init__(*args, **kwargs)
        self.hidden_frames = frames

    def observe(self):
        hide = self.frame < self.hidden_frames
        obs = super().observe()
        if not hide:
            return obs
        target_valid = obs.target_valid.copy()
        target_valid[:, 0] = False
        target = obs.target_px.copy()
        target[:, 0] = np.nan
        return Observation(obs.tool_px, target, obs.tool_valid, target_valid)


def test_the_test_moves_need_only_the_tool():
    """A target hidden in one camera during the test moves leaves that camera's H intact."""
    config = ServoConfig(gain=0.5, termination=Termination((), 20))
    results = []
    for hidden in (0, 4):  # the first test moves take 4 frames
        rng = np.random.default_rng(3)
        world = _TargetHiddenDuringTestMoves(
            paper_cameras(2), sample_scenario(10, rng), 0.0, rng, frames=hidden
        )
        results.append(servo(world, LeastSquares(), config))
        assert world.residual_mm().max() < 0.5
    seen, hidden = results
    assert np.any(hidden.H[:, :2] != 0)
    np.testing.assert_array_equal(seen.H, hidden.H)
