"""No convergence claim without evidence: the removable image error must have shrunk."""

import numpy as np

import eyefuse


def _world(runs=100, seed=4, noise=1.0, J=3):
    rng = np.random.default_rng(seed)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(J), eyefuse.sample_scenario(runs, rng), noise, rng)
    return sim


def test_a_gain_too_small_for_the_step_criterion_never_claims_arrival_where_it_started():
    sim = _world()
    config = eyefuse.ServoConfig(gain=0.02, termination=eyefuse.Termination.parse("5mm", 60))
    result = eyefuse.servo(sim, eyefuse.KalmanFilter(), config)
    converged = np.array([s.converged for s in result.statuses()])
    # before the gate every run stopped CARTESIAN_STEP once its 2 % steps fell under 5 mm,
    # 250 mm away
    assert not converged.any()
    assert set(result.statuses()) == {eyefuse.Status.MAX_ITERATIONS}


def test_healthy_runs_still_converge_as_before():
    sim = _world()
    result = eyefuse.servo(sim, eyefuse.KalmanFilter(), eyefuse.ServoConfig())
    assert all(s.converged for s in result.statuses())
    assert sim.residual_mm().max() < 40.0


def test_a_run_that_starts_at_its_goal_may_converge_within_the_noise():
    rng = np.random.default_rng(5)
    scenario = eyefuse.sample_scenario(50, rng, travel_mm=0.0)
    sim = eyefuse.SimWorld(eyefuse.paper_cameras(3), scenario, 1.0, rng)
    result = eyefuse.servo(sim, eyefuse.KalmanFilter(), eyefuse.ServoConfig())
    assert np.mean([s.converged for s in result.statuses()]) > 0.9
