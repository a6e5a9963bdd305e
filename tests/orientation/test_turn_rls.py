"""`km-rls-turn` (core/orientation/turn_rls.py): contrast rows linear in the rotation matrix."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from eyefuse.core.orientation import OrientationView
from eyefuse.core.orientation.turn_rls import TurnRLS, TurnRLSSettings
from eyefuse.core.orientation.views import turn_matrix
from eyefuse.core.status import Status
from eyefuse.errors import ConfigError
from eyefuse.experiments.beyond.orientation_runs import run_block
from eyefuse.methods import make_estimator
from eyefuse.servo import servo
from eyefuse.servo.pose import orientation_config
from eyefuse.sim import FAULTS, ParallelCamera, paper_cameras
from eyefuse.sim.pose import PoseSimWorld, axis_marks, sample_pose_scenario


def _parallel_cameras():
    R1 = 0.7 * np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
    R2 = 0.7 * np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    return [ParallelCamera(R, np.array([320.0, 240.0])) for R in (R1, R2)]


def test_turn_matrix_matches_scipy():
    rotvec = np.random.default_rng(1).normal(size=(300, 3)) * 60.0
    rotvec[:3] = [[0.0, 0.0, 0.0], [1e-9, 0.0, 0.0], [0.0, 2e-7, -1e-7]]  # the series branch
    want = Rotation.from_rotvec(rotvec, degrees=True).as_matrix()
    np.testing.assert_allclose(turn_matrix(rotvec), want, atol=1e-12)


def test_a_turn_carries_the_row_model_exactly():
    """Under a parallel projection c = tr(M) with M = Rᵀa vᵀ, and a body turn Δ maps M to
    Δᵀ M: the filter's prediction after any turn is the true contrast (noise-free)."""
    rng = np.random.default_rng(4)
    a, v = rng.normal(size=(2, 3))
    R = Rotation.random(random_state=5).as_matrix()
    est = TurnRLS()
    est.reset(1, 1)
    est.m[0, 0] = np.outer(R.T @ a, v).ravel()
    for turn in rng.normal(size=(5, 3)) * 40.0:
        est._predict(turn[None])
        R = R @ turn_matrix(turn)
        assert est.m[0, 0] @ np.eye(3).ravel() == pytest.approx(a @ R @ v, abs=1e-9)


def test_noise_free_parallel_world_ends_on_the_goal_from_far():
    """No noise, exact parallel cameras, frames 60° apart: the stage turns the tool's frame
    onto the target's (to 0.06° after 50 turns, 0.02° after 150: the filter's prior on
    the curvature fades as frames near the goal accumulate; `km-rls` 0.10° and 0.03°)."""
    rng = np.random.default_rng(3)
    scenario = sample_pose_scenario(40, rng, position_error_mm=5.0, rotation_error_deg=60.0)
    world = PoseSimWorld(_parallel_cameras(), scenario, axis_marks(), 0.0, rng)
    result = servo(OrientationView(world), TurnRLS(), orientation_config(20.0, health=None))
    assert np.all(result.status == Status.MAX_ITERATIONS)
    np.testing.assert_allclose(world.tool, scenario.start)  # turns about the tool point
    assert world.orientation_error_deg().max() < 0.08


@pytest.mark.parametrize("mode", ["dropout", "intermittent_dropout", "bumped", "wrong_matches"])
def test_a_failing_camera_does_not_crash_or_diverge(mode):
    rng = np.random.default_rng(2)
    cameras, scenario = paper_cameras(3, distance_mm=2200), sample_pose_scenario(60, rng)
    world = PoseSimWorld(cameras, scenario, axis_marks(), np.sqrt(5), rng, {0: FAULTS[mode]})
    result = servo(OrientationView(world), make_estimator("km-rls-turn"), orientation_config())
    assert not np.any(result.status == Status.DIVERGED)
    assert np.all(np.isfinite(world.orientation_error_deg()))
    assert np.median(world.orientation_error_deg()) < 1.5


def test_it_beats_km_rls_on_the_studys_runs():
    """The same 100 runs of the study's deciding cell (J = 2, σ = √5 px, θ = 20°): the
    curvature km-rls can only forget is worth more than the five extra unknowns a row."""
    block = run_block(2, math.sqrt(5), 20.0, range(100), 1, (1, 5), ("km-rls", "km-rls-turn"))
    final = {m: a[-1].mean() for m, a in block.angle_deg.items()}
    assert final["km-rls-turn"] < 0.97 * final["km-rls"]
    assert final["km-rls-turn"] > 0.9 * block.bound_deg["calibrated"][50].mean()


def test_bad_settings_are_refused_with_the_key():
    with pytest.raises(ConfigError, match="iterations"):
        TurnRLSSettings(iterations=0)
    with pytest.raises(ConfigError, match="max_step_deg"):
        TurnRLSSettings(max_step_deg=float("nan"))


def test_it_is_registered_for_turns_only():
    """The point servo's users cannot pick it: its model of a move is a turn's."""
    from eyefuse.methods import estimator_names, method_spec
    from eyefuse.scene.procedure import ProcedureConfig

    assert method_spec("km-rls-turn").moves == "turns"
    assert "km-rls-turn" not in estimator_names(moves="translations")
    assert "km-rls-turn" in estimator_names(moves="turns")
    with pytest.raises(ConfigError, match=r"procedure\.estimator"):
        ProcedureConfig(estimator="km-rls-turn")


def test_pose_servo_takes_it_for_the_orientation_stage():
    from eyefuse.servo.pose import pose_servo, turn_rls

    rng = np.random.default_rng(6)
    scenario = sample_pose_scenario(8, rng, position_error_mm=20.0, rotation_error_deg=30.0)
    world = PoseSimWorld(paper_cameras(2, distance_mm=2200), scenario, axis_marks(), 1.0, rng)
    result = pose_servo(world, lambda: make_estimator("km-rls"), turn_rls)
    assert len(result.stages) == 3
    assert np.all(world.orientation_error_deg() < 0.5)  # σ = 1 px; km-rls-rotation: 0.46°
