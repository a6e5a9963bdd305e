"""A batched simulated world: true cameras, an exact kinematic tool, pixel noise, faults."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..world import Observation
from .camera import ParallelCamera, PinholeCamera
from .faults import CameraMeasurement, Fault
from .scenario import Scenario

__all__ = ["SimWorld"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def checked_rig(
    cameras: Sequence[PinholeCamera | ParallelCamera],
    noise_px: float,
    faults: Mapping[int, Fault] | None,
) -> tuple[list[PinholeCamera | ParallelCamera], dict[int, Fault]]:
    """A simulated world's cameras and faults, checked (shared by `SimWorld` and
    `sim.pose.PoseSimWorld`).

    Raises:
        ConfigError: a negative or non-finite noise, no camera, a fault on a camera that
            is not there or not a `Fault`.
    """
    if not (np.isfinite(noise_px) and noise_px >= 0):
        raise ConfigError("noise_px", noise_px, "a standard deviation in px >= 0")
    checked = list(cameras)
    if not checked:
        raise ConfigError("cameras", checked, "at least one camera (the servo needs two)")
    by_camera = dict(faults or {})
    for j, fault in by_camera.items():
        if not (isinstance(j, int) and 0 <= j < len(checked)):
            raise ConfigError("faults", j, f"a camera index in 0..{len(checked) - 1}")
        if not isinstance(fault, Fault):
            raise ConfigError(f"faults[{j}]", fault, "a Fault from eyefuse.sim.faults")
    return checked, by_camera


class SimWorld:
    """B independent runs of a tool point seen by J true pinhole cameras.

    Every target and tool measurement gets independent Gaussian noise of standard
    deviation `noise_px` per image coordinate (the paper: variance 5 px², σ = √5 px),
    the test-move frames included. Moves are exact. A camera listed in `faults` fails
    as its `Fault` says (`sim.faults`): its pose for each frame comes from
    `Fault.camera`, its report from `Fault.corrupt` applied after the noise, or, where
    `Fault.repeats` names an earlier frame, is the report of that frame again (the world
    keeps it).

    Args:
        cameras: the J true cameras (the controller never sees them).
        scenario: start and target of every run (B >= 1 runs, `Scenario` checks).
        noise_px: σ of the pixel noise, px.
        rng: the only source of randomness.
        faults: camera index -> its failure (none by default).
    """

    def __init__(
        self,
        cameras: Sequence[PinholeCamera | ParallelCamera],
        scenario: Scenario,
        noise_px: float,
        rng: np.random.Generator,
        faults: Mapping[int, Fault] | None = None,
    ) -> None:
        self.cameras, self.faults = checked_rig(cameras, noise_px, faults)
        self.frame = 0
        self.tool = np.array(scenario.start, dtype=float)
        self.target = np.array(scenario.target, dtype=float)
        self.noise_px = float(noise_px)
        self.rng = rng
        # (the target array and cameras it was made with, true target image, seen)
        self._target_image: tuple[list[object], FloatArray, BoolArray] | None = None
        # camera -> (frame, tool px, target px, tool valid, target valid) it repeats
        self._held: dict[int, tuple[int, FloatArray, FloatArray, BoolArray, BoolArray]] = {}

    @property
    def n_runs(self) -> int:
        return int(self.tool.shape[0])

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def cameras_at(self, frame: int) -> list[PinholeCamera | ParallelCamera]:
        """The true cameras taking frame `frame` (a bumped camera has its new pose)."""
        return [
            self.faults[j].camera(camera, frame) if j in self.faults else camera
            for j, camera in enumerate(self.cameras)
        ]

    def project(
        self, points_mm: FloatArray, frame: int | None = None
    ) -> tuple[FloatArray, BoolArray]:
        """True images (B, J, 2) of points (B, 3) in every camera, and whether seen.

        `frame` picks the cameras' poses (None: the next frame's).
        """
        cameras = self.cameras_at(self.frame if frame is None else frame)
        return _stacked([camera.project(points_mm) for camera in cameras])

    def _project_target(self) -> tuple[FloatArray, BoolArray]:
        """`project(self.target)` for the next frame, reused while nothing changed.

        The target does not move, so its true images stay the same for as long as every
        camera keeps its pose (the same camera objects; a bumped camera is a new one)
        and `self.target` is the same array. The arrays returned are shared: read only.
        """
        key: list[object] = [self.target, *self.cameras_at(self.frame)]
        cached = self._target_image
        if cached is None or any(a is not b for a, b in zip(cached[0], key, strict=True)):
            px, seen = self.project(self.target)
            cached = self._target_image = (key, px, seen)
        return cached[1], cached[2]

    def observe(self) -> Observation:
        tool_px, tool_seen = self.project(self.tool)
        target_px, target_seen = self._project_target()
        if self.noise_px:
            tool_px = tool_px + self.rng.normal(0.0, self.noise_px, tool_px.shape)
            target_px = target_px + self.rng.normal(0.0, self.noise_px, target_px.shape)
        else:
            target_px = target_px.copy()
        tool_valid, target_valid = tool_seen.copy(), target_seen.copy()
        for j, fault in self.faults.items():
            seen = tool_seen[:, j] & target_seen[:, j]
            m = fault.corrupt(
                CameraMeasurement(tool_px[:, j], target_px[:, j], seen), self.frame, self.rng
            )
            tool_px[:, j], target_px[:, j] = m.tool_px, m.target_px
            # a fault tells one validity for the camera's frame: where it changed it (a
            # lost frame, a ghost), both points take it; else each keeps its own
            told = m.valid != seen
            tool_valid[:, j] = np.where(told, m.valid, tool_seen[:, j])
            target_valid[:, j] = np.where(told, m.valid, target_seen[:, j])
            held = fault.repeats(self.frame)
            if held is not None:
                self._repeat(j, held, tool_px, target_px, tool_valid, target_valid)
        self.frame += 1
        return Observation(tool_px, target_px, tool_valid, target_valid)

    def _repeat(
        self,
        j: int,
        frame: int,
        tool_px: FloatArray,
        target_px: FloatArray,
        tool_valid: BoolArray,
        target_valid: BoolArray,
    ) -> None:
        """Camera j's column of this frame's arrays becomes its report of `frame` (kept
        when `frame` is this frame; a frame never kept leaves the fresh report)."""
        if frame == self.frame:
            self._held[j] = (
                frame,
                tool_px[:, j].copy(),
                target_px[:, j].copy(),
                tool_valid[:, j].copy(),
                target_valid[:, j].copy(),
            )
        kept = self._held.get(j)
        if kept is not None and kept[0] == frame:
            tool_px[:, j], target_px[:, j], tool_valid[:, j], target_valid[:, j] = kept[1:]

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        self.tool += np.where(np.asarray(active)[:, None], delta_mm, 0.0)

    def position_mm(self) -> FloatArray:
        return self.tool.copy()

    def residual_mm(self) -> FloatArray:
        """(B,) true 3D distance tool-target, mm (evaluation only)."""
        return np.linalg.norm(self.tool - self.target, axis=1)


def _stacked(pairs: list[tuple[FloatArray, BoolArray]]) -> tuple[FloatArray, BoolArray]:
    """J per-camera (B, 2) images and (B,) seen flags -> (B, J, 2) and (B, J), fresh arrays."""
    px = np.empty((pairs[0][0].shape[0], len(pairs), 2))
    seen = np.empty(px.shape[:2], dtype=bool)
    for j, (p, s) in enumerate(pairs):
        px[:, j], seen[:, j] = p, s
    return px, seen
