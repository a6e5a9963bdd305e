"""Safety limits that cannot work are refused before anything moves."""

import math

import pytest

from eyefuse.core.safety import MIN_STEP_MM, SafetyLimits, pieces_needed
from eyefuse.errors import ConfigError

INF, NAN = math.inf, math.nan


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"max_step_mm": 1e-300}, "max_step_mm"),  # hung the servo: endless test-move pieces
        ({"max_step_mm": MIN_STEP_MM / 2}, "max_step_mm"),
        ({"max_step_mm": -1.0}, "max_step_mm"),
        ({"max_step_mm": INF}, "max_step_mm"),
        ({"max_pieces": 0}, "max_pieces"),
        ({"max_pieces": 2.5}, "max_pieces"),
        ({"max_test_move_mm": 0.0}, "max_test_move_mm"),
        ({"max_test_move_mm": NAN}, "max_test_move_mm"),
        ({"max_test_move_mm": INF}, "max_test_move_mm"),
        ({"workspace_min_mm": (-INF,) * 3, "workspace_max_mm": (INF,) * 3}, "workspace"),
        ({"workspace_min_mm": (0, 0, NAN), "workspace_max_mm": (1, 1, 1)}, "workspace"),
        ({"workspace_min_mm": (0, 0, 0), "workspace_max_mm": (1, -1, 1)}, "workspace"),
        ({"workspace_min_mm": (0, 0, 0), "workspace_max_mm": (1, 1)}, "workspace"),
        ({"divergence_window": 2.5}, "divergence_window"),
        ({"divergence_factor": INF}, "divergence_factor"),
        ({"divergence_factor": NAN}, "divergence_factor"),
        ({"divergence_margin_mm": INF}, "divergence_margin_mm"),
        ({"divergence_margin_mm": -1.0}, "divergence_margin_mm"),
        ({"min_conditioning": NAN}, "min_conditioning"),
        ({"min_conditioning": -0.1}, "min_conditioning"),
        ({"hold_iterations": -1}, "hold_iterations"),
    ],
)
def test_limits_that_cannot_work_are_refused_by_name(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        SafetyLimits(**kwargs)


def test_the_smallest_step_and_a_box_with_negative_corners_are_allowed():
    SafetyLimits(
        max_step_mm=MIN_STEP_MM, workspace_min_mm=(-9, -9, -9), workspace_max_mm=(-1, 0, 1)
    )


@pytest.mark.parametrize(
    ("length", "max_step", "pieces"),
    [(0.0, 250.0, 1), (50.0, 250.0, 1), (50.0, 50.0, 1), (50.0, 49.9, 2), (50.0, 1.0, 50)],
)
def test_pieces_needed_cuts_a_move_into_pieces_no_longer_than_the_step(length, max_step, pieces):
    assert pieces_needed(length, SafetyLimits(max_step_mm=max_step)) == pieces


def test_a_test_move_cut_into_more_pieces_than_allowed_is_refused_naming_what_helps():
    limits = SafetyLimits(max_step_mm=0.01, max_pieces=1000)
    assert pieces_needed(10.0, limits) == 1000
    with pytest.raises(ConfigError, match="max_step_mm") as caught:
        pieces_needed(50.0, limits)
    assert "0.05" in str(caught.value)  # the shortest step that would do


@pytest.mark.parametrize("length", [NAN, INF, -1.0])
def test_pieces_needed_refuses_a_length_that_is_not_one(length):
    with pytest.raises(ConfigError, match="length"):
        pieces_needed(length, SafetyLimits())
