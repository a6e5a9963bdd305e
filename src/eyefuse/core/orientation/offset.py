"""The goal contrasts corrected for the perspective of a goal offset Δc (issue 11, scene).

At the goal the tool's marks are Δc away from the target's: each camera sees them from a
direction that differs by about |Δc⊥|/Z (1–4° at 1.5 m for 50–100 mm), and nearer or
farther (a scale of Δc∥/Z). The contrasts cannot tell either from a turn, so the
orientation stage would stop that much off (docs/orientation.md measures 0.69° for
Δc = 50 mm in simulation, noise-free). The correction is measured, not modelled, with a
move the robot knows (as the paper measures H): the tool's contrasts at the offset and
after a move of `test_mm` towards the target along −R Δc, their secant extrapolated over
|Δc| is what the offset adds to the tool's contrasts,

    Δ_j = (c_j(|Δc|) − c_j(|Δc| − d)) · |Δc| / d,

and the orientation stage then compares the tool's contrasts with the target's plus Δ_j
(`OffsetCorrected`). The secant's error is second order in d/Z (≈ 0.1 px for a 80 mm mark
at 1.5 m, Δc = 95 mm, d = 35 mm). Δ depends on the tool's orientation, so it is measured
where an orientation stage has brought the tool's frame near the target's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...world import Observation, PointsObservation, PoseWorld
from .contrasts import contrasts, helmert

__all__ = ["OffsetCorrected", "measure_offset_shift", "offset_corrected"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _mean_contrasts(world: PoseWorld, frames: int) -> tuple[FloatArray, BoolArray]:
    """The tool's contrasts (B, J, K − 1, 2) averaged over `frames` frames, and where
    every frame saw them."""
    total, seen = None, None
    for _ in range(frames):
        p = world.observe_points()
        c, ok = contrasts(np.asarray(p.tool_px, float), np.asarray(p.tool_valid, bool))
        total = c if total is None else total + c
        seen = ok if seen is None else seen & ok
    assert total is not None and seen is not None
    return total / frames, seen


def measure_offset_shift(
    world: PoseWorld, goal_offset_mm: FloatArray, test_mm: float, frames: int = 4
) -> tuple[FloatArray, BoolArray]:
    """Δ_j of the module docstring, for every run and camera.

    Args:
        world: the tool at (about) the goal offset from the target, its frame near the
            target's.
        goal_offset_mm: (3,) Δc in the tool's frame, mm.
        test_mm: the move towards the target, mm (it must keep the tool clear of it).
        frames: frames averaged at each of the two poses.

    Returns:
        (B, J, K − 1, 2) the shift of the goal contrasts, px, and (B, J, K − 1) where it
        was measured. The tool ends where it started.
    """
    offset = np.asarray(goal_offset_mm, dtype=float)
    length = float(np.linalg.norm(offset))
    if not (np.isfinite(test_mm) and 0 < test_mm < length):
        raise ConfigError("test_mm", test_mm, f"a move in (0, |Δc| = {length:g}) mm")
    B = world.n_runs
    active = np.ones(B, dtype=bool)
    R = np.asarray(world.orientation(), dtype=float)
    towards = -np.einsum("bij,j->bi", R, offset / length) * test_mm  # base frame, mm
    far, far_ok = _mean_contrasts(world, frames)
    world.move(towards, active)
    near, near_ok = _mean_contrasts(world, frames)
    world.move(-towards, active)
    ok = far_ok & near_ok
    shift = np.where(ok[..., None], (far - near) * (length / test_mm), 0.0)
    return shift, ok


class OffsetCorrected:
    """A `PoseWorld` whose target points are shifted so that their contrasts are the
    target's plus `shift` (B, J, K − 1, 2): the goal contrasts of the tool at Δc. The
    target points of a camera whose shift was not measured (`measured` False for any
    contrast) are invalid; everything else is the world's."""

    def __init__(self, world: PoseWorld, shift: FloatArray, measured: BoolArray) -> None:
        self.world = world
        C = helmert(world.n_points)  # rows orthonormal: C Cᵀ = I, so Cᵀ Δ shifts by Δ
        self._points = np.einsum("ik,bjic->bjkc", C, np.asarray(shift, float))
        self._measured = np.all(np.asarray(measured, bool), axis=-1)  # (B, J)

    def __getattr__(self, name: str) -> object:
        return getattr(self.world, name)

    @property
    def n_runs(self) -> int:
        return self.world.n_runs

    @property
    def n_cameras(self) -> int:
        return self.world.n_cameras

    @property
    def n_points(self) -> int:
        return self.world.n_points

    def observe_points(self) -> PointsObservation:
        p = self.world.observe_points()
        valid = np.asarray(p.target_valid, bool) & self._measured[..., None]
        return PointsObservation(
            p.tool_px, np.asarray(p.target_px, float) + self._points, p.tool_valid, valid
        )

    def observe(self) -> Observation:
        return self.world.observe()

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        self.world.move(delta_mm, active)

    def position_mm(self) -> FloatArray:
        return self.world.position_mm()

    def rotate(self, rotvec_deg: FloatArray, active: BoolArray) -> None:
        self.world.rotate(rotvec_deg, active)

    def orientation(self) -> FloatArray:
        return self.world.orientation()


def offset_corrected(
    world: PoseWorld, goal_offset_mm: FloatArray, test_mm: float, frames: int = 4
) -> OffsetCorrected:
    """`world` with its goal contrasts corrected for Δc (`measure_offset_shift`, then
    `OffsetCorrected`)."""
    shift, measured = measure_offset_shift(world, goal_offset_mm, test_mm, frames)
    return OffsetCorrected(world, shift, measured)
