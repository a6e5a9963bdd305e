"""Every registered estimator (`eyefuse.methods.ESTIMATORS`) through the same contract.

reset shapes, finite estimates in a noise-free world, new test moves reaching the
estimator, a wrapper that forwards every hook, and convergence in closed loop.
"""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from eyefuse.core.estimators import Estimate, Estimator, EstimatorWrapper, Frame
from eyefuse.core.termination import Termination
from eyefuse.methods import ESTIMATORS, estimator_names, make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.camera import ParallelCamera

NAMES = estimator_names(moves="translations")  # the orientation stage's: tests/orientation
HOOKS = sorted(
    name
    for name, member in inspect.getmembers(Estimator, inspect.isfunction)
    if not name.startswith("_")
)


def _cameras(name: str) -> list:
    """Pinhole cameras for the calibrated oracle (it triangulates with them), else the
    exact affine (parallel) model of the paper's two cameras: a linear world."""
    pinhole = paper_cameras(2)
    if ESTIMATORS[name].needs_cameras:
        return pinhole
    return [ParallelCamera(c.affine_at(np.zeros(3))) for c in pinhole]


def _world(name: str, runs: int = 12, seed: int = 4) -> tuple[SimWorld, list]:
    rng = np.random.default_rng(seed)
    cameras = _cameras(name)
    return SimWorld(cameras, sample_scenario(runs, rng), 0.0, rng), cameras


def _estimator(name: str, cameras: list) -> Estimator:
    return make_estimator(name, cameras=cameras)


class _Recorder(EstimatorWrapper):
    """Notes every hook call (name, arguments, the world's true tool position) before
    handing it on."""

    def __init__(self, inner: Estimator, world: SimWorld) -> None:
        super().__init__(inner)
        self.world = world
        self.calls: list[tuple[str, tuple, np.ndarray]] = []

    def _note(self, name: str, *args: object) -> None:
        self.calls.append((name, args, self.world.tool.copy()))

    def reset(self, n_runs: int, n_cameras: int) -> None:
        self._note("reset", n_runs, n_cameras)
        super().reset(n_runs, n_cameras)

    def new_test_moves(self, H, D, moved_mm, goal_shift_px) -> None:
        self._note("new_test_moves", H.copy(), D, moved_mm.copy(), goal_shift_px)
        super().new_test_moves(H, D, moved_mm, goal_shift_px)

    def update(self, frame: Frame) -> Estimate:
        self._note("update", frame)
        return super().update(frame)


def test_the_hooks_are_the_documented_four():
    assert HOOKS == ["new_test_moves", "reset", "test_poses", "update"]


def test_the_wrapper_overrides_every_hook():
    """A hook added to `Estimator` without forwarding in `EstimatorWrapper` fails here."""
    for hook in HOOKS:
        assert hook in vars(EstimatorWrapper), hook


@pytest.mark.parametrize("name", NAMES)
def test_reset_gives_estimates_of_the_right_shapes_for_any_batch(name):
    world, cameras = _world(name)
    est = _estimator(name, cameras)
    D = 50.0 * np.eye(3)
    for B in (3, 5):  # a second reset with another B: every array made anew
        tool, goal = world.tool[:B], world.target[:B]
        f_tool, f_goal = world.project(tool)[0], world.project(goal)[0]
        F = np.stack([world.project(tool + d)[0] - f_tool for d in D.T], axis=-1)
        J = F.shape[1]
        est.reset(B, J)
        est.new_test_moves(F.reshape(B, 2 * J, 3), D, np.zeros((B, 3)), np.zeros((B, J, 2)))
        z = (f_tool - f_goal).reshape(B, -1)
        out = est.update(Frame(z, f_tool, f_goal, np.ones((B, J)), np.zeros((B, 3))))
        assert out.xi.shape == (B, 3) and out.error_mm.shape == (B, 3)
        assert out.covariance_mm2 is None or out.covariance_mm2.shape == (B, 3, 3)
        assert np.all(np.isfinite(out.error_mm))
        np.testing.assert_allclose(out.error_mm, out.xi @ D.T, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", NAMES)
def test_noise_free_world_gives_finite_estimates_and_converges(name):
    world, cameras = _world(name)
    start = world.residual_mm()
    config = ServoConfig(gain=0.5, termination=Termination((), 60))
    result = servo(world, _estimator(name, cameras), config)
    active = result.log.active
    assert np.all(np.isfinite(result.log.error_mm[active]))
    assert world.residual_mm().max() < 1e-3 * start.min(), world.residual_mm().max()


@pytest.mark.parametrize("name", NAMES)
def test_new_test_moves_reach_the_estimator_with_their_displacement(name):
    """retest_after: the hook is called twice, the second time with the tool's true
    displacement since the estimator's last frame; and the estimator still converges."""
    world, cameras = _world(name)
    recorder = _Recorder(_estimator(name, cameras), world)
    config = ServoConfig(gain=0.5, retest_after=10, termination=Termination((), 60))
    result = servo(world, recorder, config)
    names = [call[0] for call in recorder.calls]
    assert names[:2] == ["reset", "new_test_moves"] and names.count("new_test_moves") == 2
    _, (_, _, moved0, shift0), _ = recorder.calls[1]
    assert not moved0.any() and not np.any(shift0)
    second = names.index("new_test_moves", 2)
    _, (H1, _, moved1, _), at_hook = recorder.calls[second]
    at_last_frame = recorder.calls[second - 1][2]
    np.testing.assert_allclose(moved1, at_hook - at_last_frame, atol=1e-9)
    assert np.array_equal(H1, result.H) and np.array_equal(recorder.inner.H, result.H)
    assert world.residual_mm().max() < 1e-3, world.residual_mm().max()


@pytest.mark.parametrize("name", NAMES)
def test_a_wrapped_estimator_runs_bit_for_bit_like_the_bare_one(name):
    """The wrapper forwards every hook: with new test moves and noise, the same result."""
    config = ServoConfig(gain=0.5, retest_after=6, termination=Termination((), 25))
    results = []
    for wrap in (False, True):
        rng = np.random.default_rng(9)
        cameras = paper_cameras(2)
        world = SimWorld(cameras, sample_scenario(10, rng), 0.5, rng)
        est = _estimator(name, cameras)
        results.append(servo(world, EstimatorWrapper(est) if wrap else est, config))
    bare, wrapped = results
    assert np.array_equal(bare.trajectory_mm, wrapped.trajectory_mm)
    assert np.array_equal(bare.status, wrapped.status)
