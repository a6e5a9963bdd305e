"""A batched simulated world with true poses: a tool and a target that each carry K track
points, seen by J true cameras, with rotations in the robot's moves.

The tool's frame has its origin at the tool point m (point 0 of the tool mark, the point
the point servo positions) and turns with the tool; the target's frame has its origin at
the target point g and its own orientation. Each mark is K >= 1 points given in its own
frame (`TrackMarks`); every camera sees every point with its own validity (a point
behind a camera or outside its image is not seen: validity False, never an exception).

Moves: `move` translates the tool point (robot base frame, mm; the World protocol),
`rotate` turns the tool about the tool point about its own axes (a rotation vector in
the tool frame, degrees: the robot knows its rotations as it knows its translations).
Rotations are scipy's `Rotation` (composition and the geodesic angle), pixel noise is
Gaussian per coordinate, camera faults are `sim.faults` applied to each point of the
failing camera (each point is a separate tracked feature: its own wrong match, its own
dropout draw; a bumped or frozen camera moves or freezes all of them).

As a `World`, a `PoseSimWorld` shows the point servo point 0 of each mark: with K = 1 and
no rotation it draws the same numbers as `SimWorld` and gives the same results for the
same seed (tested).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..world import Observation, PointsObservation
from .camera import ParallelCamera, PinholeCamera
from .faults import CameraMeasurement, Fault
from .world import checked_rig

if TYPE_CHECKING:  # scipy.spatial costs 0.3-0.5 s to import: on use, not with the registry
    from scipy.spatial.transform import Rotation

__all__ = ["PoseScenario", "PoseSimWorld", "TrackMarks", "axis_marks", "sample_pose_scenario"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class TrackMarks:
    """The track points of the tool and the target, each in its own frame, mm.

    Attributes:
        tool_mm: (K, 3) tool points in the tool frame; point 0 is the tool point m.
        target_mm: (K, 3) target points in the target frame; point 0 is the target g.
            The goal pose puts tool point k onto target point k for every k (a keyed
            peg: the two marks have the same layout when the peg is turned right).
    """

    tool_mm: FloatArray
    target_mm: FloatArray

    def __post_init__(self) -> None:
        for key in ("tool_mm", "target_mm"):
            value = np.asarray(getattr(self, key), dtype=float)
            if value.ndim != 2 or value.shape[1] != 3 or value.shape[0] < 1:
                raise ConfigError(f"marks.{key}", np.shape(value), "(K, 3) points, mm, K >= 1")
            if not np.all(np.isfinite(value)) or np.any(value[0] != 0):
                raise ConfigError(
                    f"marks.{key}", value.tolist(), "finite points with point 0 at the origin"
                )
        if np.shape(self.tool_mm) != np.shape(self.target_mm):
            raise ConfigError(
                "marks.target_mm", np.shape(self.target_mm), f"{np.shape(self.tool_mm)} (K each)"
            )

    @property
    def n_points(self) -> int:
        """K, points per mark."""
        return int(np.shape(self.tool_mm)[0])


def axis_marks(arm_mm: float = 100.0, n_points: int = 4) -> TrackMarks:
    """The mark used by the orientation study: the origin and one point `arm_mm` along
    each of the first n_points - 1 frame axes (x, y, z), the same on tool and target."""
    if not (np.isfinite(arm_mm) and arm_mm > 0):
        raise ConfigError("marks.arm_mm", arm_mm, "a length > 0 mm")
    if n_points not in (1, 2, 3, 4):
        raise ConfigError("marks.n_points", n_points, "1..4 (the origin and up to 3 axes)")
    points = np.vstack([np.zeros(3), arm_mm * np.eye(3)])[:n_points]
    return TrackMarks(points, points.copy())


@dataclass(frozen=True)
class PoseScenario:
    """Start and target poses of B runs, robot base frame.

    Attributes:
        start: (B, 3) tool point at the start, mm.
        target: (B, 3) target point, mm.
        start_rotation: B tool orientations at the start (tool to base).
        target_rotation: B target orientations (target to base).
    """

    start: FloatArray
    target: FloatArray
    start_rotation: Rotation
    target_rotation: Rotation

    def __post_init__(self) -> None:
        B = np.shape(self.start)[0] if np.ndim(self.start) == 2 else -1
        for key in ("start", "target"):
            value = np.asarray(getattr(self, key))
            if value.shape != (B, 3) or B < 1 or not np.all(np.isfinite(value)):
                raise ConfigError(f"scenario.{key}", value.shape, "(B, 3) finite mm, B >= 1")
        from scipy.spatial.transform import Rotation

        for key in ("start_rotation", "target_rotation"):
            value = getattr(self, key)
            if not isinstance(value, Rotation) or value.single or len(value) != B:
                raise ConfigError(f"scenario.{key}", value, f"a scipy Rotation of {B} rotations")


def _random_rotations(angle_deg: FloatArray, rng: np.random.Generator) -> Rotation:
    """Rotations by `angle_deg` (B,) about uniformly random axes (normals only: a
    per-run stream, `experiments.streams`, draws them too)."""
    from scipy.spatial.transform import Rotation

    axis = rng.normal(size=(angle_deg.shape[0], 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return Rotation.from_rotvec(axis * np.deg2rad(angle_deg)[:, None])


def sample_pose_scenario(
    n_runs: int,
    rng: np.random.Generator,
    position_error_mm: float = 2.0,
    rotation_error_deg: float = 30.0,
    target_spread_mm: float = 50.0,
    target_tilt_deg: float = 180.0,
) -> PoseScenario:
    """Targets uniform in a cube of half-width `target_spread_mm` about the origin, each
    turned by an angle uniform in [0, `target_tilt_deg`] about a random axis; the tool
    starts with its orientation `rotation_error_deg` off the target's (about a random
    axis) and its tool point N(0, position_error_mm² I) off the target (where a position
    stage has brought it)."""
    if isinstance(n_runs, bool) or not isinstance(n_runs, int | np.integer) or n_runs < 1:
        raise ConfigError("runs", n_runs, "an integer >= 1")
    for key, value in (
        ("position_error_mm", position_error_mm),
        ("rotation_error_deg", rotation_error_deg),
        ("target_spread_mm", target_spread_mm),
        ("target_tilt_deg", target_tilt_deg),
    ):
        if not (np.isfinite(value) and value >= 0):
            raise ConfigError(key, value, "a number >= 0")
    target = rng.uniform(-1, 1, (n_runs, 3)) * target_spread_mm
    start = target + rng.normal(size=(n_runs, 3)) * position_error_mm
    tilt = rng.uniform(0, 1, n_runs) * target_tilt_deg
    target_rotation = _random_rotations(np.asarray(tilt, float), rng)
    error = _random_rotations(np.full(n_runs, float(rotation_error_deg)), rng)
    return PoseScenario(start, target, target_rotation * error, target_rotation)


class PoseSimWorld:
    """B runs of a tool and a target with K track points each, seen by J true cameras.

    Args:
        cameras: the J true cameras (the controller never sees them).
        scenario: start and target poses (`PoseScenario`).
        marks: the track points (`TrackMarks`, K >= 1).
        noise_px: σ of the pixel noise per image coordinate, px.
        rng: the only source of randomness.
        faults: camera index -> its failure (`sim.faults`; none by default).
    """

    def __init__(
        self,
        cameras: Sequence[PinholeCamera | ParallelCamera],
        scenario: PoseScenario,
        marks: TrackMarks,
        noise_px: float,
        rng: np.random.Generator,
        faults: Mapping[int, Fault] | None = None,
    ) -> None:
        self.cameras, self.faults = checked_rig(cameras, noise_px, faults)
        self.marks = marks
        self.tool = np.array(scenario.start, dtype=float)
        self.target = np.array(scenario.target, dtype=float)
        self.tool_rotation = scenario.start_rotation
        self.target_rotation = scenario.target_rotation
        self.noise_px = float(noise_px)
        self.rng = rng
        self.frame = 0
        self._held: dict[int, tuple[int, tuple[NDArray[np.generic], ...]]] = {}
        self._target_points = self._points(self.target, self.target_rotation, marks.target_mm)

    # -- the World protocol: point 0 of each mark ------------------------------------
    @property
    def n_runs(self) -> int:
        return int(self.tool.shape[0])

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @property
    def n_points(self) -> int:
        return self.marks.n_points

    def observe(self) -> Observation:
        """A frame of point 0 of each mark (the point servo's view; draws all K points)."""
        p = self.observe_points()
        return Observation(
            p.tool_px[:, :, 0], p.target_px[:, :, 0], p.tool_valid[:, :, 0], p.target_valid[:, :, 0]
        )

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        self.tool += np.where(np.asarray(active)[:, None], delta_mm, 0.0)

    def position_mm(self) -> FloatArray:
        return self.tool.copy()

    # -- poses ---------------------------------------------------------------------
    def rotate(self, rotvec_deg: FloatArray, active: BoolArray) -> None:
        """Turn the tool about the tool point by `rotvec_deg` (B, 3), a rotation vector
        in the tool's own frame, degrees; only `active` (B,) runs turn."""
        from scipy.spatial.transform import Rotation

        step = np.where(np.asarray(active)[:, None], np.asarray(rotvec_deg, float), 0.0)
        self.tool_rotation = self.tool_rotation * Rotation.from_rotvec(np.deg2rad(step))

    def orientation(self) -> FloatArray:
        """(B, 3, 3) the tool's orientation (tool to base) as the robot reports it."""
        return np.asarray(self.tool_rotation.as_matrix(), dtype=float)

    def orientation_error_deg(self) -> FloatArray:
        """(B,) true angle between the tool's and the target's frames, deg (evaluation)."""
        relative = self.target_rotation.inv() * self.tool_rotation
        return np.asarray(np.rad2deg(relative.magnitude()), dtype=float)

    def residual_mm(self) -> FloatArray:
        """(B,) true distance tool point - target point, mm (evaluation only)."""
        return np.linalg.norm(self.tool - self.target, axis=1)

    # -- the cameras -----------------------------------------------------------------
    @staticmethod
    def _points(origin: FloatArray, rotation: Rotation, local: FloatArray) -> FloatArray:
        """(B, K, 3) base-frame points of a mark at `origin` (B, 3) turned by `rotation`."""
        R = rotation.as_matrix()  # (B, 3, 3)
        return origin[:, None, :] + np.einsum("bij,kj->bki", R, np.asarray(local, float))

    def tool_points(self) -> FloatArray:
        """(B, K, 3) the tool's track points, base frame, mm (evaluation only)."""
        return self._points(self.tool, self.tool_rotation, self.marks.tool_mm)

    def _project(self, points: FloatArray) -> tuple[FloatArray, BoolArray]:
        """(B, K, 3) points -> (B, J, K, 2) true images and (B, J, K) seen."""
        B, K = points.shape[:2]
        cameras = [
            self.faults[j].camera(c, self.frame) if j in self.faults else c
            for j, c in enumerate(self.cameras)
        ]
        px = np.empty((B, len(cameras), K, 2))
        seen = np.empty((B, len(cameras), K), dtype=bool)
        for j, camera in enumerate(cameras):
            px[:, j], seen[:, j] = camera.project(points)
        return px, seen

    def observe_points(self) -> PointsObservation:
        """One frame of every track point in every camera (fresh noise)."""
        tool_px, tool_seen = self._project(self.tool_points())
        target_px, target_seen = self._project(self._target_points)
        if self.noise_px:
            tool_px = tool_px + self.rng.normal(0.0, self.noise_px, tool_px.shape)
            target_px = target_px + self.rng.normal(0.0, self.noise_px, target_px.shape)
        tool_valid, target_valid = tool_seen.copy(), target_seen.copy()
        for j, fault in self.faults.items():
            for k in range(self.n_points):
                seen = tool_seen[:, j, k] & target_seen[:, j, k]
                m = fault.corrupt(
                    CameraMeasurement(tool_px[:, j, k], target_px[:, j, k], seen),
                    self.frame,
                    self.rng,
                )
                tool_px[:, j, k], target_px[:, j, k] = m.tool_px, m.target_px
                told = m.valid != seen  # as SimWorld: a told validity holds for both
                tool_valid[:, j, k] = np.where(told, m.valid, tool_seen[:, j, k])
                target_valid[:, j, k] = np.where(told, m.valid, target_seen[:, j, k])
            held = fault.repeats(self.frame)
            if held is not None:
                self._repeat(j, held, (tool_px, target_px, tool_valid, target_valid))
        self.frame += 1
        return PointsObservation(tool_px, target_px, tool_valid, target_valid)

    def _repeat(self, j: int, frame: int, arrays: tuple[NDArray[np.generic], ...]) -> None:
        """Camera j's reports become those of `frame` (kept when `frame` is this one)."""
        if frame == self.frame:
            self._held[j] = (frame, tuple(a[:, j].copy() for a in arrays))
        kept = self._held.get(j)
        if kept is not None and kept[0] == frame:
            for a, old in zip(arrays, kept[1], strict=True):
                a[:, j] = old
