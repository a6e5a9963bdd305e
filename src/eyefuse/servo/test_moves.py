"""The test moves (paper Section 2.2, step 1; eq. 7) and the servo's side of a world.

Everything the loop receives from a `World` passes `world.check_observation` (wrong
shapes refused, non-finite or absurd pixels marked invalid per point); everything it
sends goes through `ServoWorld.move`, which hands the world copies, reads the robot's own
report of where the tool is after every move and compares it with the command
(`core.motion_check`): a run whose arm did not do what it was told is never commanded
again, and the workspace box applies to where the robot says it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..core.fusion import stack_H
from ..core.motion_check import judge_motion
from ..core.rank import determinacy
from ..core.safety import SafetyLimits, inside_box, orient_test_move, pieces_needed
from ..core.status import Status
from ..errors import ConfigError, MeasurementError, RankDeficientError
from ..world import Observation, World, check_observation, check_position

__all__ = ["DEFAULT_REPEATABILITY_MM", "ServoWorld", "TestMoves", "check_test_moves"]

DEFAULT_REPEATABILITY_MM = 0.1
"""The repeatability assumed for a world that does not state its own (`repeatability_mm`):
a typical industrial arm's ISO 9283 RP is 0.02-0.1 mm; a world that moves less precisely
must say so, or it is stopped as ROBOT_MISMATCH at its first imprecise move."""

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class TestMoves:
    """One set of test moves.

    Attributes:
        H: (B, 2J, 3) image displacements of +d_i, px (zero where not measured).
        valid: (B, J) cameras that saw the tool before and after every test move at
            least once (the test moves need only the tool).
        last: the observation at the last pose.
        target_px: (F, B, J, 2) target image in every raw frame taken, px.
        frame_valid: (F, B, J) whether each raw frame saw the target.
        failed: (B,) runs where a test move fitted the workspace box neither way.
    """

    H: FloatArray
    valid: BoolArray
    last: Observation
    target_px: FloatArray
    frame_valid: BoolArray
    failed: BoolArray


class ServoWorld:
    """A world as one servo call sees it: B runs, J >= 2 cameras, the reported position.

    Attributes:
        position: (B, 3) where the robot last said the tool is, mm.
        trajectory: every reported position, one (B, 3) per move, mm.
        stopped: (B,) `Status.ROBOT_MISMATCH` or `Status.STALLED` where the arm did not do
            what it was told (0 elsewhere); such a run is never commanded again.
        reasons: per run, what the arm did wrong ("" where nothing); a world that knows
            why its robot stopped (its `stop_reason`, e.g. a networked robot that stopped
            answering, whose position is then NaN) gives that instead.
        repeatability_mm: the arm's stated repeatability (`World.repeatability_mm`, else
            `DEFAULT_REPEATABILITY_MM`), the basis of the motion check's tolerance.
    """

    def __init__(self, world: World, safety: SafetyLimits) -> None:
        self.world, self.safety = world, safety
        self.B, self.J = world.n_runs, world.n_cameras
        # (`servo.config.check_world` refused B < 1 and J < 2 before)
        stated = getattr(world, "repeatability_mm", DEFAULT_REPEATABILITY_MM)
        if not (isinstance(stated, int | float) and np.isfinite(stated) and stated >= 0):
            raise ConfigError("world.repeatability_mm", stated, "a length in mm >= 0")
        self.repeatability_mm = float(stated)
        self.stopped = np.zeros(self.B, dtype=np.int8)
        self.reasons = [""] * self.B
        self.position = check_position(world.position_mm(), self.B)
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
        self._poses: list[tuple[FloatArray, Observation]] | None = None  # `log_poses`

    def observe(self) -> Observation:
        obs = check_observation(self.world.observe(), self.B, self.J)
        if self._frames is not None:
            self._frames.append(obs)
        return obs

    def observe_averaged(self, n: int) -> Observation:
        """The mean of `n` frames per camera and point over the frames that saw it."""
        frames = [self.observe() for _ in range(n)]
        if n == 1:
            return self._pose(frames[0])

        def mean(name: str) -> tuple[FloatArray, BoolArray]:
            count = np.stack([getattr(f, name + "_valid") for f in frames]).sum(axis=0)
            values = np.stack([np.nan_to_num(getattr(f, name + "_px")) for f in frames])
            avg = values.sum(axis=0) / np.maximum(count, 1)[..., None]
            return np.where(count[..., None] > 0, avg, np.nan), count > 0

        (tool, tool_valid), (target, target_valid) = mean("tool"), mean("target")
        return self._pose(Observation(tool, target, tool_valid, target_valid))

    def _pose(self, obs: Observation) -> Observation:
        if self._poses is not None:
            self._poses.append((self.position.copy(), obs))
        return obs

    def log_poses(self) -> None:
        """From now on keep every test-move pose: the reported position and its frame."""
        self._poses = []

    def take_poses(self, runs: BoolArray) -> tuple[FloatArray, FloatArray, BoolArray]:
        """The poses kept since `log_poses` (and stop keeping them): (L, B, 3) each pose
        relative to the current position, mm, (L, B, J, 2) the tool's image there, px,
        and (L, B, J) where it was seen in `runs` (B,)."""
        poses, self._poses = self._poses or [], None
        if not poses:
            return (
                np.zeros((0, self.B, 3)),
                np.zeros((0, self.B, self.J, 2)),
                np.zeros((0, self.B, self.J), dtype=bool),
            )
        offsets = np.stack([p for p, _ in poses]) - self.position[None]
        tool = np.stack([o.tool_px for _, o in poses])
        valid = np.stack([o.tool_valid for _, o in poses]) & runs[None, :, None]
        finite = np.asarray(np.isfinite(offsets).all(axis=-1), dtype=bool)
        return offsets, tool, valid & finite[..., None]

    def _reported(self) -> FloatArray:
        """(B, 3) the robot's own report of the tool position after a move, mm.

        A run whose report is not finite keeps NaN here, which the motion check takes as
        a disagreement: that run stops, the batch goes on (`check_position` refuses
        anything else that is not a (B, 3) array of numbers).
        """
        reported = self.world.position_mm()
        try:
            return check_position(reported, self.B)
        except MeasurementError:
            values = np.asarray(reported)
            if values.shape != (self.B, 3) or not np.issubdtype(values.dtype, np.number):
                raise
            return values.astype(float)

    def move(self, delta: FloatArray, active: BoolArray) -> None:
        """Command `delta` (B, 3) mm in the `active` (B,) runs (zero in the others), then
        compare what the robot reports with what was commanded.

        The world gets copies: one that edits them in place cannot change what the
        servo commanded. A run whose arm already failed the check is not commanded.
        """
        go = active & (self.stopped == 0)
        delta = np.where(go[:, None], delta, 0.0)
        self.world.move(delta.copy(), go.copy())
        reported = self._reported()
        verdict = judge_motion(delta, reported - self.position, go, self.repeatability_mm)
        failed = np.flatnonzero(verdict.failed)
        if failed.size:
            told = getattr(self.world, "stop_reason", "")
            for b in failed:
                self.reasons[b] = told or verdict.describe(int(b))
        self.stopped[verdict.mismatch] = int(Status.ROBOT_MISMATCH)
        self.stopped[verdict.stalled] = int(Status.STALLED)
        # the box and the next move start from where the robot says it is
        self.position = np.where(np.isfinite(reported), reported, self.position)
        self.trajectory.append(self.position.copy())

    def can_move(self, delta: FloatArray, active: BoolArray) -> BoolArray:
        """(B,) whether the robot says it can make `delta` (B, 3) in the `active` runs
        (`World.can_move`; True where it has no such method, and where not `active`).

        Raises:
            MeasurementError: the world's answer is not B booleans.
        """
        ask = getattr(self.world, "can_move", None)
        active = active & (self.stopped == 0)
        if ask is None or not active.any():
            return np.ones(self.B, dtype=bool)
        answer = np.asarray(ask(np.where(active[:, None], delta, 0.0), active.copy()))
        if answer.shape != (self.B,) or answer.dtype != np.bool_:
            raise MeasurementError(
                f"can_move() gave {answer.dtype} of shape {answer.shape}, expected ({self.B},) "
                "booleans (whether the robot can make each run's move)"
            )
        return answer | ~active

    def move_in_pieces(self, delta: FloatArray, active: BoolArray) -> None:
        """Make `delta` (B, 3) in equal pieces no longer than `safety.max_step_mm`."""
        length = float(np.max(np.linalg.norm(delta, axis=1), initial=0.0))
        pieces = pieces_needed(length, self.safety)
        for _ in range(pieces):
            self.move(delta / pieces, active)

    def test_moves(
        self, D: FloatArray, active: BoolArray, repeats: int, frames_per_pose: int
    ) -> TestMoves:
        """Make the test moves d_i (columns of D, mm), each `repeats` times there and back.

        A run where +d_i would leave the workspace box, or where the world says its robot
        cannot make it (`can_move`), makes -d_i instead and its image displacement is
        negated (the model is linear); one where neither is possible makes no move and is
        reported `failed`.
        """
        self._frames = []
        before = self.observe_averaged(frames_per_pose)
        total = np.zeros((self.B, self.J, 2, 3))
        count = np.zeros((self.B, self.J, 3))
        failed = np.zeros(self.B, dtype=bool)

        def reachable(moves: FloatArray, runs: BoolArray) -> BoolArray:
            return self.can_move(moves, runs & active)

        for i, d in enumerate(D.T):
            sign = orient_test_move(d, self.position, self.safety, reachable)
            failed |= active & (sign == 0)
            for leg in range(2 * repeats - 1):
                direction = sign if leg % 2 == 0 else -sign  # there, back, there, ...
                self.move_in_pieces(direction[:, None] * d, active)
                after = self.observe_averaged(frames_per_pose)
                both = after.tool_valid & before.tool_valid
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
            frame_valid=np.stack([f.target_valid for f in frames]),
            failed=failed,
        )


def check_test_moves(H: FloatArray, valid: BoolArray, safety: SafetyLimits) -> FloatArray:
    """(B,) conditioning of the test moves' H; refuse if no run determines a 3D move.

    Raises:
        RankDeficientError: in no run do the cameras that saw every test move see three
            independent directions.
    """
    cond = determinacy(H, valid.astype(float))
    if np.all(cond < safety.min_conditioning):
        raise RankDeficientError(
            f"the test moves give a fusion matrix H that does not determine a 3D move "
            f"(σ_min/σ_max = {float(np.max(cond)):.3g} < {safety.min_conditioning} in every "
            f"run, cameras seen in all test frames: {int(valid.sum(axis=1).max())} of "
            f"{valid.shape[1]}); the cameras must see three independent directions: are two "
            "optical axes parallel, or is a camera not seeing the tool? Add or move a camera."
        )
    return cond
