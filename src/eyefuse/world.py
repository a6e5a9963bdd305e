"""The World protocol: everything the servo loop may ask of a robot with cameras.

A world holds B independent runs (B = 1 for a physical robot, B = 1000 for a Monte
Carlo study) and J cameras. The controller sees only what `observe` returns and the
moves it commands itself; true camera models and true positions stay inside the world.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Observation", "World"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class Observation:
    """One frame from every camera, for every run.

    Attributes:
        tool_px: (B, J, 2) image of the tool point m in each camera, px (u right, v down).
        target_px: (B, J, 2) image of the target point g in each camera, px.
        valid: (B, J) False where camera j saw nothing usable in run b this frame; the
            pixel values there are meaningless (they may be NaN) and carry zero weight.
    """

    tool_px: FloatArray
    target_px: FloatArray
    valid: BoolArray

    @property
    def n_runs(self) -> int:
        return int(self.tool_px.shape[0])

    @property
    def n_cameras(self) -> int:
        return int(self.tool_px.shape[1])


@runtime_checkable
class World(Protocol):
    """What the servo loop talks to: a simulator, a physics scene or a real robot."""

    @property
    def n_runs(self) -> int:
        """B, the number of independent runs this world carries."""
        ...

    @property
    def n_cameras(self) -> int:
        """J, the number of cameras."""
        ...

    def observe(self) -> Observation:
        """Take one frame from every camera (a fresh measurement, with its own noise)."""
        ...

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        """Move the tool point by `delta_mm` (B, 3), robot base frame, mm.

        Only runs with `active` (B,) True move; the others stay where they are.
        """
        ...

    def position_mm(self) -> FloatArray:
        """(B, 3) the tool point as the robot's own joint encoders report it, base frame, mm.

        Proprioception, not vision: the servo uses it only for the workspace safety box.
        """
        ...
