"""Did the arm do what it was told? Commanded moves against the robot's own report.

The servo commands relative moves and, after each, reads where the robot's encoders say the
tool is (`World.position_mm`). The two must agree: a robot that did not move (drive off,
e-stop), moved a scaled, flipped, permuted or rotated version of the command (a unit or
frame error), or lost a move, is caught by the first move it gets wrong — the test moves
included — and that run stops before the error can compound.

Tolerance. A settled arm reaches a commanded pose within its repeatability (ISO 9283 RP,
itself a mean + 3σ bound); the reported displacement is the difference of two such poses,
so each axis may disagree by up to 2·RP. A little numerical slack (1e-9 of the move) keeps
an exact simulator exact. Nothing else is allowed: the uncalibrated method tolerates an
arm whose frame is wrong, but the workspace box and the step limit mean something only if
the arm moves as the controller believes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MotionVerdict", "judge_motion"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_AXES = "xyz"


@dataclass(frozen=True)
class MotionVerdict:
    """How B runs' arms carried out one commanded move.

    Attributes:
        stalled: (B,) asked to move farther than the tolerance and did not move at all.
        mismatch: (B,) moved, but not as commanded (some axis off by more than the tolerance).
        error_mm: (B, 3) reported minus commanded displacement, mm.
        tolerance_mm: the per-axis tolerance used, mm.
    """

    stalled: BoolArray
    mismatch: BoolArray
    error_mm: FloatArray
    commanded_mm: FloatArray
    tolerance_mm: float

    @property
    def failed(self) -> BoolArray:
        """(B,) runs whose arm did not do what it was told."""
        return self.stalled | self.mismatch

    def describe(self, b: int) -> str:
        """One sentence for run `b`: which axis disagreed by how much."""
        axis = int(np.argmax(np.abs(self.error_mm[b])))
        commanded = self.commanded_mm[b, axis]
        made = commanded + self.error_mm[b, axis]
        what = "did not move" if self.stalled[b] else "did not move as commanded"
        return (
            f"the arm {what}: along {_AXES[axis]} it moved {made:.3g} mm of "
            f"{commanded:.3g} mm commanded (off by {self.error_mm[b, axis]:.3g} mm, "
            f"tolerance {self.tolerance_mm:.3g} mm = 2 x the stated repeatability); "
            f"commanded {np.round(self.commanded_mm[b], 3).tolist()} mm, reported "
            f"{np.round(self.commanded_mm[b] + self.error_mm[b], 3).tolist()} mm"
        )


def judge_motion(
    commanded_mm: FloatArray,
    reported_mm: FloatArray,
    moving: BoolArray,
    repeatability_mm: float,
) -> MotionVerdict:
    """Compare commanded (B, 3) with reported (B, 3) displacements of the runs `moving` (B,).

    Args:
        commanded_mm: the moves sent, mm.
        reported_mm: the change of the robot's reported position over each move, mm.
        moving: runs that were sent a move (the others are not judged).
        repeatability_mm: the arm's stated repeatability RP, mm (0: an exact simulator).
    """
    length = np.linalg.norm(commanded_mm, axis=1)
    tolerance = 2.0 * repeatability_mm
    slack = tolerance + 1e-9 * np.maximum(length, 1.0)
    error = reported_mm - commanded_mm
    off = np.any(~(np.abs(error) <= slack[:, None]), axis=1)  # NaN reports count as off
    still = np.linalg.norm(reported_mm, axis=1) <= slack  # NaN: not still, but off
    # a move barely longer than the tolerance, made as commanded, reads "still" too: only a
    # move that is also off stalled (seen in the scene: 0.2 mm commanded and made to 0.3 um
    # at a 0.2 mm tolerance was called stalled and stopped a converging servo)
    stalled = moving & off & (length > slack) & still
    mismatch = moving & off & ~stalled
    return MotionVerdict(stalled, mismatch, error, commanded_mm, tolerance)
