"""Settings that each pass but contradict each other are refused before anything moves."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from eyefuse.core.safety import SafetyLimits
from eyefuse.core.termination import MAX_ITERATIONS, CartesianStep, Termination
from eyefuse.errors import ConfigError, RankDeficientError
from eyefuse.servo import ServoConfig
from eyefuse.servo import memory as servo_memory
from eyefuse.servo.config import check_world, halving_gain
from eyefuse.servo.memory import ResourceError, servo_memory_bytes
from eyefuse.sim import SimWorld
from eyefuse.sim.scenario import Scenario


def test_a_step_limit_under_d3_is_refused_naming_both():
    with pytest.raises(ConfigError, match=r"safety\.max_step_mm.*d3 = 5 mm"):
        ServoConfig(safety=SafetyLimits(max_step_mm=4.0))
    with pytest.raises(ConfigError, match="max_step_mm"):  # equal: capped just below d3
        ServoConfig(termination=Termination.parse("3mm"), safety=SafetyLimits(max_step_mm=3.0))
    ServoConfig(termination=Termination.parse("3mm"), safety=SafetyLimits(max_step_mm=3.5))
    ServoConfig(termination=Termination.parse("2p"), safety=SafetyLimits(max_step_mm=1.0))


def test_a_gain_that_cannot_halve_the_error_in_i_max_moves_is_refused():
    with pytest.raises(ConfigError, match=r"gain.*s >= 0\.00346.*I_max = 200"):
        ServoConfig(gain=0.001)
    s = halving_gain(200)
    assert (1 - s) ** 200 == pytest.approx(0.5)
    ServoConfig(gain=0.004)  # (1 - 0.004)^200 = 0.45: halves it
    # the same gain passes with enough iterations
    ServoConfig(gain=0.001, termination=Termination.parse("5p|5mm", 1000))


def test_test_moves_needing_more_than_max_pieces_are_refused():
    limits = SafetyLimits(max_step_mm=0.01, max_pieces=100)  # at most 1 mm a test move
    with pytest.raises(ConfigError, match=r"safety\.max_step_mm.*max_pieces = 100"):
        ServoConfig(termination=Termination.parse("2p"), safety=limits)
    short = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    ServoConfig(test_moves_mm=short, termination=Termination.parse("2p"), safety=limits)


@pytest.mark.parametrize("value", [0, -1, True, 2.0, 200.5, MAX_ITERATIONS + 1, 10**9])
def test_i_max_must_be_a_sane_integer(value):
    with pytest.raises(ConfigError, match="max_iterations"):
        Termination.parse("5p|5mm", value)


@pytest.mark.parametrize("count", [0, True, 2.5])
def test_d3_count_must_be_an_integer(count):
    with pytest.raises(ConfigError, match="cartesian_step_count"):
        CartesianStep(3.0, count)


def _world(n_runs: int, n_cameras: int = 2) -> SimWorld:
    from eyefuse.sim.placements import paper_cameras

    start = np.tile([0.0, 0.0, 375.0], (n_runs, 1))
    return SimWorld(
        paper_cameras(n_cameras), Scenario(start, np.zeros((n_runs, 3))), 1.0,
        np.random.default_rng(0),
    )  # fmt: skip


def test_a_world_with_no_runs_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"scenario\.start.*B >= 1"):
        _world(0)
    with pytest.raises(ConfigError, match=r"world\.n_runs"):
        check_world(ServoConfig(), 0, 3)
    with pytest.raises(ConfigError, match=r"world\.n_runs"):
        check_world(ServoConfig(), 2.0, 3)


def test_fewer_than_two_cameras_is_a_clear_error():
    with pytest.raises(RankDeficientError, match="at least two cameras"):
        check_world(ServoConfig(), 5, 1)
    with pytest.raises(ConfigError, match="cameras"):
        SimWorld([], Scenario(np.ones((1, 3)), np.zeros((1, 3))), 1.0, np.random.default_rng(0))


def test_memory_beyond_what_is_available_is_refused_naming_both_numbers(monkeypatch):
    world = _world(10)
    config = ServoConfig(termination=Termination.parse("5p|5mm", MAX_ITERATIONS))
    need = config.memory_bytes(10, 2)
    monkeypatch.setattr(servo_memory, "available_memory", lambda: need - 1)
    with pytest.raises(ResourceError, match=rf"{need} bytes.*{need - 1} bytes"):
        check_world(config, world.n_runs, world.n_cameras)
    monkeypatch.setattr(servo_memory, "available_memory", lambda: need)
    check_world(config, world.n_runs, world.n_cameras)
    monkeypatch.setattr(servo_memory, "available_memory", lambda: None)  # unknown: no check
    check_world(config, 10**9, 6)


def test_the_memory_estimate_counts_what_the_servo_keeps():
    from eyefuse.core.estimators.least_squares import LeastSquares
    from eyefuse.servo import servo

    B, J, K = 200, 3, 40
    world = _world(B, J)
    config = ServoConfig(termination=Termination((), K))  # only I_max: K rows for all
    result = servo(world, LeastSquares(), config)
    log = result.log
    kept = sum(getattr(log, f).nbytes for f in log.__dataclass_fields__)
    kept += K * B * 3 * 8 + 2 * result.trajectory_mm.nbytes  # steps; trajectory list + stack
    estimate = config.memory_bytes(B, J)
    assert kept <= estimate < 2 * kept


def test_the_estimate_grows_linearly_with_runs_and_iterations():
    one = servo_memory_bytes(1000, 6, 201)
    assert servo_memory_bytes(2000, 6, 201) == 2 * one
    assert servo_memory_bytes(1000, 6, 402) < 2.1 * one


def test_a_tiny_step_limit_never_hangs():
    """SafetyLimits(max_step_mm=1e-300) cut the test moves into 5e301 pieces (hung
    forever), and a limit a hair above MIN_STEP_MM into 50 000 pieces each; now every
    step limit whose test moves would need more than max_pieces is refused at once."""
    script = textwrap.dedent(
        """
        import numpy as np
        from eyefuse.core.estimators.least_squares import LeastSquares
        from eyefuse.core.safety import SafetyLimits
        from eyefuse.core.termination import Termination
        from eyefuse.errors import ConfigError
        from eyefuse.servo import ServoConfig, servo
        from eyefuse.sim import SimWorld
        from eyefuse.sim.placements import paper_cameras
        from eyefuse.sim.scenario import Scenario
        for step in (1e-300, 1e-9, 1e-3, 0.04):
            try:
                config = ServoConfig(
                    termination=Termination.parse("2p"), safety=SafetyLimits(max_step_mm=step)
                )
                world = SimWorld(paper_cameras(), Scenario(np.ones((1, 3)) * 100, np.zeros((1, 3))),
                                 1.0, np.random.default_rng(0))
                servo(world, LeastSquares(), config)
            except ConfigError as error:
                assert "max_step_mm" in str(error), error
            else:
                raise AssertionError(f"max_step_mm={step} was accepted")
        print("refused")
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=20
    )
    assert done.returncode == 0, done.stderr
    assert "refused" in done.stdout
