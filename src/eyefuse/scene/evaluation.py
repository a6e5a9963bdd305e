"""Where the final error comes from: ground-truth diagnostics of one approach (evaluation only).

When the servo stops, the tool point m misses the goal g + dc by e = m - (g + dc). In each
camera j the true image error splits exactly into three measured parts,

    P_j(m) - P_j(g + dc) = (f_m - f_goal) + (f_goal - P_j(g + dc)) - (f_m - P_j(m)),

where f_m is the tracked tool image, f_goal = f_g + R^j dc the controller's goal image and
P_j the true projection: the error the controller still saw when it stopped (*stop*), the
error of its goal image (*goal image*: the target's tracking and R^j dc), and the error of
the tracked tool point (*tool mark*). Mapping each through the pseudo-inverse of the true
image Jacobian at m gives its share of e in mm; the three shares sum to e (to first order).

The goal-image share splits once more, with the tracked target f_g of the last frame:
(f_g - P_j(g)) is the target mark's error (*target mark*), and the rest,
(f_goal - f_g) - (P_j(g + dc) - P_j(g)), is the error of the projected goal offset
R^j dc (*goal offset*); they sum to the goal-image share exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from .config import SceneConfig


__all__ = ["ErrorBudget", "error_budget"]

FloatArray = NDArray[np.float64]


class _Scene(Protocol):
    """What the budget reads of a scene world (`SceneWorld`, `KeyedWorld`)."""

    config: SceneConfig

    @property
    def n_cameras(self) -> int: ...

    def tool_true_mm(self) -> FloatArray: ...

    def project_true(self, j: int, p_task_mm: FloatArray) -> FloatArray: ...


@dataclass(frozen=True)
class ErrorBudget:
    """Shares of the final 3D error, task frame, mm (each (3,)); they sum to `total_mm`.

    Attributes:
        stop_mm: what the controller still saw in the images when it stopped.
        goal_image_mm: the error of its goal images (target tracking and R dc).
        tool_mark_mm: the tracked tool point's offset from the ball centre's image.
        total_mm: the sum, equal to m - (g + dc) to first order.
        target_mark_mm: the part of `goal_image_mm` due to the tracked target's error.
        goal_offset_mm: the rest of `goal_image_mm`: the error of the projected R dc.
    """

    stop_mm: FloatArray
    goal_image_mm: FloatArray
    tool_mark_mm: FloatArray
    total_mm: FloatArray
    target_mark_mm: FloatArray
    goal_offset_mm: FloatArray


def error_budget(
    world: _Scene,
    tool_px: FloatArray,
    goal_px: FloatArray,
    goal_mm: FloatArray,
    valid: NDArray[np.bool_],
    target_px: FloatArray | None = None,
    target_mm: FloatArray | None = None,
) -> ErrorBudget:
    """Split the final error of an approach into its sources.

    Args:
        world: the scene, with the arm where the approach stopped.
        tool_px: (J, 2) tracked tool image in the last frame, px.
        goal_px: (J, 2) the controller's goal image in the last iteration, px.
        goal_mm: (3,) the true goal g + dc, task frame, mm.
        valid: (J,) the cameras the servo used in the end (seen in the last frame and
            weighted > 0); the others are left out.
        target_px: (J, 2) the tracked target in the last frame, px (default: the
            world's last observation); it splits the goal-image share.
        target_mm: (3,) the point the target's tracking aims at, task frame, mm (default:
            the hole's centre; the ring's centre with `marking.centres = "outline"`).
    """
    m = world.tool_true_mm()
    cams = [j for j in range(world.n_cameras) if valid[j]]
    if target_px is None:
        target_px = world.observations[-1].target_px[0]  # type: ignore[attr-defined]
    tool_px, goal_px, target_px = tool_px[cams], goal_px[cams], target_px[cams]
    jac = np.vstack(
        [
            np.stack(
                [
                    (world.project_true(j, m + d)[0] - world.project_true(j, m - d)[0]) / 2
                    for d in np.eye(3)
                ],
                axis=1,
            )
            for j in cams
        ]
    )
    pinv = np.linalg.pinv(jac)
    true_m = np.stack([world.project_true(j, m)[0] for j in cams])
    true_goal = np.stack([world.project_true(j, goal_mm)[0] for j in cams])
    aim = np.asarray(world.config.hole_mm if target_mm is None else target_mm, dtype=float)
    true_target = np.stack([world.project_true(j, aim)[0] for j in cams])
    stop = pinv @ (tool_px - goal_px).ravel()
    goal = pinv @ (goal_px - true_goal).ravel()
    tool = -pinv @ (tool_px - true_m).ravel()
    target = pinv @ (target_px - true_target).ravel()
    return ErrorBudget(stop, goal, tool, stop + goal + tool, target, goal - target)
