"""Safety limits: bounded moves, the box, divergence, the rank watch; and garbage inputs."""

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from eyefuse.core.estimators import KalmanFilter, LeastSquares
from eyefuse.core.health import HealthSettings
from eyefuse.core.safety import SafetyLimits, bound_move, inside_box, orient_test_move
from eyefuse.core.status import Status
from eyefuse.core.termination import Termination
from eyefuse.errors import ConfigError, RankDeficientError
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.faults import Dropout
from eyefuse.world import Observation


def diverging(error_norms_mm: np.ndarray, limits: SafetyLimits) -> np.ndarray:
    """The divergence rule on the whole history: the oracle `DivergenceWatch` must agree with.

    Only finite estimates count (a run that held still or had its camera set changed
    made none): the window is each run's last `divergence_window` finite estimates, and
    a run with no finite estimate before them is never diverging.

    Args:
        error_norms_mm: (K, B) ‖d_e‖ estimated at each of the K iterations so far, mm
            (NaN where a run made no estimate).

    Returns:
        (B,) True where the smallest ‖d_e‖ of the window exceeds `divergence_factor` ×
        the smallest before it + `divergence_margin_mm`.
    """
    W = limits.divergence_window
    finite = np.isfinite(error_norms_mm)
    # rank of each finite entry counted from the newest: 1 = the last estimate
    from_end = np.cumsum(finite[::-1], axis=0)[::-1]
    recent = finite & (from_end <= W)
    before = finite & (from_end > W)
    norms = np.where(finite, error_norms_mm, np.inf)
    recent_min = np.where(recent, norms, np.inf).min(axis=0, initial=np.inf)
    before_min = np.where(before, norms, np.inf).min(axis=0, initial=np.inf)
    threshold = limits.divergence_factor * before_min + limits.divergence_margin_mm
    full = recent.sum(axis=0) == W
    return full & np.isfinite(before_min) & (recent_min > threshold)


BOX = SafetyLimits(
    max_step_mm=30.0,
    workspace_min_mm=(-500.0, -500.0, -500.0),
    workspace_max_mm=(500.0, 500.0, 500.0),
)


def test_bound_move_caps_length_zeroes_nan_and_clips_to_the_box():
    position = np.zeros((4, 3))
    proposal = np.array([[100.0, 0, 0], [np.nan, 0, 0], [0, 0, 10.0], [0, 0, -np.inf]])
    move, bad = bound_move(proposal, position, BOX)
    np.testing.assert_allclose(move[0], [30.0, 0, 0])
    np.testing.assert_array_equal(bad, [False, True, False, True])
    np.testing.assert_array_equal(move[1], 0.0)
    np.testing.assert_allclose(move[2], [0, 0, 10.0])
    near_wall = np.array([[495.0, 0, 0]])
    move, _ = bound_move(np.array([[20.0, 0, 0]]), near_wall, BOX)
    np.testing.assert_allclose(near_wall + move, [[500.0, 0, 0]])


def test_test_moves_turn_back_at_the_wall():
    d = np.array([50.0, 0, 0])
    signs = orient_test_move(d, np.array([[0.0, 0, 0], [480.0, 0, 0]]), BOX)
    np.testing.assert_array_equal(signs, [1.0, -1.0])
    tight = SafetyLimits(workspace_min_mm=(-10.0, -10, -10), workspace_max_mm=(10.0, 10, 10))
    assert orient_test_move(d, np.zeros((1, 3)), tight)[0] == 0.0
    assert inside_box(np.zeros((1, 3)), SafetyLimits())[0]


def test_divergence_needs_a_full_window_of_finite_estimates():
    limits = SafetyLimits(divergence_window=3, divergence_factor=2.0, divergence_margin_mm=0.0)
    growing = np.array([[10.0], [5.0], [20.0], [30.0], [40.0]])
    assert diverging(growing, limits)[0]
    gaps = np.array([[10.0], [5.0], [np.nan], [np.nan], [40.0]])
    assert not diverging(gaps, limits)[0]
    shrinking = np.array([[40.0], [30.0], [20.0], [15.0], [11.0]])
    assert not diverging(shrinking, limits)[0]


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"max_step_mm": 0.0}, "max_step_mm"),
        ({"hold_iterations": -1}, "hold_iterations"),
        ({"workspace_min_mm": (0.0, 0, 0)}, "workspace"),
        ({"min_conditioning": 1.0}, "min_conditioning"),
    ],
)
def test_bad_limits_are_refused_by_name(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        SafetyLimits(**kwargs)


def _world(rng, n_runs, faults=None, noise=5**0.5):
    return SimWorld(paper_cameras(2), sample_scenario(n_runs, rng), noise, rng, faults=faults)


def test_a_short_dropout_of_one_of_two_cameras_is_held_out_not_stopped(rng):
    world = _world(rng, 50, {1: Dropout(start_frame=6, end_frame=9)})
    result = servo(world, KalmanFilter(), ServoConfig())
    assert result.log.held[2:5].all()  # frames 6..8 are iterations 2..4
    assert not np.any(result.status == Status.UNDETERMINED)
    assert world.residual_mm().mean() < 20


def test_a_lasting_dropout_of_one_of_two_cameras_stops_undetermined_after_the_hold(rng):
    limits = SafetyLimits(hold_iterations=4)
    world = _world(rng, 20, {1: Dropout(start_frame=6)})
    result = servo(world, KalmanFilter(), ServoConfig(safety=limits, health=None))
    assert np.all(result.status == Status.UNDETERMINED)
    assert np.all(result.iterations == 2)  # two correction moves, then 4 + 1 held frames
    assert np.all(result.log.move_mm[2:] == 0.0)


def test_test_moves_and_corrections_stay_in_the_box(rng):
    scenario = sample_scenario(100, rng)
    lo, hi = scenario.start.min(0) - 20, scenario.start.max(0) + 20
    limits = SafetyLimits(max_step_mm=40.0, workspace_min_mm=tuple(lo), workspace_max_mm=tuple(hi))
    world = SimWorld(paper_cameras(3), scenario, np.sqrt(5), rng)
    result = servo(world, KalmanFilter(), ServoConfig(safety=limits))
    path = result.trajectory_mm
    assert np.all(path >= lo - 1e-9) and np.all(path <= hi + 1e-9)
    assert np.linalg.norm(np.diff(path, axis=0), axis=-1).max() <= 40.0 + 1e-9
    assert result.count(Status.ABORTED) == 0  # every test move fitted one way or the other


class GarbageWorld:
    """A simulated world whose measurements are corrupted: each pixel, with probability
    `p`, replaced by garbage (NaN, ±inf, huge values, arbitrary floats); validity flags
    flipped at random; or, with `frames`, nothing but the given frames (cycling)."""

    def __init__(self, inner, p, flip, rng, frames=None):
        self.inner, self.p, self.flip, self.rng, self.frames = inner, p, flip, rng, frames
        self.i = 0
        self.moves = []

    n_runs = property(lambda self: self.inner.n_runs)
    n_cameras = property(lambda self: self.inner.n_cameras)

    def _garbage(self, px):
        junk = self.rng.choice(
            [np.nan, np.inf, -np.inf, 1e308, -1e308, 1e7, 0.0, 123.0], size=px.shape
        ) + self.rng.choice([0.0, 1.0], size=px.shape) * self.rng.normal(0, 1e4, px.shape)
        return np.where(self.rng.random(px.shape) < self.p, junk, px)

    def observe(self):
        if self.frames is not None:
            tool, target, valid = self.frames[self.i % len(self.frames)]
            self.i += 1
            return Observation(tool, target, valid)
        obs = self.inner.observe()
        valid = obs.valid ^ (self.rng.random(obs.valid.shape) < self.flip)
        return Observation(self._garbage(obs.tool_px), self._garbage(obs.target_px), valid)

    def move(self, delta, active):
        self.moves.append(np.array(delta, dtype=float))
        self.inner.move(delta, active)

    def position_mm(self):
        return self.inner.position_mm()


_PIXEL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-2000, 2000),
    st.sampled_from([0.0, 1e308, -1e308, 1e7, np.nan, np.inf]),
)


@st.composite
def raw_frames(draw, B, J):
    arrays = st.lists(_PIXEL, min_size=B * J * 2, max_size=B * J * 2)
    frames = []
    for _ in range(draw(st.integers(1, 6))):
        tool = np.array(draw(arrays), dtype=float).reshape(B, J, 2)
        target = np.array(draw(arrays), dtype=float).reshape(B, J, 2)
        valid = np.array(draw(st.lists(st.booleans(), min_size=B * J, max_size=B * J)))
        frames.append((tool, target, valid.reshape(B, J)))
    return frames


@st.composite
def garbage_worlds(draw):
    B, J = draw(st.integers(1, 4)), draw(st.integers(2, 3))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    inner = SimWorld(paper_cameras(J, distance_mm=1500.0), sample_scenario(B, rng, 300.0), 2.0, rng)
    frames = draw(st.one_of(st.none(), raw_frames(B, J)))
    p = draw(st.sampled_from([0.0, 0.01, 0.05, 0.2, 0.6]))
    flip = draw(st.sampled_from([0.0, 0.05, 0.3]))
    return GarbageWorld(inner, p, flip, rng, frames)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(garbage_worlds(), st.booleans(), st.sampled_from(["LS", "KF"]))
def test_garbage_measurements_never_command_a_move_outside_the_limits(world, detect, name):
    B = world.n_runs
    config = ServoConfig(
        termination=Termination.parse("5p|5mm", max_iterations=25),
        safety=BOX,
        health=HealthSettings() if detect else None,
        gain=0.9,
    )
    estimator = LeastSquares() if name == "LS" else KalmanFilter()
    try:
        result = servo(world, estimator, config)
    except RankDeficientError:
        result = None  # refused cleanly after the test moves: they are checked below
    moves = np.stack(world.moves)
    assert moves.shape[1:] == (B, 3)
    assert np.all(np.isfinite(moves))
    assert np.linalg.norm(moves, axis=-1).max() <= BOX.max_step_mm + 1e-9
    start = world.inner.position_mm() - moves.sum(axis=0)
    path = start + np.cumsum(np.concatenate([np.zeros((1, B, 3)), moves]), axis=0)
    assert np.all(path >= -500.0 - 1e-9) and np.all(path <= 500.0 + 1e-9)
    event("refused" if result is None else f"corrections: {min(int(result.iterations.max()), 5)}")
    if result is not None:
        assert np.all(np.isfinite(result.trajectory_mm))
        assert set(np.unique(result.status)) <= {int(s) for s in Status if s != Status.RUNNING}


def test_incremental_divergence_watch_agrees_with_the_whole_history(rng):
    """Two implementations of one rule: `DivergenceWatch` (ring) and `diverging` (history)."""
    from eyefuse.core.safety import DivergenceWatch

    limits = SafetyLimits(divergence_window=4, divergence_factor=1.5, divergence_margin_mm=5.0)
    B, K = 300, 60
    norms = np.exp(rng.normal(3, 1, size=(K, B))) * np.exp(np.linspace(-2, 1, K))[:, None]
    norms[rng.random((K, B)) < 0.2] = np.nan  # iterations without an estimate
    restarts = rng.random((K, B)) < 0.03
    watch = DivergenceWatch(B, limits)
    history = np.full((K, B), np.nan)
    for k in range(K):
        watch.restart(restarts[k])
        history[:k, restarts[k]] = np.nan
        watch.add(norms[k])
        history[k] = norms[k]
        np.testing.assert_array_equal(watch.diverging(), diverging(history[: k + 1], limits))
    assert watch.diverging().any() and not watch.diverging().all()
