"""Robot failures a simulated world can inject: an arm that does not move as commanded.

The camera faults (`sim.faults`) break what the servo sees; these break what it does.
Each is a frozen setting whose `motion` hook turns the commanded move into the one the arm
really makes; `MisbehavingRobot` wraps any world with one. The arm's encoders stay honest:
`position_mm()` reports where the tool really is, which is what a real controller reports
when its drive is off, its base frame is miswired, or a unit is wrong in an adapter.

- `Stalled`: no motion at all (drive off, e-stop, brake on);
- `Scaled`: every move `factor` times as long (a unit error, a wrong gear ratio);
- `AxisFlipped`: one axis moves the wrong way (a sign error in a base frame);
- `AxesSwapped`: two axes exchanged (a miswired or misnamed frame);
- `Rotated`: the motion turned by a small rotation (a base frame mounted askew);
- `LostSteps`: each move lost with some probability (a dropped command).

Every fault starts at move `after` (0: the first test move), so "moves ten times too far
after the test moves" is `Scaled(10.0, after=3)` with three single-piece test moves.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..world import World, WorldWrapper
from .faults import _rotation as rotation_from_rotvec

__all__ = [
    "AxesSwapped",
    "AxisFlipped",
    "LostSteps",
    "MisbehavingRobot",
    "RobotFault",
    "Rotated",
    "Scaled",
    "Stalled",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class RobotFault(ABC):
    """How the arm really moves when commanded `delta_mm`, from move number `after` on."""

    after: int = field(default=0, kw_only=True)

    def __post_init__(self) -> None:
        if not (isinstance(self.after, int) and self.after >= 0):
            raise ConfigError("robot_fault.after", self.after, "a move index >= 0")

    @abstractmethod
    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        """(B, 3) the move the arm makes for the commanded (B, 3) move, mm."""


@dataclass(frozen=True)
class Stalled(RobotFault):
    """The arm does not move."""

    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        return np.zeros_like(delta_mm)


@dataclass(frozen=True)
class Scaled(RobotFault):
    """Every move is `factor` times the commanded one."""

    factor: float = 10.0

    def __post_init__(self) -> None:
        super().__post_init__()
        if not np.isfinite(self.factor):
            raise ConfigError("robot_fault.factor", self.factor, "a finite number")

    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        return self.factor * delta_mm


def _axis(key: str, value: int) -> None:
    if value not in (0, 1, 2):
        raise ConfigError(key, value, "an axis index 0 (x), 1 (y) or 2 (z)")


@dataclass(frozen=True)
class AxisFlipped(RobotFault):
    """Axis `axis` moves the wrong way."""

    axis: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        _axis("robot_fault.axis", self.axis)

    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        out = delta_mm.copy()
        out[:, self.axis] *= -1.0
        return out


@dataclass(frozen=True)
class AxesSwapped(RobotFault):
    """Axes `first` and `second` are exchanged."""

    first: int = 0
    second: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        _axis("robot_fault.first", self.first)
        _axis("robot_fault.second", self.second)
        if self.first == self.second:
            raise ConfigError("robot_fault.second", self.second, "an axis other than `first`")

    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        out = delta_mm.copy()
        out[:, [self.first, self.second]] = delta_mm[:, [self.second, self.first]]
        return out


@dataclass(frozen=True)
class Rotated(RobotFault):
    """The motion is turned by the rotation vector `rotation_deg` (base frame, deg)."""

    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 20.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.rotation_deg) != 3 or not np.all(np.isfinite(self.rotation_deg)):
            raise ConfigError("robot_fault.rotation_deg", self.rotation_deg, "a finite 3-vector")

    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        turn = rotation_from_rotvec(np.deg2rad(np.asarray(self.rotation_deg, float)))
        return delta_mm @ turn.T


@dataclass(frozen=True)
class LostSteps(RobotFault):
    """Each move (per run) is lost, not made at all, with `probability`."""

    probability: float = 0.3

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (np.isfinite(self.probability) and 0 <= self.probability <= 1):
            raise ConfigError("robot_fault.probability", self.probability, "0 <= p <= 1")

    def motion(self, delta_mm: FloatArray, rng: np.random.Generator) -> FloatArray:
        kept = np.asarray(rng.random(delta_mm.shape[0]) >= self.probability)
        return np.where(kept[:, None], delta_mm, 0.0)


class MisbehavingRobot(WorldWrapper):
    """`world` with an arm that moves as `fault` says; cameras and encoders unchanged.

    Args:
        world: the world to wrap (its `move` receives the faulty motion).
        fault: how the arm misbehaves.
        rng: randomness of the fault (only `LostSteps` draws).
    """

    def __init__(self, world: World, fault: RobotFault, rng: np.random.Generator) -> None:
        super().__init__(world)
        self.fault, self.rng = fault, rng
        self.moves = 0

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        delta = np.asarray(delta_mm, dtype=float)
        if self.moves >= self.fault.after:
            delta = self.fault.motion(delta, self.rng)
        self.moves += 1
        self.world.move(delta, active)
