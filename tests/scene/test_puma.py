"""The arm: DH forward kinematics against Corke's published PUMA 560, and the MuJoCo model."""

import numpy as np
import pytest

from eyefuse.scene.mjcf import TOOL_POINT_M
from eyefuse.scene.puma import PUMA560, dh_fk

pytestmark = pytest.mark.scene

# Corke, Robotics Toolbox, Puma560 (standard DH): p560.fkine(qz) and p560.fkine(qn)
QZ = np.zeros(6)
QN = np.array([0.0, np.pi / 4, np.pi, 0.0, np.pi / 4, 0.0])
FK_QZ = np.array([[1, 0, 0, 0.4521], [0, 1, 0, -0.15005], [0, 0, 1, 0.4318], [0, 0, 0, 1]])
FK_QN = np.array([[0, 0, 1, 0.5963], [0, 1, 0, -0.15005], [-1, 0, 0, -0.01435], [0, 0, 0, 1]])


@pytest.mark.parametrize(("q", "expected"), [(QZ, FK_QZ), (QN, FK_QN)])
def test_dh_fk_matches_the_published_puma560(q, expected):
    np.testing.assert_allclose(dh_fk(PUMA560, q), expected, atol=5e-5)


def test_mujoco_model_matches_dh_fk_and_limits(world):
    import mujoco

    m = world.model
    np.testing.assert_allclose(m.jnt_range, np.array(PUMA560.qlim), atol=1e-5)
    scratch = mujoco.MjData(m)
    site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool_point")
    rng = np.random.default_rng(0)
    lo, hi = np.array(PUMA560.qlim).T
    for _ in range(20):
        q = rng.uniform(lo, hi)
        scratch.qpos[:] = q
        mujoco.mj_kinematics(m, scratch)
        pose = dh_fk(PUMA560, q)
        np.testing.assert_allclose(
            scratch.site_xpos[site], pose[:3, 3] + TOOL_POINT_M * pose[:3, 2], atol=1e-9
        )
        np.testing.assert_allclose(scratch.site_xmat[site].reshape(3, 3), pose[:3, :3], atol=1e-9)


def test_ik_reaches_the_paper_positions_within_limits(world):
    from eyefuse.scene.frames import task_to_world

    cfg = world.config
    for p in (cfg.start_mm, np.add(cfg.hole_mm, (0, 0, -50))):
        target = task_to_world(p, cfg.task_origin_mm)
        q = world.arm.ik(target, world.data.qpos.copy())
        lo, hi = np.array(PUMA560.qlim).T
        assert np.all((q > lo) & (q < hi))
        pose = dh_fk(PUMA560, q)
        np.testing.assert_allclose(pose[:3, 3] + TOOL_POINT_M * pose[:3, 2], target, atol=1e-6)
        np.testing.assert_allclose(pose[:3, 2], [0, 0, -1], atol=1e-6)  # peg straight down


def test_move_is_relative_cartesian_and_settles(world):
    before = world.position_mm()[0]
    world.move(np.array([[10.0, -5.0, 8.0]]), np.array([True]))
    after = world.position_mm()[0]
    np.testing.assert_allclose(after - before, [10.0, -5.0, 8.0], atol=0.02)
    np.testing.assert_allclose(world.tool_true_mm(), after, atol=1e-6)
    assert np.max(np.abs(world.data.qvel)) < 1e-3
    world.move(np.array([[5.0, 5.0, 5.0]]), np.array([False]))  # inactive: no motion
    np.testing.assert_allclose(world.position_mm()[0], after, atol=1e-9)
    world.move(np.array([[-10.0, 5.0, -8.0]]), np.array([True]))
