"""How a run ended."""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = ["CONVERGED", "Status"]


class Status(IntEnum):
    """The outcome of one run; stored per run as a small integer array."""

    RUNNING = 0
    IMAGE_STEP = 1
    """Converged: in every camera the tool moved less than d2 px (criterion d2)."""
    CARTESIAN_STEP = 2
    """Converged: the last three correction moves were each shorter than d3 mm (d3)."""
    MAX_ITERATIONS = 3
    """Stopped by I_max without a convergence criterion firing."""
    DIVERGED = 4
    """Aborted: the estimated error grew over the divergence window."""
    UNDETERMINED = 5
    """Stopped safely: the cameras in use no longer determine a 3D move (rank(H) < 3)."""
    ABORTED = 6
    """Aborted: no safe move existed: the estimate was not finite, or a test move was
    possible neither way (it left the workspace box, or the robot said it could not make
    it: `World.can_move`); no move was commanded."""
    COVARIANCE = 7
    """Converged: the estimator's own covariance says the error is small enough."""
    ROBOT_MISMATCH = 8
    """Stopped: the robot's reported motion disagreed with the command (a scaled, flipped,
    permuted or rotated move); `ServoResult.reasons` says which axis, by how much."""
    STALLED = 9
    """Stopped: the robot did not move when commanded (drive off, e-stop, brake on)."""

    def __str__(self) -> str:
        """The member's name (`IMAGE_STEP`), not its code: what a user prints."""
        return self.name

    def __format__(self, spec: str) -> str:
        """The name for `f"{status}"` and string specs; the code for numeric ones (`:d`)."""
        if spec and spec[-1] in "bcdnoxXeEfFgG%":
            return format(int(self), spec)
        return format(self.name, spec)

    @property
    def converged(self) -> bool:
        return self in (Status.IMAGE_STEP, Status.CARTESIAN_STEP, Status.COVARIANCE)


CONVERGED = np.zeros(max(Status) + 1, dtype=bool)
"""Indexed by an array of status codes: which of them claim convergence
(`Status.converged`), without a Python loop over the runs."""
CONVERGED[[int(s) for s in Status if s.converged]] = True
