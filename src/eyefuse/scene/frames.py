"""Task frame (the paper's robot frame, z down, mm) <-> MuJoCo world = DH frame 0 (z up, m).

``p_world = (task_origin_mm + R_TASK @ p_task) / 1000`` with ``R_TASK = diag(1, -1, -1)``
(a half turn about x_0). R_TASK is its own inverse.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["R_TASK", "task_to_world", "world_to_task"]

FloatArray = NDArray[np.float64]

R_TASK: FloatArray = np.diag([1.0, -1.0, -1.0])
"""Rotation of the task frame in the world frame (columns: task axes in world coordinates)."""


def task_to_world(
    p_task_mm: FloatArray | Sequence[float], origin_mm: Sequence[float]
) -> FloatArray:
    """(..., 3) task-frame points, mm -> world-frame points, m."""
    p = np.asarray(p_task_mm, dtype=float)
    return (np.asarray(origin_mm, dtype=float) + p @ R_TASK.T) / 1000.0


def world_to_task(
    p_world_m: FloatArray | Sequence[float], origin_mm: Sequence[float]
) -> FloatArray:
    """(..., 3) world-frame points, m -> task-frame points, mm."""
    p = np.asarray(p_world_m, dtype=float) * 1000.0 - np.asarray(origin_mm, dtype=float)
    return p @ R_TASK  # R_TASK is symmetric and its own inverse
