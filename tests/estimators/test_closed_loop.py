"""Every registered estimator converges in a noise-free world, in the one servo loop."""

import numpy as np
import pytest

from eyefuse.core.termination import Termination
from eyefuse.experiments.paper.settings import REPRODUCED
from eyefuse.methods import estimator_names, make_estimator
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario
from eyefuse.sim.camera import ParallelCamera


def _run(method, cameras, moves, noise=0.0, runs=20, seed=3):
    rng = np.random.default_rng(seed)
    scenario = sample_scenario(runs, rng)
    world = SimWorld(cameras, scenario, noise, rng)
    config = ServoConfig(gain=REPRODUCED.gain, termination=Termination((), moves))
    servo(world, make_estimator(method, cameras=cameras, kalman=REPRODUCED.kalman), config)
    return world.residual_mm()


@pytest.mark.parametrize("method", estimator_names(moves="translations"))
def test_noise_free_pinhole_world_converges(method):
    """From 375 mm away to well under a millimetre in 100 moves, every run."""
    residual = _run(method, paper_cameras(2), moves=100)
    assert residual.max() < 0.2, residual.max()


@pytest.mark.parametrize("method", ["km-kf", "km-kf-target", "km-rls"])
def test_exact_affine_world_converges_exactly(method):
    """Where the paper's parallel model is the truth, ours reach the target to 1e-6 mm."""
    cameras = [ParallelCamera(c.affine_at(np.zeros(3))) for c in paper_cameras(2)]
    residual = _run(method, cameras, moves=80)
    assert residual.max() < 1e-6, residual.max()
