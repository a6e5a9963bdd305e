"""The arm's inverse kinematics on full 6-DOF poses, against MuJoCo's forward kinematics.

The poses are drawn as the forward kinematics of random joint angles within the limits,
so every one is reachable; a solution counts only where MuJoCo puts the tool point site
at the pose (the oracle is MuJoCo's kinematics, not the code under test).
"""

import numpy as np
import pytest

from eyefuse.scene.arm import Q_SEED, Arm, IKError
from eyefuse.scene.puma import PUMA560, dh_fk, wrist_ik

pytestmark = pytest.mark.scene

LO, HI = np.array(PUMA560.qlim).T


def site_pose(arm: Arm, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's tool point site position (m) and orientation at joints q."""
    import mujoco

    data = mujoco.MjData(arm.model)
    data.qpos[:] = q
    mujoco.mj_kinematics(arm.model, data)
    site = mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_SITE, "tool_point")
    return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()


def rotation_deg(A: np.ndarray, B: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(A.T @ B) - 1) / 2, -1, 1))))


def test_closed_form_solutions_reach_random_flange_poses():
    rng = np.random.default_rng(11)
    counts = []
    for _ in range(300):
        q = rng.uniform(LO, HI)
        pose = dh_fk(PUMA560, q)
        solutions = wrist_ik(PUMA560, pose)
        counts.append(len(solutions))
        assert len(solutions) >= 1, q
        for s in solutions:
            assert np.all((s >= LO - 1e-12) & (s <= HI + 1e-12))
            np.testing.assert_allclose(dh_fk(PUMA560, s), pose, atol=1e-8)
        # the drawn joints are among them, up to whole turns (q5 = 0 aside)
        if abs(np.sin(q[4])) > 1e-3:
            wrapped = np.angle(np.exp(1j * (solutions - q)))
            assert np.min(np.max(np.abs(wrapped), axis=1)) < 1e-7
    assert max(counts) == 8  # shoulder x elbow x wrist, where the limits allow all


def test_out_of_reach_has_no_solution():
    far = np.eye(4)
    far[:3, 3] = (1.5, 0.2, 0.3)  # beyond the arm's 0.88 m reach
    assert wrist_ik(PUMA560, far).shape == (0, 6)


def test_ik_reaches_random_full_poses_from_the_fixed_seed(world):
    arm = world.arm
    rng = np.random.default_rng(3)
    reached_by_dls = 0
    for _ in range(200):
        p, R = site_pose(arm, rng.uniform(LO, HI))
        q_dls, _ = arm._damped_least_squares(p, R, Q_SEED, 1e-7, 200)
        reached_by_dls += q_dls is not None
        q = arm.ik(p, Q_SEED, orientation=R)
        assert np.all((q >= LO - 1e-9) & (q <= HI + 1e-9))
        p_got, R_got = site_pose(arm, q)
        assert np.linalg.norm(p_got - p) < 1e-6
        assert rotation_deg(R_got, R) < 1e-4
    assert reached_by_dls < 200  # the local minima the closed-form seeds are for


def test_ik_stays_on_the_guess_branch_for_small_moves(world):
    """A waypoint next to the current joints is solved from them (no jump to another
    branch of the closed form)."""
    arm = world.arm
    q0 = world.data.qpos.copy()
    p0, R0 = site_pose(arm, q0)
    q = arm.ik(p0 + np.array([0.005, -0.003, 0.004]), q0, orientation=R0)
    assert np.max(np.abs(q - q0)) < 0.05


def test_unreachable_tool_pose_is_a_clear_error(world):
    with pytest.raises(IKError, match="cannot reach") as info:
        world.arm.ik(np.array([1.6, 0.0, 0.2]), Q_SEED)
    assert info.value.remaining_mm > 500


def test_a_move_is_asked_about_before_it_is_made(world):
    """`can_move_by` runs the move's own inverse kinematics and moves nothing; the scene
    world answers per run, in the task frame, and True for a run that does not move."""
    arm = world.arm
    q, ctrl = world.data.qpos.copy(), world.data.ctrl.copy()
    assert arm.can_move_by(np.array([0.01, 0.0, -0.01]))
    assert not arm.can_move_by(np.array([2.0, 0.0, 0.0]))  # 2 m: out of reach
    turned = arm.orientation @ np.diag([1.0, -1.0, -1.0])  # the peg pointing up
    assert not arm.can_move_by(np.zeros(3), orientation=turned)
    np.testing.assert_array_equal(world.data.qpos, q)
    np.testing.assert_array_equal(world.data.ctrl, ctrl)
    assert world.can_move(np.array([[0.0, 0.0, 10.0]]), np.array([True])).tolist() == [True]
    assert world.can_move(np.array([[3000.0, 0.0, 0.0]]), np.array([True])).tolist() == [False]
    assert world.can_move(np.array([[3000.0, 0.0, 0.0]]), np.array([False])).tolist() == [True]
