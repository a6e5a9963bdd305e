"""Whether the arm reaches the workspace box and the goal with the peg vertical.

The servo keeps the commanded tool point inside the procedure's box
(`ProcedureConfig.workspace_min_mm/max_mm`), so the box must lie inside what the arm
reaches with the peg held vertical (the orientation `SceneWorld` holds). The reach is
judged by the scene's own inverse kinematics (`Arm.ik`) at the box's corners and on a
grid of points through it, each solved from the nearest point solved before (starting
at the start position), as the servo's moves would approach it. A box whose sampled
points all solve is taken as reachable: points between the samples are not checked.
"""

from __future__ import annotations

import functools
import itertools
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from eyefuse._optional import import_mujoco
from eyefuse.errors import ConfigError
from eyefuse.scene.arm import Q_SEED, Arm, IKError
from eyefuse.scene.frames import R_TASK, task_to_world
from eyefuse.scene.mjcf import build_mjcf

if TYPE_CHECKING:
    from eyefuse.scene.config import DemoConfig, SceneConfig

__all__ = ["box_points", "check_reach", "reach_errors"]

FloatArray = NDArray[np.float64]

GRID = 5
"""Grid points per axis sampled through the box (the 8 corners among them)."""


def box_points(lo: FloatArray, hi: FloatArray, n: int = GRID) -> FloatArray:
    """(n³, 3) a grid of points through the box [lo, hi], corners included, mm."""
    axes = [np.linspace(lo[i], hi[i], n) for i in range(3)]
    return np.array(list(itertools.product(*axes)), dtype=float)


def reach_errors(scene: SceneConfig, points_mm: FloatArray) -> FloatArray:
    """How far the arm stays from each task-frame point with the peg vertical, mm.

    Args:
        scene: the scene (its arm, task origin and start position).
        points_mm: (N, 3) task-frame points, mm.

    Returns:
        (N,) 0 where the inverse kinematics reached the point, else the distance the
        tool point stayed away, mm (NaN where it failed on the orientation alone).
    """
    return _reach_errors(scene, tuple(map(tuple, np.asarray(points_mm, dtype=float)))).copy()


@functools.lru_cache(maxsize=16)
def _reach_errors(scene: SceneConfig, points: tuple[tuple[float, ...], ...]) -> FloatArray:
    mj = import_mujoco()
    model = mj.MjModel.from_xml_string(build_mjcf(scene))
    arm = Arm(mj, model, mj.MjData(model))
    arm.orientation = R_TASK.copy()
    pts = np.array(points, dtype=float).reshape(-1, 3)
    start = np.asarray(scene.start_mm, dtype=float)
    q_start = Q_SEED
    try:
        q_start = arm.ik(task_to_world(start, scene.task_origin_mm), Q_SEED)
    except IKError:
        pass  # the start itself is judged below when it is among the points
    errors = np.zeros(len(pts))
    solved_at: list[FloatArray] = [start]
    solved_q: list[FloatArray] = [q_start]
    for i in np.argsort(np.linalg.norm(pts - start, axis=1), kind="stable"):
        nearest = int(np.argmin(np.linalg.norm(np.array(solved_at) - pts[i], axis=1)))
        try:
            q = arm.ik(task_to_world(pts[i], scene.task_origin_mm), solved_q[nearest])
        except IKError as error:
            errors[i] = error.remaining_mm if error.remaining_mm > 1e-3 else np.nan
        else:
            solved_at.append(pts[i])
            solved_q.append(q)
    return errors


def _where(points: FloatArray, errors: FloatArray) -> str:
    return ", ".join(
        f"{np.round(p, 1).tolist()} ({'orientation' if np.isnan(e) else f'{e:.0f} mm short'})"
        for p, e in zip(points, errors, strict=True)
    )


def check_reach(config: DemoConfig) -> None:
    """Refuse a procedure whose box, start or goal the arm cannot reach, before moving.

    Checks, in this order: the start and the goal (target + Δc, the hole plus
    `procedure.goal_offset_mm`) lie inside the box; the goal is reachable with the peg
    vertical; the box's corners and a `GRID`³ grid through it are. "Short" in the
    messages is how far from the point the inverse kinematics gave up.

    Raises:
        ConfigError: naming the key, the value, and which points are out of the box or
            of reach (by how much).
    """
    scene, proc = config.scene, config.procedure
    lo = np.asarray(proc.workspace_min_mm, dtype=float)
    hi = np.asarray(proc.workspace_max_mm, dtype=float)
    goal = np.asarray(scene.hole_mm, dtype=float) + np.asarray(proc.goal_offset_mm, dtype=float)
    box = f"the box {lo.tolist()}..{hi.tolist()} mm"
    for key, value, point in (
        ("scene.start_mm", scene.start_mm, np.asarray(scene.start_mm, dtype=float)),
        ("procedure.goal_offset_mm", proc.goal_offset_mm, goal),
    ):
        if not np.all((lo <= point) & (point <= hi)):
            what = "the goal hole_mm + goal_offset_mm = " if key.endswith("offset_mm") else ""
            raise ConfigError(
                key, value, f"{what}{np.round(point, 1).tolist()} mm inside {box} (the servo "
                "keeps the tool in the box: it would stop at the wall, not at the goal)"
            )  # fmt: skip
    goal_error = reach_errors(scene, goal[None])
    if goal_error[0] != 0:
        raise ConfigError(
            "procedure.goal_offset_mm",
            proc.goal_offset_mm,
            f"a goal the arm reaches with the peg vertical: {_where(goal[None], goal_error)}",
        )
    points = box_points(lo, hi)
    errors = reach_errors(scene, points)
    missed = errors != 0
    if missed.any():
        corner = missed & np.all((points == lo) | (points == hi), axis=1)
        raise ConfigError(
            "procedure.workspace_min_mm/workspace_max_mm",
            (proc.workspace_min_mm, proc.workspace_max_mm),
            f"a box the arm reaches with the peg vertical: {int(missed.sum())} of "
            f"{len(points)} sampled points are out of reach, "
            f"{int(corner.sum())} of the 8 corners: "
            f"{_where(points[corner], errors[corner]) or 'none'}",
        )
