"""What a world returns is checked at the boundary: boolean validity, real pixels, a
finite reported position."""

import numpy as np
import pytest

from eyefuse.errors import MeasurementError
from eyefuse.world import MAX_ABS_PX, Observation, check_observation, check_position

B, J = 2, 3


def _obs(**change):
    fields = {
        "tool_px": np.full((B, J, 2), 100.0),
        "target_px": np.full((B, J, 2), 200.0),
        "tool_valid": np.ones((B, J), bool),
        "target_valid": np.ones((B, J), bool),
    }
    fields.update(change)
    return Observation(**fields)


@pytest.mark.parametrize(
    "valid",
    [
        np.full((B, J), np.nan),
        np.full((B, J), -1),
        np.full((B, J), "False"),
        np.ones((B, J)),
        np.ones((B, J), dtype=int),
        np.zeros((B, J), dtype=object),
    ],
    ids=["nan", "minus-one", "string-False", "float", "int", "object"],
)
@pytest.mark.parametrize("name", ["tool_valid", "target_valid"])
def test_validity_that_is_not_boolean_is_refused_naming_the_dtype(name, valid):
    with pytest.raises(MeasurementError, match=rf"{name} has dtype {valid.dtype}.*expected bool"):
        check_observation(_obs(**{name: valid}), B, J)


def test_the_valid_property_of_a_non_boolean_world_is_refused_too():
    # a world telling one validity for both points (target_valid None)
    obs = Observation(np.zeros((B, J, 2)), np.zeros((B, J, 2)), np.full((B, J), np.nan))
    with pytest.raises(MeasurementError, match="dtype float64"):
        check_observation(obs, B, J)


def test_pixels_that_are_not_numbers_are_refused():
    with pytest.raises(MeasurementError, match="tool_px has dtype <U"):
        check_observation(_obs(tool_px=np.full((B, J, 2), "100")), B, J)


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf, 2 * MAX_ABS_PX, 1e300])
def test_a_garbage_pixel_invalidates_its_point_for_that_frame_and_never_raises(value):
    tool = np.full((B, J, 2), 100.0)
    tool[1, 2, 0] = value
    out = check_observation(_obs(tool_px=tool), B, J)
    expected = np.ones((B, J), bool)
    expected[1, 2] = False
    np.testing.assert_array_equal(out.tool_valid, expected)
    assert out.target_valid.all()
    assert np.all(np.isnan(out.tool_px[1, 2]))


def test_large_but_plausible_pixels_stay_valid():
    tool = np.full((B, J, 2), 65535.0)
    assert check_observation(_obs(tool_px=tool), B, J).tool_valid.all()
    ints = np.full((B, J, 2), 320, dtype=np.int32)  # integer pixels are real numbers
    assert check_observation(_obs(tool_px=ints), B, J).tool_valid.all()


def test_check_position_returns_a_fresh_float_array():
    reported = np.array([[1, 2, 3], [4, 5, 6]], dtype=np.int64)
    position = check_position(reported, B)
    assert position.dtype == np.float64 and position.shape == (B, 3)
    position[0, 0] = 99.0
    assert reported[0, 0] == 1


@pytest.mark.parametrize(
    ("position", "match"),
    [
        (np.zeros((B + 1, 3)), r"shape \(3, 3\)"),
        (np.zeros(3), r"shape \(3,\)"),
        (np.zeros((B, 2)), "shape"),
        (np.array([[0, 0, np.nan], [0, 0, 0]]), "run 0.*finite"),
        (np.array([[0, 0, 0], [np.inf, 0, 0]]), "run 1.*finite"),
        (np.full((B, 3), "1.0"), "dtype"),
        (np.ones((B, 3), dtype=bool), "dtype"),
        (None, "shape"),
    ],
)
def test_check_position_refuses_what_is_not_a_finite_b_by_3_position(position, match):
    with pytest.raises(MeasurementError, match=match):
        check_position(position, B)
