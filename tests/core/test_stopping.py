"""The covariance stopping rule."""

import numpy as np
import pytest

from eyefuse.core.estimators import Estimate
from eyefuse.core.estimators.rls import KnownMotionRLS
from eyefuse.core.status import Status
from eyefuse.core.stopping import CovarianceStop
from eyefuse.core.termination import Progress, Termination
from eyefuse.errors import ConfigError
from eyefuse.servo import ServoConfig, servo
from eyefuse.sim import SimWorld, paper_cameras, sample_scenario


def _progress(error, cov, iteration=10):
    B = error.shape[0]
    est = Estimate(xi=error / 50, error_mm=error, covariance_mm2=cov)
    return Progress(
        iteration,
        np.zeros((B, 2, 2)),
        np.zeros((B, 2, 2)),
        np.ones((B, 2), bool),
        np.zeros((iteration, B, 3)),
        np.zeros((B, 2, 2, 3)),
        est,
    )


def test_fires_on_the_predicted_error():
    error = np.array([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0], [3.0, 0.0, 0.0]])
    cov = np.stack([np.eye(3) * 0.1, np.eye(3) * 2.0, np.eye(3) * 0.1])
    # ε = √(‖d̂‖² + tr C): 0.87, 2.5, 3.05
    fired = CovarianceStop(mm=1.0).fired(_progress(error, cov))
    np.testing.assert_array_equal(fired, [True, False, False])


def test_plateau_part_stops_when_one_more_frame_cannot_help():
    error = np.array([[0.5, 0.0, 0.0], [0.5, 0.0, 0.0]])
    cov = np.stack([np.eye(3) * 1.0, np.eye(3) * 30.0])
    rule = CovarianceStop(mm=1.0, min_gain_mm=0.1)
    # run 0: ε = 1.80, gain of one more frame at n = 10: 0.075 < 0.1 -> stop
    # run 1: ε = 9.50, gain 0.41 -> go on
    np.testing.assert_array_equal(rule.fired(_progress(error, cov)), [True, False])


def test_never_fires_without_a_covariance():
    error = np.zeros((2, 3))
    assert not CovarianceStop(mm=5.0).fired(_progress(error, None)).any()


def test_bad_thresholds_are_refused():
    with pytest.raises(ConfigError, match="covariance_mm"):
        CovarianceStop(mm=0.0)
    with pytest.raises(ConfigError, match="min_gain"):
        CovarianceStop(mm=1.0, min_gain_mm=-1.0)


def test_in_the_loop_the_stopped_runs_are_where_the_covariance_says():
    """σ = 1 px: km-rls stops by its covariance, and the true residual of the stopped runs
    is of the size the rule asked for."""
    rng = np.random.default_rng(4)
    scenario = sample_scenario(200, rng)
    world = SimWorld(paper_cameras(2), scenario, 1.0, rng)
    rule = CovarianceStop(mm=1.0)
    config = ServoConfig(termination=Termination((rule,), 200))
    result = servo(world, KnownMotionRLS(), config)
    stopped = result.status == Status.COVARIANCE
    assert stopped.mean() > 0.95
    residual = world.residual_mm()[stopped]
    assert np.sqrt(np.mean(residual**2)) < 1.3  # RMS of the stopped runs near ε < 1 mm
    assert rule.label == "cov<1mm"
