"""The servo's side of a world: checked observations, commanded moves, test moves.

Everything the loop receives from a `World` passes `checked` (wrong shapes refused,
non-finite or absurd pixels marked invalid); everything it sends goes through `move`,
which keeps the commanded position and trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .core.fusion import stack_H
from .core.safety import SafetyLimits, inside_box, orient_test_move
from .errors import ConfigError, MeasurementError, RankDeficientError
from .world import Observation, World

__all__ = ["MAX_ABS_PX", "ServoWorld", "TestMoves", "checked"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

MAX_ABS_PX = 1e6
"""Pixel coordinates beyond this magnitude are garbage: invalid, like NaN."""


def checked(obs: Observation, B: int, J: int) -> Observation:
    """Refuse malformed observations; mark non-finite or absurd pixels invalid (NaN)."""
    for name, arr, shape in (
        ("tool_px", obs.tool_px, (B, J, 2)),
        ("target_px", obs.target_px, (B, J, 2)),
        ("valid", obs.valid, (B, J)),
    ):
        if np.shape(arr) != shape:
            raise MeasurementError(
                f"observation {name} has shape {np.shape(arr)}, expected {shape} "
                f"(B={B} runs, J={J} cameras)"
            )
    tool = np.asarray(obs.tool_px, dtype=float)
    target = np.asarray(obs.target_px, dtype=float)
    valid = np.array(obs.valid, dtype=bool)
    with np.errstate(invalid="ignore"):
        # the common frame, every pixel finite and sane, is told by two flat reductions
        # (NaN fails them); then nan_to_num is the identity and `sane` all True
        all_sane = np.abs(tool).max(initial=0.0) <= MAX_ABS_PX
        all_sane &= np.abs(target).max(initial=0.0) <= MAX_ABS_PX
        if not all_sane:
            valid &= np.all(np.abs(tool) <= MAX_ABS_PX, axis=-1)
            valid &= np.all(np.abs(target) <= MAX_ABS_PX, axis=-1)
            tool, target = np.nan_to_num(tool), np.nan_to_num(target)
    nan = 0.0 if valid.all() else np.where(valid[..., None], 0.0, np.nan)
    return Observation(tool + nan, target + nan, valid)


@dataclass(frozen=True)
class TestMoves:
    """One set of test moves.

    Attributes:
        H: (B, 2J, 3) image displacements of +d_i, px (zero where not measured).
        valid: (B, J) cameras that measured every test move at least once.
        last: the observation at the last pose.
        target_px: (F, B, J, 2) target image in every raw frame taken, px.
        frame_valid: (F, B, J) whether each raw frame measured it.
        failed: (B,) runs where a test move fitted the workspace box neither way.
    """

    H: FloatArray
    valid: BoolArray
    last: Observation
    target_px: FloatArray
    frame_valid: BoolArray
    failed: BoolArray


class ServoWorld:
    """A world as one servo call sees it: B runs, J >= 2 cameras, a commanded position."""

    def __init__(self, world: World, safety: SafetyLimits) -> None:
        self.world, self.safety = world, safety
        self.B, self.J = world.n_runs, world.n_cameras
        if self.J < 2:
            raise RankDeficientError(
                f"{self.J} camera(s): one camera gives 2 equations for 3 unknowns "
                "(eq. 6 is under-determined); use at least two cameras"
            )
        self.position = np.array(world.position_mm(), dtype=float)
        outside = ~inside_box(self.position, safety)
        if outside.any():
            b = int(np.argmax(outside))
            raise ConfigError(
                "safety.workspace_min_mm/workspace_max_mm",
                (safety.workspace_min_mm, safety.workspace_max_mm),
                f"a box containing the start position; run {b} starts at "
                f"{self.position[b].round(1).tolist()} mm",
            )
        self.trajectory = [self.position.copy()]
        self._frames: list[Observation] | None = None  # raw frames, kept during test moves

    def observe(self) -> Observation:
        obs = checked(self.world.observe(), self.B, self.J)
        if self._frames is not None:
            self._frames.append(obs)
        return obs

    def observe_averaged(self, n: int) -> Observation:
        """The mean of `n` frames per camera over the frames that measured it."""
        frames = [self.observe() for _ in range(n)]
        if n == 1:
            return frames[0]
        valid = np.stack([f.valid for f in frames])
        count = valid.sum(axis=0)

        def mean(name: str) -> FloatArray:
            values = np.stack([np.nan_to_num(getattr(f, name)) for f in frames])
            avg = values.sum(axis=0) / np.maximum(count, 1)[..., None]
            return np.where(count[..., None] > 0, avg, np.nan)

        return Observation(mean("tool_px"), mean("target_px"), count > 0)

    def move(self, delta: FloatArray, active: BoolArray) -> None:
        delta = np.where(active[:, None], delta, 0.0)
        self.world.move(delta, active)
        self.position = self.position + delta
        self.trajectory.append(self.position.copy())

    def move_in_pieces(self, delta: FloatArray, active: BoolArray) -> None:
        """Make `delta` (B, 3) in equal pieces no longer than `safety.max_step_mm`."""
        length = float(np.max(np.linalg.norm(delta, axis=1), initial=0.0))
        pieces = max(1, int(np.ceil(length / self.safety.max_step_mm - 1e-12)))
        for _ in range(pieces):
            self.move(delta / pieces, active)

    def test_moves(
        self, D: FloatArray, active: BoolArray, repeats: int, frames_per_pose: int
    ) -> TestMoves:
        """Make the test moves d_i (columns of D, mm), each `repeats` times there and back.

        A run where +d_i would leave the workspace box makes -d_i instead and its image
        displacement is negated (the model is linear); one where neither fits makes no
        move and is reported `failed`.
        """
        self._frames = []
        before = self.observe_averaged(frames_per_pose)
        total = np.zeros((self.B, self.J, 2, 3))
        count = np.zeros((self.B, self.J, 3))
        failed = np.zeros(self.B, dtype=bool)
        for i, d in enumerate(D.T):
            sign = orient_test_move(d, self.position, self.safety)
            failed |= active & (sign == 0)
            for leg in range(2 * repeats - 1):
                direction = sign if leg % 2 == 0 else -sign  # there, back, there, ...
                self.move_in_pieces(direction[:, None] * d, active)
                after = self.observe_averaged(frames_per_pose)
                both = after.valid & before.valid
                step = np.where(both[..., None], after.tool_px - before.tool_px, 0.0)
                # each leg measures ±sign·d_i; turn it into the image of +d_i
                total[..., i] += step * (sign if leg % 2 == 0 else -sign)[:, None, None]
                count[..., i] += both
                before = after
        F = total / np.maximum(count, 1)[..., None, :]
        frames, self._frames = self._frames, None
        return TestMoves(
            H=stack_H(F),
            valid=np.all(count > 0, axis=-1),
            last=before,
            target_px=np.stack([f.target_px for f in frames]),
            frame_valid=np.stack([f.valid for f in frames]),
            failed=failed,
        )
