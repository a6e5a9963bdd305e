"""`check_observation`: wrong shapes refused, garbage pixels invalid per point."""

import numpy as np
import pytest

from eyefuse.errors import MeasurementError
from eyefuse.world import MAX_ABS_PX, Observation, check_observation


def _obs(B=2, J=3):
    rng = np.random.default_rng(0)
    ones = np.ones((B, J), dtype=bool)
    return Observation(rng.normal(300, 50, (B, J, 2)), rng.normal(300, 50, (B, J, 2)), ones, ones)


def test_valid_means_both_points_seen_and_defaults_to_the_tools():
    tool_valid = np.array([[True, True, False]])
    target_valid = np.array([[True, False, True]])
    px = np.zeros((1, 3, 2))
    obs = Observation(px, px, tool_valid, target_valid)
    np.testing.assert_array_equal(obs.valid, [[True, False, False]])
    assert Observation(px, px, tool_valid).target_valid is tool_valid


@pytest.mark.parametrize("field", ["tool_px", "target_px", "tool_valid", "target_valid"])
def test_wrong_shapes_are_refused(field):
    obs = _obs()
    arrays = {k: getattr(obs, k) for k in ("tool_px", "target_px", "tool_valid", "target_valid")}
    arrays[field] = arrays[field][:, :2]
    with pytest.raises(MeasurementError, match=field):
        check_observation(Observation(**arrays), 2, 3)


def test_garbage_pixels_are_invalid_for_that_point_only():
    obs = _obs()
    obs.tool_px[0, 1, 0] = np.nan
    obs.target_px[1, 2, 1] = 10 * MAX_ABS_PX
    obs.target_px[0, 0, 0] = np.inf
    out = check_observation(obs, 2, 3)
    np.testing.assert_array_equal(out.tool_valid, [[True, False, True], [True, True, True]])
    np.testing.assert_array_equal(out.target_valid, [[False, True, True], [True, True, False]])
    assert np.isnan(out.tool_px[0, 1]).all() and np.isfinite(out.target_px[0, 1]).all()
    assert np.isnan(out.target_px[1, 2]).all() and np.isfinite(out.tool_px[1, 2]).all()
    np.testing.assert_array_equal(out.tool_px[1], obs.tool_px[1])


def test_pixels_of_points_the_world_calls_unseen_become_nan():
    obs = _obs()
    tool_valid = obs.tool_valid.copy()
    tool_valid[1, 0] = False
    out = check_observation(
        Observation(obs.tool_px, obs.target_px, tool_valid, obs.target_valid), 2, 3
    )
    assert np.isnan(out.tool_px[1, 0]).all() and out.target_valid[1, 0]
    np.testing.assert_array_equal(out.target_px, obs.target_px)
