"""1000-run checks: one failing camera among three, detection on.

For every failure mode, the accuracy stays within 10 % of the two healthy cameras alone
and no run diverges. The runs are those of `eyefuse reproduce faults` (the Section 3
simulation at the reproduced reading, KF, 5p|5mm, each camera failing in a third of the
runs).
"""

import numpy as np
import pytest

from eyefuse.core.status import Status
from eyefuse.experiments.beyond.fault_runs import run_fault_cell
from eyefuse.experiments.paper.settings import REPRODUCED
from eyefuse.sim.faults import FAULTS

pytestmark = pytest.mark.slow

RUNS = 1000


@pytest.fixture(scope="module")
def two_healthy():
    cell = run_fault_cell(REPRODUCED, None, True, RUNS, 1, drop_failing=True)
    return float(cell.residual_mm.mean())


MONITOR_GAPS: dict[str, str] = {}
"""Failure modes the camera monitor does not yet handle within 10 %: known, reported."""


@pytest.mark.parametrize(
    "mode",
    [
        pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=MONITOR_GAPS[m]))
        if m in MONITOR_GAPS
        else m
        for m in sorted(FAULTS)
    ],
)
def test_one_failing_camera_costs_at_most_ten_percent_and_never_diverges(two_healthy, mode):
    reference = two_healthy
    cell = run_fault_cell(REPRODUCED, FAULTS[mode], True, RUNS, 1)
    assert cell.residual_mm.mean() <= 1.10 * reference, mode
    assert cell.count(Status.DIVERGED) == 0
    assert np.all(np.isfinite(cell.residual_mm))
    assert cell.max_step_mm <= 250.0
