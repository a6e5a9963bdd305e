"""Camera failures a simulated world can inject, one camera at a time.

The paper's three defects (Section 3.1, Figure 4) and the failures real set-ups add:

- `SamePoint` (a): target and tool always at the same image point;
- `SameDifferentPoints` (b): target and tool always at the same but different points;
- `Noisy` (c): very noisy measurements (any σ, on top of the world's own noise);
- `Dropout`: no measurement in a range of frames (marker occluded);
- `IntermittentDropout`: each frame lost with some probability;
- `WrongMatches`: a tracked point replaced now and then by one far away (outliers);
- `Bumped`: the camera's pose changes at some frame and stays changed;
- `Frozen`: from some frame on the camera repeats the report of that frame (a hung
  driver that keeps delivering its last image, flagged valid);
- `NaNBurst`: NaN pixels flagged valid in a range of frames (a driver bug);
- `HugePixels`: now and then a large but finite pixel, flagged valid (an overflow, a
  sentinel such as 65535 or -1);
- `RandomValidity`: the valid flag a coin toss, whatever was measured.

Two cameras whose reports are exchanged (cables swapped) is not a failure of one camera:
`SwappedCameras` wraps any world instead.

`SimWorld` applies a camera's fault through one hook, in two steps per frame: the pose
`Fault.camera(camera, frame)` projects the true points, the world adds its noise, then
`Fault.corrupt(measurement, frame, rng)` changes what the camera reports; where
`Fault.repeats(frame)` names an earlier frame, the world hands out again what the camera
reported then (the world keeps that report: faults are frozen settings and hold no
state). Frames count every `observe` call of the world from 0 (test-move frames
included). The randomness of faults comes from the world's generator.
"""

from __future__ import annotations

from abc import ABC
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..world import Observation, World, WorldWrapper
from .camera import ParallelCamera, PinholeCamera

__all__ = [
    "FAULTS",
    "Bumped",
    "CameraMeasurement",
    "Dropout",
    "Fault",
    "Frozen",
    "HugePixels",
    "IntermittentDropout",
    "NaNBurst",
    "Noisy",
    "RandomValidity",
    "SameDifferentPoints",
    "SamePoint",
    "SwappedCameras",
    "WrongMatches",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
TrueCamera = PinholeCamera | ParallelCamera


@dataclass(frozen=True)
class CameraMeasurement:
    """What one camera reports in one frame for B runs.

    Attributes:
        tool_px: (B, 2) tool image, px.
        target_px: (B, 2) target image, px.
        valid: (B,) whether the camera reports a measurement.
    """

    tool_px: FloatArray
    target_px: FloatArray
    valid: BoolArray


class Fault(ABC):  # noqa: B024 - both hooks have a harmless default; subclasses pick one
    """A failure of one camera. Both hooks default to "no change"."""

    def camera(self, camera: TrueCamera, frame: int) -> TrueCamera:
        """The true camera that takes frame `frame` (a bumped camera changes pose)."""
        return camera

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        """What the camera reports instead of `measurement` (noise already added)."""
        return measurement

    def repeats(self, frame: int) -> int | None:
        """The frame (<= `frame`) whose report the camera repeats at frame `frame`, or
        None: a fresh report. The world keeps the report of that frame."""
        return None


def _probability(value: float) -> None:
    if not 0 <= value <= 1:  # (NaN fails too)
        raise ConfigError("fault.probability", value, "a probability in [0, 1]")


def _pixel_pair(key: str, value: tuple[float, float]) -> None:
    if len(value) != 2 or not np.all(np.isfinite(value)):
        raise ConfigError(key, value, "an image point (u, v) in px")


@dataclass(frozen=True)
class SamePoint(Fault):
    """(a) Target and tool are always reported at `point_px`: z = 0, no test-move signal."""

    point_px: tuple[float, float] = (320.0, 240.0)

    def __post_init__(self) -> None:
        _pixel_pair("fault.point_px", self.point_px)

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        p = np.broadcast_to(np.asarray(self.point_px, float), measurement.tool_px.shape)
        return CameraMeasurement(p.copy(), p.copy(), np.ones_like(measurement.valid))


@dataclass(frozen=True)
class SameDifferentPoints(Fault):
    """(b) Tool always at `tool_px`, target always at `target_px`: a constant z != 0."""

    tool_px: tuple[float, float] = (300.0, 200.0)
    target_px: tuple[float, float] = (420.0, 290.0)

    def __post_init__(self) -> None:
        _pixel_pair("fault.tool_px", self.tool_px)
        _pixel_pair("fault.target_px", self.target_px)

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        shape = measurement.tool_px.shape
        tool = np.broadcast_to(np.asarray(self.tool_px, float), shape).copy()
        target = np.broadcast_to(np.asarray(self.target_px, float), shape).copy()
        return CameraMeasurement(tool, target, np.ones_like(measurement.valid))


@dataclass(frozen=True)
class Noisy(Fault):
    """(c) Extra Gaussian noise of σ = `sigma_px` per coordinate on both points."""

    sigma_px: float = float(np.sqrt(500.0))

    def __post_init__(self) -> None:
        if not (np.isfinite(self.sigma_px) and self.sigma_px >= 0):
            raise ConfigError("fault.sigma_px", self.sigma_px, "a standard deviation in px >= 0")

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        shape = measurement.tool_px.shape
        return replace(
            measurement,
            tool_px=measurement.tool_px + rng.normal(0.0, self.sigma_px, shape),
            target_px=measurement.target_px + rng.normal(0.0, self.sigma_px, shape),
        )


def _lost(measurement: CameraMeasurement, lost: BoolArray) -> CameraMeasurement:
    """Frames the camera did not deliver: invalid, pixels NaN (as a broken driver might)."""
    nan = np.where(lost[:, None], np.nan, 0.0)
    return CameraMeasurement(
        measurement.tool_px + nan, measurement.target_px + nan, measurement.valid & ~lost
    )


@dataclass(frozen=True)
class Dropout(Fault):
    """No measurement in frames `start_frame` <= frame < `end_frame` (None: to the end)."""

    start_frame: int = 0
    end_frame: int | None = None

    def __post_init__(self) -> None:
        if self.start_frame < 0 or (
            self.end_frame is not None and self.end_frame <= self.start_frame
        ):
            raise ConfigError(
                "fault.start_frame/end_frame",
                (self.start_frame, self.end_frame),
                "0 <= start_frame < end_frame (or end_frame None)",
            )

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        off = frame >= self.start_frame and (self.end_frame is None or frame < self.end_frame)
        return _lost(measurement, np.full(measurement.valid.shape, off))


@dataclass(frozen=True)
class IntermittentDropout(Fault):
    """Each frame of each run is lost with probability `probability`."""

    probability: float = 0.3

    def __post_init__(self) -> None:
        _probability(self.probability)

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        return _lost(measurement, rng.random(measurement.valid.shape) < self.probability)


@dataclass(frozen=True)
class WrongMatches(Fault):
    """Each point of each frame is, with `probability`, a wrong match: the true image
    displaced in a random direction by a distance uniform in `distance_px` (px)."""

    probability: float = 0.2
    distance_px: tuple[float, float] = (50.0, 300.0)

    def __post_init__(self) -> None:
        _probability(self.probability)
        lo, hi = self.distance_px
        if not (np.isfinite(hi) and 0 <= lo <= hi):
            raise ConfigError(
                "fault.distance_px", self.distance_px, "(min, max) px, 0 <= min <= max"
            )

    def _outliers(self, points: FloatArray, rng: np.random.Generator) -> FloatArray:
        B = points.shape[0]
        hit = np.asarray(rng.random(B) < self.probability)
        angle = np.asarray(rng.uniform(0.0, 2 * np.pi, size=B), dtype=float)
        r = np.asarray(rng.uniform(self.distance_px[0], self.distance_px[1], size=B), dtype=float)
        jump = r[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return points + np.where(hit[:, None], jump, 0.0)

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        return replace(
            measurement,
            tool_px=self._outliers(measurement.tool_px, rng),
            target_px=self._outliers(measurement.target_px, rng),
        )


def _rotation(rotvec: FloatArray) -> FloatArray:
    """Rodrigues: the rotation by |rotvec| rad about rotvec."""
    angle = float(np.linalg.norm(rotvec))
    if angle == 0:
        return np.eye(3)
    k = rotvec / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@dataclass(frozen=True)
class Bumped(Fault):
    """From frame `frame` on the camera is rotated by `rotation_deg` (a rotation vector in
    the camera's own axes: tilt about x, pan about y, roll about the optical axis z, deg)
    and its centre shifted by `shift_mm` (world, mm). The controller is not told."""

    frame: int = 10
    rotation_deg: tuple[float, float, float] = (1.0, 1.5, 6.0)
    shift_mm: tuple[float, float, float] = (20.0, -20.0, 10.0)

    def __post_init__(self) -> None:
        if self.frame < 0:
            raise ConfigError("fault.frame", self.frame, "a frame index >= 0")
        for key in ("rotation_deg", "shift_mm"):
            value = getattr(self, key)
            if len(value) != 3 or not np.all(np.isfinite(value)):
                raise ConfigError(f"fault.{key}", value, "a finite 3-vector")

    def camera(self, camera: TrueCamera, frame: int) -> TrueCamera:
        if frame < self.frame:
            return camera
        if not isinstance(camera, PinholeCamera):
            raise ConfigError("fault", self, "a bumped camera must be a PinholeCamera")
        turn = _rotation(np.deg2rad(np.asarray(self.rotation_deg, float)))
        return replace(
            camera,
            rotation=turn @ np.asarray(camera.rotation),
            centre_mm=np.asarray(camera.centre_mm) + np.asarray(self.shift_mm, float),
        )


def _frame_range(key: str, start: int, length: int | None) -> None:
    if not (isinstance(start, int) and start >= 0):
        raise ConfigError(key, start, "a frame index >= 0")
    if length is not None and not (isinstance(length, int) and length >= 1):
        raise ConfigError("fault.frames", length, "a number of frames >= 1 (or None)")


@dataclass(frozen=True)
class Frozen(Fault):
    """From frame `frame` on the camera repeats what it reported at frame `frame`: the
    same pixels (noise included), flagged as then (a hung driver re-sending its buffer)."""

    frame: int = 10

    def __post_init__(self) -> None:
        _frame_range("fault.frame", self.frame, None)

    def repeats(self, frame: int) -> int | None:
        return self.frame if frame >= self.frame else None


@dataclass(frozen=True)
class NaNBurst(Fault):
    """Both points NaN but flagged valid in `frames` frames from `start_frame` on."""

    start_frame: int = 10
    frames: int = 3

    def __post_init__(self) -> None:
        _frame_range("fault.start_frame", self.start_frame, self.frames)

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        if not self.start_frame <= frame < self.start_frame + self.frames:
            return measurement
        nan = np.full_like(measurement.tool_px, np.nan)
        return CameraMeasurement(nan, nan.copy(), np.ones_like(measurement.valid))


@dataclass(frozen=True)
class HugePixels(Fault):
    """Each tool point, with `probability`, reported at (`value_px`, `value_px`), valid."""

    probability: float = 0.05
    value_px: float = 65535.0

    def __post_init__(self) -> None:
        _probability(self.probability)
        if not np.isfinite(self.value_px):
            raise ConfigError("fault.value_px", self.value_px, "a finite pixel value")

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        hit = rng.random(measurement.valid.shape) < self.probability
        tool = np.where(hit[:, None], self.value_px, measurement.tool_px)
        return CameraMeasurement(tool, measurement.target_px, measurement.valid | hit)


@dataclass(frozen=True)
class RandomValidity(Fault):
    """Each frame of each run is flagged valid with `probability`, whatever was seen
    (the pixels of a frame seen are kept; of one not seen, they are what projection gave)."""

    probability: float = 0.5

    def __post_init__(self) -> None:
        _probability(self.probability)

    def corrupt(
        self, measurement: CameraMeasurement, frame: int, rng: np.random.Generator
    ) -> CameraMeasurement:
        return replace(measurement, valid=rng.random(measurement.valid.shape) < self.probability)


class SwappedCameras(WorldWrapper):
    """`world` whose cameras `first` and `second` exchange their reports from frame
    `frame` on (counted over this wrapper's `observe` calls from 0): cables swapped
    behind the controller's back. Moves and positions pass through unchanged.

    Args:
        world: the world to wrap.
        first, second: the two camera indices, different.
        frame: the first frame with the reports exchanged.
    """

    def __init__(self, world: World, first: int, second: int, frame: int = 0) -> None:
        J = world.n_cameras
        for key, j in (("swap.first", first), ("swap.second", second)):
            if not (isinstance(j, int) and 0 <= j < J):
                raise ConfigError(key, j, f"a camera index in 0..{J - 1}")
        if first == second:
            raise ConfigError("swap.second", second, "a camera other than `first`")
        if not (isinstance(frame, int) and frame >= 0):
            raise ConfigError("swap.frame", frame, "a frame index >= 0")
        super().__init__(world)
        self.frame, self.frames = frame, 0
        self.order = np.arange(J)
        self.order[[first, second]] = second, first

    def observe(self) -> Observation:
        obs = self.world.observe()
        swapped = self.frames >= self.frame
        self.frames += 1
        if not swapped:
            return obs
        o = self.order
        return Observation(
            obs.tool_px[:, o], obs.target_px[:, o], obs.tool_valid[:, o], obs.target_valid[:, o]
        )


FAULTS: dict[str, Fault] = {
    "same_point": SamePoint(),
    "same_different_points": SameDifferentPoints(),
    "noisy": Noisy(),
    "dropout": Dropout(start_frame=8),
    "intermittent_dropout": IntermittentDropout(),
    "wrong_matches": WrongMatches(),
    "bumped": Bumped(),
    "frozen": Frozen(),
}
"""One representative setting of every failure mode, by name (the faults experiment)."""
