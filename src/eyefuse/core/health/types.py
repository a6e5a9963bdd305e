"""What the camera monitor is shown (`Evidence`) and what it says: states, flags, decisions,
per-frame verdicts (`CameraHealth`), the event log (`HealthEvents`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

__all__ = ["CameraHealth", "CameraState", "Check", "Decision", "Evidence", "HealthEvents"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


class CameraState(IntEnum):
    """One camera in one run at one iteration."""

    IN_USE = 0
    UNSEEN = 1
    """No valid measurement this frame (or none during the test moves)."""
    REJECTED = 2
    """This frame failed a check; the camera stays admitted."""
    ISOLATED = 3
    """Failed repeatedly; weight 0 until it agrees with the others again."""
    BLIND = 4
    """Its test-move images are lost in its noise; weight 0 until new test moves."""


class Check(IntEnum):
    """Why a camera was flagged (bit flags, combined with |)."""

    NONE = 0
    TARGET_STEP = 1
    TOOL_MOTION = 2
    CROSS_CHECK = 4
    TEST_MOVES = 8
    NOISE = 16
    """Its σ̂ is more than `noise_ratio` times the best camera's in use."""
    FROZEN = 32
    """The arm moved (far enough to shift the tool's image by more than the camera's σ̂),
    yet the camera reported the tool at exactly the same pixel again: a
    camera with sensor noise never repeats a measurement to the last bit (a hung driver,
    a frame buffer that is no longer refreshed)."""
    CALIBRATION = 64
    """Raised by the perspective estimator, not the monitor: the camera's self-calibration
    does not fit its own points, or its target image disagrees with the other calibrated
    cameras (`core.estimators.perspective`)."""


class Decision(IntEnum):
    ISOLATE = 1
    READMIT = 2
    BLIND = 3


@dataclass(frozen=True, kw_only=True)
class Evidence:
    """What the servo shows the monitor after each observation (B runs, J cameras).

    Built with keywords only (twelve arrays are too many to pass by position).

    Attributes:
        iteration: correction moves made so far.
        tool_px, target_px: (B, J, 2) this frame, px.
        valid: (B, J) usable this frame (and during the test moves that built H).
        previous_tool_px, previous_target_px: (B, J, 2) the frame before, px.
        previous_valid: (B, J).
        moved_mm: (B, 3) move commanded between the two frames, mm.
        affine: (B, J, 2, 3) R̂^j from the test moves, px/mm.
        H: (B, 2J, 3) fusion matrix, px.
        z: (B, 2J) image error, px, of every camera with a measurement.
        running: (B,) runs still going; the others are judged but never decided on.
    """

    iteration: int
    tool_px: FloatArray
    target_px: FloatArray
    valid: BoolArray
    previous_tool_px: FloatArray
    previous_target_px: FloatArray
    previous_valid: BoolArray
    moved_mm: FloatArray
    affine: FloatArray
    H: FloatArray
    z: FloatArray
    running: BoolArray


@dataclass(frozen=True)
class CameraHealth:
    """The monitor's verdict on one frame.

    Attributes:
        weights: (B, J) weights for the fusion, 0 = not used.
        state: (B, J) `CameraState` codes (int8).
        flags: (B, J) `Check` bits raised this frame (int8).
        sigma_px: (B, J) estimated noise σ per coordinate, px.
        changed: (B,) a camera of the run was isolated, re-admitted or found blind: the
            estimates before and after come from different cameras.
    """

    weights: FloatArray
    state: NDArray[np.int8]
    flags: NDArray[np.int8]
    sigma_px: FloatArray
    changed: NDArray[np.bool_]


@dataclass(frozen=True)
class HealthEvents:
    """Every ISOLATE / READMIT / BLIND decision of a servo call, N events.

    Attributes:
        iteration: (N,) correction iteration at which it was taken (0 = after the first
            test moves; a decision at new test moves carries the iteration they follow).
        run: (N,) run index b.
        camera: (N,) camera index j.
        decision: (N,) `Decision` codes.
        reason: (N,) `Check` bits behind it (NONE for READMIT).
    """

    iteration: IntArray
    run: IntArray
    camera: IntArray
    decision: NDArray[np.int8]
    reason: NDArray[np.int8]

    def first(self, decisions: Sequence[Decision], n_runs: int, n_cameras: int) -> IntArray:
        """(B, J) iteration of the first of `decisions` per run and camera, -1 if none."""
        out = np.full((n_runs, n_cameras), -1, dtype=np.int64)
        pick = np.isin(self.decision, [int(d) for d in decisions])
        # reversed, so the earliest event is written last
        for it, b, j in zip(
            self.iteration[pick][::-1], self.run[pick][::-1], self.camera[pick][::-1], strict=True
        ):
            out[b, j] = it
        return out

    def __len__(self) -> int:
        return int(self.iteration.shape[0])
