"""The kinematic driver: a simulated point arm, optionally one that misbehaves.

The tool point moves exactly as commanded, at once, unless a robot fault of
`eyefuse.sim.robot_faults` (`Stalled`, `Scaled`, `AxisFlipped`, ...) turns the commanded
move into the one the arm really makes; the encoders stay honest, so `position_mm` says
where the tool really went (what a real controller reports when its base frame is
miswired or a unit is wrong). For tests of halting, a move can take wall time:
`time_scale` × its length / `speed_mm_s`; a halt then stops the tool part of the way.
A guarded move travels the whole delta (the point touches nothing) and reports 0 N.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import threading
import time

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...sim import robot_faults
from ...sim.robot_faults import RobotFault
from .base import MoveKind, as_delta, parse_triple

__all__ = ["ROBOT_FAULTS", "KinematicDriver", "add_arguments", "from_args", "parse_robot_fault"]

FloatArray = NDArray[np.float64]


def _kebab(name: str) -> str:
    return re.sub(r"(?<!^)(?=[A-Z])", "-", name).lower()


ROBOT_FAULTS: dict[str, type[RobotFault]] = {
    _kebab(name): cls
    for name in robot_faults.__all__
    if isinstance(cls := getattr(robot_faults, name), type)
    and issubclass(cls, RobotFault)
    and cls is not RobotFault
}
"""The faults of `sim.robot_faults` by command-line name ("stalled", "axis-flipped", ...)."""


def parse_robot_fault(text: str) -> RobotFault:
    """The fault `NAME[:KEY=VALUE...]`: "scaled:factor=2:after=3", "rotated:rotation_deg=0,0,5".

    Raises:
        ConfigError: an unknown name or key, or a value the fault refuses.
    """
    name, *settings = text.split(":")
    if name not in ROBOT_FAULTS:
        raise ConfigError("--robot-fault", text, "one of " + ", ".join(ROBOT_FAULTS))
    cls = ROBOT_FAULTS[name]
    defaults = {f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)}
    kwargs: dict[str, object] = {}
    for setting in settings:
        key, _, value = setting.partition("=")
        if key not in defaults:
            raise ConfigError("--robot-fault", text, f"keys of {name}: {', '.join(defaults)}")
        default = defaults[key]
        try:
            if isinstance(default, tuple):
                kwargs[key] = tuple(float(v) for v in value.split(","))
            else:
                kwargs[key] = type(default)(value)
        except ValueError:
            raise ConfigError(
                f"--robot-fault {key}", value, f"a {type(default).__name__} like {default!r}"
            ) from None
    return cls(**kwargs)  # type: ignore[arg-type]


class KinematicDriver:
    """A point arm that goes where it is told, or where `fault` sends it.

    Args:
        start_mm: (3,) the tool point at start, task frame, mm.
        speed_mm_s: the nominal tool speed, mm/s (what the node's speed limit judges).
        time_scale: wall-clock seconds a move takes per second of its nominal duration
            (0: instant; 1: real time).
        fault: how the arm misbehaves (None: it does not).
        rng: randomness of the fault (only `LostSteps` draws).
    """

    name = "kinematic"
    repeatability_mm = 0.0

    def __init__(
        self,
        start_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
        speed_mm_s: float = 100.0,
        time_scale: float = 0.0,
        fault: RobotFault | None = None,
        rng: np.random.Generator | None = None,
    ) -> None:
        if not (np.isfinite(speed_mm_s) and speed_mm_s > 0):
            raise ConfigError("kinematic.speed_mm_s", speed_mm_s, "a speed in mm/s > 0")
        if not (np.isfinite(time_scale) and time_scale >= 0):
            raise ConfigError("kinematic.time_scale", time_scale, "a factor >= 0")
        self._position = as_delta(start_mm).copy()
        self._speed, self._time_scale = float(speed_mm_s), float(time_scale)
        self.fault, self._rng = fault, rng or np.random.default_rng(0)
        self.moves = 0
        """Moves started so far (the fault's `after` counts these)."""
        self._halted = threading.Event()
        self._lock = threading.Lock()

    def position_mm(self) -> FloatArray:
        with self._lock:
            return self._position.copy()

    def move(self, delta_mm: FloatArray) -> None:
        self._travel(as_delta(delta_mm))

    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> float:
        self._travel(as_delta(delta_mm))
        return 0.0

    def reach_problem(self, delta_mm: FloatArray) -> str | None:
        as_delta(delta_mm)
        return None  # a point arm reaches everywhere (the robot node's box still applies)

    def speed_mm_s(self, delta_mm: FloatArray, kind: MoveKind) -> float:
        return self._speed

    def halt(self) -> None:
        self._halted.set()

    def resume(self) -> None:
        self._halted.clear()

    def joints(self) -> tuple[float, ...]:
        return ()

    def close(self) -> None:
        self.halt()

    def _travel(self, delta: FloatArray) -> None:
        if self._halted.is_set():
            return
        motion = delta
        if self.fault is not None and self.moves >= self.fault.after:
            motion = self.fault.motion(delta[None, :], self._rng)[0]
        self.moves += 1
        start = self.position_mm()
        duration = self._time_scale * float(np.linalg.norm(delta)) / self._speed
        fraction = 1.0
        if duration > 0:
            t0 = time.monotonic()
            if self._halted.wait(duration):  # halted part of the way
                fraction = min(1.0, (time.monotonic() - t0) / duration)
        with self._lock:
            self._position = start + fraction * motion


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The kinematic driver's options."""
    group = parser.add_argument_group("--driver kinematic")
    group.add_argument(
        "--start-mm",
        type=parse_triple,
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,Z",
        help="the tool point at start, task frame, mm (default 0,0,0)",
    )
    group.add_argument(
        "--kinematic-speed-mm-s",
        type=float,
        metavar="MM_S",
        default=100.0,
        help="the nominal tool speed, mm/s (default 100)",
    )
    group.add_argument(
        "--kinematic-time-scale",
        type=float,
        metavar="FACTOR",
        default=0.0,
        help="wall-clock time per nominal second of a move (default 0: instant)",
    )
    group.add_argument(
        "--robot-fault",
        metavar="NAME[:KEY=VALUE...]",
        help="make the arm misbehave: " + ", ".join(ROBOT_FAULTS) + " (eyefuse.sim.robot_faults),"
        " e.g. scaled:factor=2:after=3",
    )
    group.add_argument(
        "--robot-fault-seed", type=int, metavar="SEED", default=0, help="seed of lost-steps"
    )


def from_args(args: argparse.Namespace) -> KinematicDriver:
    """The kinematic driver the options describe.

    Raises:
        ConfigError: a bad speed, time scale or fault.
    """
    fault = parse_robot_fault(args.robot_fault) if args.robot_fault else None
    return KinematicDriver(
        args.start_mm,
        args.kinematic_speed_mm_s,
        args.kinematic_time_scale,
        fault,
        np.random.default_rng(args.robot_fault_seed),
    )
