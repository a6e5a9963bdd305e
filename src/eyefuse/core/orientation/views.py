"""The orientation stage as a `World` for THE servo loop, and position moves in a frame.

`OrientationView` shows a `PoseWorld` to `servo.servo` so that the loop, its estimators,
termination criteria, health monitor and safety limits control the tool's orientation
unchanged (docs/orientation.md gives the numbers behind this choice):

- a "move" (B, 3) is a rotation vector in the tool's own frame, in degrees, about the
  tool point (which does not move); the three test moves are three turns about the
  tool's axes (`ServoConfig.test_moves_mm` read in degrees);
- a "camera" is one contrast of one real camera (`contrasts`): J·(K − 1) of them, each
  with its own validity, so the monitor judges every camera and point pair, and a hidden
  point weighs zero; `camera_of` maps them back to the real cameras;
- the "tool image" is the tool mark's contrasts, the "target image" the target mark's:
  z = 0 when tool point k lies on target point k for every k (the tool's frame on the
  target's), whatever the tool point's position error (to first order);
- `position_mm` is the sum of the turns the robot reports it made (each one the rotation
  between two orientation reports, tool frame, degrees): the motion check compares it
  with the commanded turns, the workspace box bounds the total turn.

The estimate d_e = D ξ is then the body-frame rotation vector that would take the tool's
frame onto the target's, degrees, and the correction −s·D ξ turns by a fraction of it.

`ToolFrameView` shows the same world with translations expressed in a fixed frame
(the tool's, as the robot reports its orientation when the view is made), so that the
goal offset Δc of `ServoConfig.goal_offset_mm` is in that frame: once the orientation
stage has put the tool's frame on the target's, it is Δc in the target's frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError, MeasurementError
from ...world import Observation, PoseWorld
from .contrasts import contrasts

__all__ = [
    "ROTATION_CURVATURE",
    "ROTATION_REPEATABILITY_DEG",
    "OrientationView",
    "ToolFrameView",
    "camera_of",
    "relative_turn_deg",
    "skew",
    "turn_matrix",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ROTATION_CURVATURE = 1e-2
"""κ of `km-rls` in the orientation stage, px/deg². A turn's image curves on the scale of a
radian: the second derivative of r sin θ is the first times θ, so κ ≈ ‖r‖·π/180 for a
Jacobian row of ‖r‖ px/deg; a 100 mm mark at the paper's 0.64 px/mm gives ‖r‖ ≈ 0.6-1
px/deg, κ ≈ 1e-2 (the position stage's 3e-4 px/mm² would trust frames 30° away)."""

ROTATION_REPEATABILITY_DEG = 0.01
"""The orientation repeatability assumed for the motion check, degrees (an industrial
arm's wrist repeats to a few hundredths of a degree; a simulator is exact)."""


def camera_of(n_cameras: int, n_points: int) -> NDArray[np.int64]:
    """(J·(K − 1),) the real camera of each of `OrientationView`'s contrast cameras."""
    return np.repeat(np.arange(n_cameras), n_points - 1)


def skew(v: FloatArray) -> FloatArray:
    """(..., 3) -> (..., 3, 3) the cross-product matrices [v]×: [v]× w = v × w."""
    out = np.zeros((*np.shape(v), 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def turn_matrix(rotvec_deg: FloatArray) -> FloatArray:
    """(..., 3) rotation vectors, degrees -> (..., 3, 3) rotation matrices (Rodrigues:
    I + sin θ/θ [ω]× + (1 − cos θ)/θ² [ω]×², its series below 1e-6 rad; tested against
    scipy)."""
    w = np.deg2rad(np.asarray(rotvec_deg, dtype=float))
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    small = theta < 1e-6
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(t)) / t**2)
    K = skew(w)
    return np.asarray(np.eye(3) + a * K + b * (K @ K), dtype=float)


def relative_turn_deg(before: FloatArray, after: FloatArray) -> FloatArray:
    """(B, 3) the rotation vector of beforeᵀ·after (tool frame), degrees.

    Hand-written because `core` is numpy-only (scipy's `Rotation.as_rotvec` gives the
    same to 1e-12, tested): θ = atan2(‖v‖, (tr − 1)/2) with v the axial vector of the
    antisymmetric part, exact for small angles and for every θ < 180° (one move is at
    most `max_turn_deg` ≤ 90°).
    """
    R = np.swapaxes(before, 1, 2) @ after
    v = 0.5 * np.stack(
        [R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=1
    )
    s = np.linalg.norm(v, axis=1)
    c = 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0)
    theta = np.arctan2(s, c)
    scale = np.where(s > 0, theta / np.where(s > 0, s, 1.0), 1.0)
    return np.asarray(np.rad2deg(v * scale[:, None]), dtype=float)


def _orientation(world: PoseWorld) -> FloatArray:
    R = np.asarray(world.orientation(), dtype=float)
    B = world.n_runs
    if R.shape != (B, 3, 3) or not np.all(np.isfinite(R)):
        raise MeasurementError(
            f"orientation() gave shape {R.shape}, expected ({B}, 3, 3) finite rotations"
        )
    return R


class OrientationView:
    """A `PoseWorld` as the orientation stage's `World` (see the module docstring).

    Args:
        world: the robot with K >= 3 track points per mark and J >= 2 cameras.
        repeatability_deg: the wrist's repeatability the motion check allows, degrees.
    """

    def __init__(
        self, world: PoseWorld, repeatability_deg: float = ROTATION_REPEATABILITY_DEG
    ) -> None:
        if not isinstance(world, PoseWorld):
            raise ConfigError("world", type(world).__name__, "a PoseWorld (track points, rotate)")
        K = world.n_points
        if not (isinstance(K, int) and K >= 3):
            raise ConfigError("world.n_points", K, "at least 3 track points per mark")
        self.world = world
        self.repeatability_mm = float(repeatability_deg)  # the motion check's unit: degrees
        self._R = _orientation(world)
        self._turned = np.zeros((world.n_runs, 3))

    @property
    def n_runs(self) -> int:
        return self.world.n_runs

    @property
    def n_cameras(self) -> int:
        return self.world.n_cameras * (self.world.n_points - 1)

    def observe(self) -> Observation:
        p = self.world.observe_points()
        tool, tool_ok = contrasts(np.asarray(p.tool_px, float), np.asarray(p.tool_valid, bool))
        target, target_ok = contrasts(
            np.asarray(p.target_px, float), np.asarray(p.target_valid, bool)
        )
        B = tool.shape[0]
        return Observation(
            tool.reshape(B, -1, 2),
            target.reshape(B, -1, 2),
            tool_ok.reshape(B, -1),
            target_ok.reshape(B, -1),
        )

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        """Turn by `delta_mm` (B, 3): a rotation vector in the tool frame, degrees."""
        self.world.rotate(delta_mm, active)
        R = _orientation(self.world)
        # the turn the robot reports: R_before^T R_after, as a tool-frame rotation vector
        self._turned += relative_turn_deg(self._R, R)
        self._R = R

    def position_mm(self) -> FloatArray:
        """(B, 3) the sum of the reported turns, degrees."""
        return self._turned.copy()

    def can_move(self, delta_mm: FloatArray, active: BoolArray) -> BoolArray:
        """(B,) whether the robot can make the turns `delta_mm` (the world's `can_rotate`;
        True where the world does not say)."""
        return _can(self.world, "can_rotate", delta_mm, active)


class ToolFrameView:
    """A `PoseWorld` whose translations are given in the tool's frame as it is when the
    view is made (`frame` (B, 3, 3), tool to base); positions are reported in it too.

    The world's rotations are not used: this is the position stage's `World`.
    """

    def __init__(self, world: PoseWorld, frame: FloatArray | None = None) -> None:
        self.world = world
        self.frame = _orientation(world) if frame is None else np.asarray(frame, float)
        if self.frame.shape != (world.n_runs, 3, 3):
            raise ConfigError("frame", self.frame.shape, f"({world.n_runs}, 3, 3) rotations")

    @property
    def n_runs(self) -> int:
        return self.world.n_runs

    @property
    def n_cameras(self) -> int:
        return self.world.n_cameras

    def observe(self) -> Observation:
        return self.world.observe()

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        self.world.move(np.einsum("bij,bj->bi", self.frame, delta_mm), active)

    def position_mm(self) -> FloatArray:
        p = np.asarray(self.world.position_mm(), dtype=float)
        return np.einsum("bji,bj->bi", self.frame, p)

    def can_move(self, delta_mm: FloatArray, active: BoolArray) -> BoolArray:
        """(B,) whether the robot can make the moves `delta_mm` (this view's frame; the
        world's `can_move`, True where the world does not say)."""
        return _can(self.world, "can_move", np.einsum("bij,bj->bi", self.frame, delta_mm), active)


def _can(world: object, name: str, delta: FloatArray, active: BoolArray) -> BoolArray:
    """What `world.name(delta, active)` answers (the servo checks it); all True where the
    world has no such method."""
    ask = getattr(world, name, None)
    return np.ones(len(active), dtype=bool) if ask is None else ask(delta, active)
