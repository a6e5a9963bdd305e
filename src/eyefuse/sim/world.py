"""A batched simulated world: true pinhole cameras, an exact kinematic tool, pixel noise."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..world import Observation
from .camera import ParallelCamera, PinholeCamera
from .scenario import Scenario

__all__ = ["SimWorld"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class SimWorld:
    """B independent runs of a tool point seen by J true pinhole cameras.

    Every target and tool measurement gets independent Gaussian noise of standard
    deviation `noise_px` per image coordinate (the paper: variance 5 px², σ = √5 px),
    the test-move frames included. Moves are exact.

    Args:
        cameras: the J true cameras (the controller never sees them).
        scenario: start and target of every run.
        noise_px: σ of the pixel noise, px.
        rng: the only source of randomness.
    """

    def __init__(
        self,
        cameras: Sequence[PinholeCamera | ParallelCamera],
        scenario: Scenario,
        noise_px: float,
        rng: np.random.Generator,
    ) -> None:
        if not (np.isfinite(noise_px) and noise_px >= 0):
            raise ConfigError("noise_px", noise_px, "a standard deviation in px >= 0")
        self.cameras = list(cameras)
        self.tool = np.array(scenario.start, dtype=float)
        self.target = np.array(scenario.target, dtype=float)
        self.noise_px = float(noise_px)
        self.rng = rng

    @property
    def n_runs(self) -> int:
        return int(self.tool.shape[0])

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def project(self, points_mm: FloatArray) -> tuple[FloatArray, BoolArray]:
        """True images (B, J, 2) of points (B, 3) in every camera, and whether seen."""
        pairs = [camera.project(points_mm) for camera in self.cameras]
        return np.stack([p for p, _ in pairs], axis=1), np.stack([s for _, s in pairs], axis=1)

    def observe(self) -> Observation:
        tool_px, tool_seen = self.project(self.tool)
        target_px, target_seen = self.project(self.target)
        if self.noise_px:
            tool_px = tool_px + self.rng.normal(0.0, self.noise_px, tool_px.shape)
            target_px = target_px + self.rng.normal(0.0, self.noise_px, target_px.shape)
        return Observation(tool_px, target_px, tool_seen & target_seen)

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        self.tool += np.where(np.asarray(active)[:, None], delta_mm, 0.0)

    def position_mm(self) -> FloatArray:
        return self.tool.copy()

    def residual_mm(self) -> FloatArray:
        """(B,) true 3D distance tool-target, mm (evaluation only)."""
        return np.linalg.norm(self.tool - self.target, axis=1)
