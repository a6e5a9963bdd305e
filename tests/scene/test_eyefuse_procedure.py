"""eyefuse's estimator in the scene: km-rls with the covariance stop servos to the hole."""

import dataclasses

import numpy as np
import pytest

from eyefuse.core.estimators import Frame
from eyefuse.core.status import Status
from eyefuse.experiments.demo import DemoConfig, ProcedureConfig, run_peg_in_hole
from eyefuse.experiments.table4 import EyefuseProcedure, GoalRebasingRLS, eyefuse_procedure

pytestmark = pytest.mark.scene


def test_eyefuse_procedure_servos_to_the_hole_and_inserts_the_peg():
    proc = eyefuse_procedure(ProcedureConfig())
    assert isinstance(proc, EyefuseProcedure) and proc.retest_after == 9
    config = dataclasses.replace(DemoConfig(), procedure=proc)
    res = run_peg_in_hole(config, np.random.default_rng(5))
    assert res.status is Status.COVARIANCE
    assert res.inserted
    assert res.residual_mm < 2.5 and res.lateral_mm < 2.0
    b = res.budget
    np.testing.assert_allclose(b.target_mark_mm + b.goal_offset_mm, b.goal_image_mm, atol=1e-9)
    np.testing.assert_allclose(b.total_mm, res.end_offset_mm, atol=0.05)
    assert np.linalg.norm(b.stop_mm) < 0.5  # the covariance rule does not stop a step short


def test_new_test_moves_rebase_the_goal_mean_instead_of_looking_like_bumped_cameras():
    """New test moves change R̂ and with it every goal image f_g + R̂ Δc at once."""
    rng = np.random.default_rng(0)
    J, dc = 3, np.array([0.0, 0.0, -50.0])
    D = 35.0 * np.eye(3)
    R_old = rng.normal(0, 1, (1, 2 * J, 3))
    R_new = R_old + rng.normal(0, 0.05, R_old.shape)  # the refined test moves
    target = rng.normal(300, 50, (1, J, 2))
    est = GoalRebasingRLS(tuple(dc))
    est.reset(1)
    est.set_jacobian(R_old @ D, D)
    p = np.array([[20.0, -10.0, 5.0]])

    def frame(R, moved):
        goal = target + (R @ dc).reshape(1, J, 2)
        tool = goal + (R @ p[0]).reshape(1, J, 2) + rng.normal(0, 0.02, (1, J, 2))
        return Frame((tool - goal).reshape(1, -1), tool, goal, np.ones((1, J)), moved)

    for _ in range(8):
        est.update(frame(R_old, np.zeros((1, 3))))
    old_mean = est.target.mean_px.copy()
    est.displaced(np.zeros((1, 3)))
    est.set_jacobian(R_new @ D, D)
    shift = ((R_new - R_old) @ dc).reshape(1, J, 2)
    np.testing.assert_allclose(est.target.mean_px, old_mean + shift, atol=1e-9)
    estimate = est.update(frame(R_new, np.zeros((1, 3))))
    assert np.all(np.isfinite(estimate.error_mm))  # no camera screened out as bumped
