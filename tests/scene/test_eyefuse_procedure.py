"""eyefuse's estimator in the scene: km-rls with the covariance stop servos to the hole."""

import msgspec
import numpy as np
import pytest

from eyefuse.core.estimators import KnownMotionRLS
from eyefuse.core.status import Status
from eyefuse.core.stopping import CovarianceStop
from eyefuse.scene.config import DemoConfig
from eyefuse.scene.procedure import PROCEDURES, run_peg_in_hole

pytestmark = pytest.mark.scene


def test_km_rls_procedure_is_what_it_says():
    proc = PROCEDURES["km-rls"]
    config = proc.servo_config()
    assert config.gain == 0.7 and config.retest_after == 9
    assert config.termination.criteria == (CovarianceStop(0.3),)
    assert config.termination.max_iterations == proc.max_iterations == 60


def test_km_rls_procedure_servos_to_the_hole_and_inserts_the_peg(monkeypatch):
    made = []
    monkeypatch.setattr(KnownMotionRLS, "reset", _recording(KnownMotionRLS.reset, made))
    config = msgspec.structs.replace(DemoConfig(), procedure=PROCEDURES["km-rls"])
    res = run_peg_in_hole(config, np.random.default_rng(5))
    assert made  # the estimator came from eyefuse.methods' "km-rls"
    assert res.status is Status.COVARIANCE
    assert res.inserted
    assert res.residual_mm < 2.5 and res.lateral_mm < 2.0
    b = res.budget
    np.testing.assert_allclose(b.target_mark_mm + b.goal_offset_mm, b.goal_image_mm, atol=1e-9)
    np.testing.assert_allclose(b.total_mm, res.end_offset_mm, atol=0.05)
    assert np.linalg.norm(b.stop_mm) < 0.5  # the covariance rule does not stop a step short


def _recording(reset, made):
    def wrapped(self, *args, **kwargs):
        made.append(type(self))
        return reset(self, *args, **kwargs)

    return wrapped
