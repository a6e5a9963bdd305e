"""The `Driver` protocol: what the robot node needs from an arm, and `DriverError`.

A driver moves the tool point by relative Cartesian moves in the task frame (mm, the
frame of `World`) and reports where its encoders say the tool is. Every method but
`halt` and `resume` is called from one thread (the robot node's worker); `halt` may be
called from any thread at any time, also while a move runs: the arm stops, the move
returns early, and every later move returns at once without moving until `resume`.
"""

from __future__ import annotations

from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from ...errors import EyefuseError
from ..cli import numbers

__all__ = ["Driver", "DriverError", "MoveKind", "as_delta", "parse_triple"]

FloatArray = NDArray[np.float64]
MoveKind = Literal["move", "guarded"]


class DriverError(EyefuseError):
    """The arm did not do what it was asked; the message names what failed and what to do."""


class Driver(Protocol):
    """An arm behind the robot node.

    Attributes:
        name: the driver's kind ("kinematic", "scene", "ur").
        repeatability_mm: the arm's stated repeatability (ISO 9283 RP), mm (0: exact).
    """

    name: str
    repeatability_mm: float

    def position_mm(self) -> FloatArray:
        """(3,) tool point from the encoders, task frame, mm.

        Raises:
            DriverError: the arm cannot be read.
        """
        ...

    def move(self, delta_mm: FloatArray) -> None:
        """Move the tool point by (3,) `delta_mm` along a straight line; return when settled.

        Returns early, the arm at rest where it stopped, if `halt` is called meanwhile.

        Raises:
            DriverError: the move failed (out of reach, a protective stop, a lost link).
        """
        ...

    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> float:
        """Move along (3,) `delta_mm` until the contact force exceeds `force_n`, N.

        Returns:
            The contact force at the end, N (NaN: the arm has no force sensing).

        Raises:
            DriverError: as `move`.
        """
        ...

    def reach_problem(self, delta_mm: FloatArray) -> str | None:
        """Why the arm could not move the tool point by (3,) `delta_mm` from where it is now
        (out of reach, a joint limit, the controller's safety limits), None if it could;
        nothing moves. The robot node answers a "check" command with it.

        Raises:
            DriverError: the arm cannot be asked (a lost link).
        """
        ...

    def speed_mm_s(self, delta_mm: FloatArray, kind: MoveKind) -> float:
        """The top tool speed this move would reach at the driver's settings, mm/s."""
        ...

    def halt(self) -> None:
        """Stop the arm now and make every move return at once until `resume` (any thread)."""
        ...

    def resume(self) -> None:
        """Allow moves again after a `halt` (any thread)."""
        ...

    def joints(self) -> tuple[float, ...]:
        """The joint positions, rad (empty: the driver has none to give)."""
        ...

    def close(self) -> None:
        """Stop the arm and release the connection; the driver is unusable after."""
        ...


def as_delta(delta_mm: FloatArray | tuple[float, float, float]) -> FloatArray:
    """`delta_mm` as a finite (3,) float array.

    Raises:
        DriverError: not three finite numbers.
    """
    delta = np.asarray(delta_mm, dtype=float).reshape(-1)
    if delta.shape != (3,) or not np.all(np.isfinite(delta)):
        raise DriverError(f"a move must be three finite numbers in mm, not {delta_mm!r}")
    return delta


def parse_triple(text: str) -> tuple[float, float, float]:
    """The text "X,Y,Z" as three finite floats (an argparse type).

    Raises:
        argparse.ArgumentTypeError: not three finite comma-separated numbers.
    """
    x, y, z = numbers(3, "three numbers X,Y,Z")(text)
    return x, y, z
