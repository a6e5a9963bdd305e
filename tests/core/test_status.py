"""A status prints as its name; numeric formats and comparisons still see the code."""

import numpy as np

from eyefuse import Status


def test_a_status_prints_as_its_name():
    assert str(Status.IMAGE_STEP) == "IMAGE_STEP"
    assert f"{Status.CARTESIAN_STEP}" == "CARTESIAN_STEP"
    assert f"{Status.DIVERGED:>10}" == "  DIVERGED"
    assert str([Status.COVARIANCE]) == "[<Status.COVARIANCE: 7>]"  # repr unchanged


def test_numeric_formats_and_arrays_still_use_the_code():
    assert f"{Status.CARTESIAN_STEP:d}" == "2"
    assert f"{Status.MAX_ITERATIONS:03d}" == "003"
    assert f"{Status.ABORTED:.1f}" == "6.0"
    assert int(Status.ABORTED) == 6
    assert np.array([Status.IMAGE_STEP], dtype=np.int8)[0] == 1
    assert Status(np.int8(1)) is Status.IMAGE_STEP
