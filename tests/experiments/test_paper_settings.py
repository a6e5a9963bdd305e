"""The two readings of the paper's Section 3 settings."""

import numpy as np
import pytest

from eyefuse.core.termination import CartesianStep, ImageStep, StepMeasure
from eyefuse.errors import ConfigError
from eyefuse.experiments.paper.settings import (
    AS_PRINTED,
    PAPER_SAFETY,
    REPRODUCED,
    PaperSettings,
)


def test_as_printed_holds_the_papers_stated_numbers():
    s = AS_PRINTED
    assert s.noise_px == pytest.approx(np.sqrt(5.0))  # "a variance of 5"
    assert s.travel_mm == 375.0 and s.camera_distance_mm == 2000.0
    assert s.test_move_mm == 50.0 and s.max_iterations == 200
    assert (s.kalman.p0, s.kalman.q, s.kalman.r, s.kalman.xi0) == (0.1, 0.01, 5.0, (1, 1, 1))


def test_both_readings_run_the_papers_loop_without_extra_safety_stops():
    for s in (AS_PRINTED, REPRODUCED):
        assert s.safety == PAPER_SAFETY
        assert s.servo_config("5p").safety.min_conditioning == 0.0


def test_servo_config_carries_the_step_measure_and_gain():
    s = REPRODUCED.but(step_measure=StepMeasure.PREDICTED, gain=0.25)
    config = s.servo_config("5p|5mm")
    image, cartesian = config.termination.criteria
    assert isinstance(image, ImageStep) and image.measure is StepMeasure.PREDICTED
    assert isinstance(cartesian, CartesianStep) and cartesian.count == 3
    assert config.gain == 0.25 and config.termination.max_iterations == s.correction_limit


def test_reported_iterations_counts_test_moves_only_when_asked():
    n = np.array([0, 10, 200])
    assert AS_PRINTED.but(count_test_moves=False).reported_iterations(n).tolist() == [0, 10, 200]
    assert AS_PRINTED.but(count_test_moves=True).reported_iterations(n).tolist() == [3, 13, 203]


def test_counting_test_moves_keeps_i_max_on_the_counted_iterations():
    counted = AS_PRINTED.but(count_test_moves=True)
    assert counted.correction_limit == 197
    assert counted.servo_config("5p").termination.max_iterations == 197
    assert (
        AS_PRINTED.but(count_test_moves=False).servo_config("5p").termination.max_iterations == 200
    )


@pytest.mark.parametrize(
    "changes",
    [
        {"gain": 0.0},
        {"gain": 1.5},
        {"noise_px": -1.0},
        {"camera_distance_mm": 0.0},
        {"max_iterations": 3},
        {"table1_average": "some"},
        {"table2_average": None},
        {"step_measure": "observed"},
    ],
)
def test_bad_settings_are_refused_with_the_key(changes):
    with pytest.raises(ConfigError) as err:
        PaperSettings(**changes)
    assert next(iter(changes)) in str(err.value)


def test_world_uses_the_settings(rng):
    s = REPRODUCED.but(travel_mm=100.0, target_spread_mm=0.0)
    world = s.world(3, 5, rng)
    assert world.n_cameras == 3 and world.n_runs == 5
    assert np.allclose(np.linalg.norm(world.tool - world.target, axis=1), 100.0)
    assert world.noise_px == s.noise_px
