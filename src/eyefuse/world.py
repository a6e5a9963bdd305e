"""The World protocol: everything the servo loop may ask of a robot with cameras.

A world holds B independent runs (B = 1 for a physical robot, B = 1000 for a Monte
Carlo study) and J cameras. The controller sees only what `observe` returns and the
moves it commands itself; true camera models and true positions stay inside the world.
Everything the loop receives from a world passes `check_observation`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from .errors import MeasurementError

__all__ = ["MAX_ABS_PX", "Observation", "World", "check_observation"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

MAX_ABS_PX = 1e6
"""Pixel coordinates beyond this magnitude are garbage: invalid, like NaN."""


@dataclass(frozen=True)
class Observation:
    """One frame from every camera, for every run.

    Attributes:
        tool_px: (B, J, 2) image of the tool point m in each camera, px (u right, v down).
        target_px: (B, J, 2) image of the target point g in each camera, px.
        tool_valid: (B, J) False where camera j did not see the tool in run b this frame;
            the tool pixels there are meaningless (they may be NaN) and carry zero weight.
        target_valid: (B, J) the same for the target (None: as `tool_valid`, for a
            world that tells only whether the camera saw both).
    """

    tool_px: FloatArray
    target_px: FloatArray
    tool_valid: BoolArray
    target_valid: BoolArray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.target_valid is None:
            object.__setattr__(self, "target_valid", self.tool_valid)

    @property
    def valid(self) -> BoolArray:
        """(B, J) cameras that saw both points: the image error z is usable there."""
        return self.tool_valid & self.target_valid

    @property
    def n_runs(self) -> int:
        return int(self.tool_px.shape[0])

    @property
    def n_cameras(self) -> int:
        return int(self.tool_px.shape[1])


def check_observation(obs: Observation, B: int, J: int) -> Observation:
    """Refuse malformed observations; mark non-finite or absurd pixels invalid (NaN).

    Each point is judged on its own: a garbage target pixel leaves the tool valid.

    Raises:
        MeasurementError: an array of the wrong shape (B runs, J cameras expected).
    """
    for name, arr, shape in (
        ("tool_px", obs.tool_px, (B, J, 2)),
        ("target_px", obs.target_px, (B, J, 2)),
        ("tool_valid", obs.tool_valid, (B, J)),
        ("target_valid", obs.target_valid, (B, J)),
    ):
        if np.shape(arr) != shape:
            raise MeasurementError(
                f"observation {name} has shape {np.shape(arr)}, expected {shape} "
                f"(B={B} runs, J={J} cameras)"
            )
    tool, tool_valid = _checked_point(obs.tool_px, obs.tool_valid)
    target, target_valid = _checked_point(obs.target_px, obs.target_valid)
    return Observation(tool, target, tool_valid, target_valid)


def _checked_point(px: FloatArray, valid: BoolArray) -> tuple[FloatArray, BoolArray]:
    """Pixels (B, J, 2) NaN where invalid, and the validity (B, J) of finite sane ones."""
    px = np.asarray(px, dtype=float)
    valid = np.array(valid, dtype=bool)
    with np.errstate(invalid="ignore"):
        # the common frame, every pixel finite and sane, is told by one flat reduction
        # (NaN fails it); then nan_to_num is not needed
        if not np.abs(px).max(initial=0.0) <= MAX_ABS_PX:
            valid &= np.all(np.abs(px) <= MAX_ABS_PX, axis=-1)
            px = np.nan_to_num(px)
    nan = 0.0 if valid.all() else np.where(valid[..., None], 0.0, np.nan)
    return px + nan, valid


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

        Only runs with `active` (B,) True move; the others stay where they are. The
        arrays are the world's own copies.
        """
        ...

    def position_mm(self) -> FloatArray:
        """(B, 3) the tool point as the robot's own joint encoders report it, base frame, mm.

        Proprioception, not vision: the servo uses it only for the workspace safety box.
        """
        ...
