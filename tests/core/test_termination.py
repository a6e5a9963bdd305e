"""Termination criteria d2, d3, I_max and their combinations."""

import numpy as np
import pytest

from eyefuse.core.status import Status
from eyefuse.core.termination import (
    CartesianStep,
    ImageStep,
    Progress,
    StepMeasure,
    Termination,
)
from eyefuse.errors import ConfigError


def _progress(step_px, moves, in_use=None, iteration=None):
    B, J = step_px.shape[:2]
    tool = np.zeros((B, J, 2))
    tool[..., 0] = step_px
    moves = np.asarray(moves, float)
    return Progress(
        iteration=moves.shape[0] if iteration is None else iteration,
        tool_px=tool,
        previous_tool_px=np.zeros((B, J, 2)),
        in_use=np.ones((B, J), bool) if in_use is None else in_use,
        moves_mm=moves,
        affine=np.tile(np.eye(2, 3), (B, J, 1, 1)),
    )


def test_parse_reads_the_paper_labels():
    t = Termination.parse("5p|5mm")
    assert t.criteria == (ImageStep(5.0), CartesianStep(5.0))
    assert t.label == "5p|5mm"
    assert Termination.parse("2p or 1mm").label == "2p|1mm"
    assert Termination.parse("3mm", 50).max_iterations == 50


@pytest.mark.parametrize("text", ["", "5", "5 pixels", "p5", "5p||5mm"])
def test_parse_refuses_garbage_with_the_allowed_form(text):
    with pytest.raises(ConfigError, match="termination"):
        Termination.parse(text)


def test_image_step_needs_every_camera_below_threshold():
    step = np.array([[1.0, 1.0], [1.0, 3.0]])
    fired = ImageStep(2.0).fired(_progress(step, np.zeros((1, 2, 3))))
    np.testing.assert_array_equal(fired, [True, False])


def test_image_step_ignores_unused_cameras_but_needs_one():
    step = np.array([[1.0, 30.0], [30.0, 30.0]])
    in_use = np.array([[True, False], [False, False]])
    fired = ImageStep(2.0).fired(_progress(step, np.zeros((1, 2, 3)), in_use))
    np.testing.assert_array_equal(fired, [True, False])


def test_predicted_step_uses_the_affine_projection_of_the_last_move():
    moves = np.zeros((1, 2, 3))
    moves[0, 0] = [1.0, 0.0, 0.0]
    moves[0, 1] = [0.0, 0.0, 9.0]  # z is invisible to the identity-like affine model
    step = np.full((2, 2), 100.0)  # observed steps are large: must not matter
    fired = ImageStep(2.0, StepMeasure.PREDICTED).fired(_progress(step, moves))
    np.testing.assert_array_equal(fired, [True, True])
    moves[0, 0] = [3.0, 0.0, 0.0]
    fired = ImageStep(2.0, StepMeasure.PREDICTED).fired(_progress(step, moves))
    np.testing.assert_array_equal(fired, [False, True])


def test_cartesian_step_needs_the_last_three_moves_short():
    moves = np.zeros((4, 2, 3))
    moves[:, 0, 0] = [10.0, 1.0, 1.0, 1.0]
    moves[:, 1, 0] = [1.0, 1.0, 10.0, 1.0]
    fired = CartesianStep(3.0).fired(_progress(np.zeros((2, 1)), moves))
    np.testing.assert_array_equal(fired, [True, False])
    assert not CartesianStep(3.0).fired(_progress(np.zeros((2, 1)), moves[:2])).any()


def test_first_listed_criterion_wins_and_max_iterations_caps():
    t = Termination((ImageStep(5.0), CartesianStep(5.0)), max_iterations=4)
    moves = np.zeros((4, 3, 3))
    moves[:, 2] = 100.0
    step = np.array([[1.0], [100.0], [100.0]])
    status = t.check(_progress(step, moves))
    np.testing.assert_array_equal(
        status, [Status.IMAGE_STEP, Status.CARTESIAN_STEP, Status.MAX_ITERATIONS]
    )


@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan")])
def test_invalid_thresholds_are_refused(bad):
    with pytest.raises(ConfigError):
        ImageStep(bad)
    with pytest.raises(ConfigError):
        CartesianStep(bad)
    with pytest.raises(ConfigError, match="max_iterations"):
        Termination(max_iterations=0)
