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

__all__ = [
    "MAX_ABS_PX",
    "Observation",
    "PointsObservation",
    "PoseWorld",
    "World",
    "WorldWrapper",
    "check_observation",
    "check_position",
]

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

    def where(self, runs: BoolArray, other: Observation) -> Observation:
        """This frame with the runs `runs` (B,) taken from `other` (the same B and J)."""
        return Observation(
            np.where(runs[:, None, None], other.tool_px, self.tool_px),
            np.where(runs[:, None, None], other.target_px, self.target_px),
            np.where(runs[:, None], other.tool_valid, self.tool_valid),
            np.where(runs[:, None], other.target_valid, self.target_valid),
        )


@dataclass(frozen=True)
class PointsObservation:
    """One frame of K track points on the tool and K on the target, every camera and run.

    Attributes:
        tool_px: (B, J, K, 2) image of tool point k in camera j, px.
        target_px: (B, J, K, 2) image of target point k, px.
        tool_valid: (B, J, K) whether camera j saw tool point k (each point its own).
        target_valid: (B, J, K) the same for the target points.
    """

    tool_px: FloatArray
    target_px: FloatArray
    tool_valid: BoolArray
    target_valid: BoolArray


def check_observation(obs: Observation, B: int, J: int) -> Observation:
    """Refuse malformed observations; mark non-finite or absurd pixels invalid (NaN).

    Each point is judged on its own: a garbage target pixel leaves the tool valid. A
    pixel value never raises: NaN, inf or beyond `MAX_ABS_PX` makes that point invalid
    for that frame.

    Raises:
        MeasurementError: an array of the wrong shape (B runs, J cameras expected), a
            validity that is not boolean (NaN, -1, 0/1 ints, floats or the string
            "False" would otherwise count as valid), or pixels that are not real numbers.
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
        dtype = np.asarray(arr).dtype
        if name.endswith("_valid") and dtype != np.bool_:
            raise MeasurementError(
                f"observation {name} has dtype {dtype}, expected bool (a numpy bool array: "
                "True where the camera saw the point); NaN, -1, 0/1 or 'False' are refused, "
                "not guessed"
            )
        if name.endswith("_px") and not (
            np.issubdtype(dtype, np.floating) or np.issubdtype(dtype, np.integer)
        ):
            raise MeasurementError(
                f"observation {name} has dtype {dtype}, expected real numbers (float or int "
                "pixels; NaN where not seen)"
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


def check_position(position: object, B: int) -> FloatArray:
    """The robot's reported tool position as a finite (B, 3) float array.

    Args:
        position: what `World.position_mm()` returned.
        B: the world's runs.

    Returns:
        (B, 3) float64, mm (a fresh array: the world cannot change it afterwards).

    Raises:
        MeasurementError: not a real (B, 3) array, or not finite somewhere (the robot's
            position is unknown: nothing may be moved relative to it).
    """
    arr = np.asarray(position)
    if arr.shape != (B, 3):
        raise MeasurementError(
            f"position_mm() has shape {arr.shape}, expected ({B}, 3) (B={B} runs, x y z in mm)"
        )
    if (isinstance(position, np.ndarray) and position.dtype == np.bool_) or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise MeasurementError(f"position_mm() has dtype {arr.dtype}, expected real numbers (mm)")
    out = np.array(arr, dtype=float)
    finite = np.isfinite(out).all(axis=1)
    if not finite.all():
        b = int(np.argmin(finite))
        raise MeasurementError(
            f"position_mm() of run {b} is {out[b].tolist()}: the robot's reported position "
            "must be finite (is an encoder disconnected?)"
        )
    return out


@runtime_checkable
class World(Protocol):
    """What the servo loop talks to: a simulator, a physics scene or a real robot.

    A world may also tell whether its robot can make a move before it is asked to:
    `can_move(delta_mm, active) -> (B,) bool` (its joint limits, singularities; nothing
    moves), and a `PoseWorld` `can_rotate(rotvec_deg, active)` for its turns. The servo
    then makes a test move the other way round where the robot cannot make it one way
    (as where the workspace box allows only one: `servo.test_moves`); a world without
    them is taken to reach every move inside the box.
    """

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


@runtime_checkable
class PoseWorld(World, Protocol):
    """A world whose tool carries K track points and turns (issue 11): the `World`
    methods move and show point 0 (the tool point); these add the other points and
    rotations."""

    @property
    def n_points(self) -> int:
        """K, the track points of each mark (point 0 is the tool/target point)."""
        ...

    def observe_points(self) -> PointsObservation:
        """Take one frame of every track point from every camera."""
        ...

    def rotate(self, rotvec_deg: FloatArray, active: BoolArray) -> None:
        """Turn the tool about the tool point by `rotvec_deg` (B, 3), a rotation vector in
        the tool's own frame, degrees; only `active` (B,) runs turn."""
        ...

    def orientation(self) -> FloatArray:
        """(B, 3, 3) the tool's orientation (tool to base) as the robot reports it."""
        ...


class WorldWrapper:
    """A world that changes part of another's behaviour and hands the rest on (the way
    Gymnasium's `Wrapper` does): a misbehaving arm, swapped camera cables, a watchdog.

    Every `World` method and property goes to `world` unless a subclass overrides it;
    other attributes (a simulator's `residual_mm`, `target`, ...) stay reachable too.
    """

    def __init__(self, world: World) -> None:
        self.world = world

    @property
    def n_runs(self) -> int:
        return self.world.n_runs

    @property
    def n_cameras(self) -> int:
        return self.world.n_cameras

    def observe(self) -> Observation:
        return self.world.observe()

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        self.world.move(delta_mm, active)

    def position_mm(self) -> FloatArray:
        return self.world.position_mm()

    def __getattr__(self, name: str) -> object:
        if name == "world":  # not set yet (during unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.world, name)
