"""eyefuse's estimator in the scene: km-rls with the covariance stop servos to the hole."""

import dataclasses

import numpy as np
import pytest

from eyefuse.core.status import Status
from eyefuse.experiments.demo import DemoConfig, ProcedureConfig, run_peg_in_hole
from eyefuse.experiments.table4 import EyefuseProcedure, eyefuse_procedure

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
