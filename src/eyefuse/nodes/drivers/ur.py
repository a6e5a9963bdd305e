"""The UR driver: a Universal Robots arm through `ur_rtde` (extra `ur`). NOT YET RUN ON A ROBOT.

Written against ur_rtde 1.6.5's Python interface and tested only against a stand-in of it
(`tests/nodes/fake_rtde.py`: the same classes, methods and signatures, with simulated
motion, protective stops and lost connections); nobody has run it on a real controller
or URSim yet. Try it first in URSim, then on the arm with the speed slider low.

- Frames: the task frame is the robot's base frame, in mm, shifted by `origin_mm` (the
  task origin in the base frame); the tool keeps the orientation it had at connection.
- A move is `moveL` to the current pose + delta (asynchronous, at `speed_mm_s` and
  `acceleration_mm_s2`), after `isPoseWithinSafetyLimits` has accepted the target; the
  driver polls until the controller reports the move done and the tool at rest at the
  target. `halt` is `stopL` (from any thread; every RTDE call goes through one lock).
- A check (the servo asking before a test move, `Driver.reach_problem`) asks
  `isPoseWithinSafetyLimits` for the target and moves nothing.
- A guarded move is the same `moveL` at `guarded_speed_mm_s`, stopped by `stopL` once the
  norm of `getActualTCPForce` (zeroed by `zeroFtSensor` at its start) exceeds the force.
- Safety: before and during every move the safety status bits (`getSafetyStatusBits`:
  protective stop, safeguard stop, emergency stops, violation, fault, recovery) and the
  robot mode must allow motion; otherwise `DriverError` names what is set and what to do.
  A protective stop must be cleared on the teach pendant; the control script is then
  uploaded again (`reuploadScript`) before the next move.
- Connection: a lost link is re-made (`reconnect`) up to `reconnect_attempts` times,
  `reconnect_wait_s` apart, before a move or a reading; a link lost during a move is a
  `DriverError` (the controller may finish a move already sent: the driver cannot stop it).
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError, NotInstalledError
from .base import DriverError, MoveKind, as_delta, parse_triple

__all__ = ["SAFETY_STOPS", "URDriver", "add_arguments", "from_args"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

SAFETY_STOPS = {
    2: "protective stop",
    3: "recovery mode",
    4: "safeguard stop",
    5: "system emergency stop",
    6: "robot emergency stop",
    7: "emergency stop",
    8: "safety violation",
    9: "safety fault",
    10: "stopped for safety",
}
"""The bits of `getSafetyStatusBits` that forbid motion (0: normal, 1: reduced mode)."""

_ROBOT_RUNNING = 7  # getRobotMode: ROBOT_MODE_RUNNING
_ROBOT_MODES = {
    -1: "no controller",
    0: "disconnected",
    1: "confirm safety",
    2: "booting",
    3: "power off",
    4: "power on",
    5: "idle (brakes on)",
    6: "backdrive",
    8: "updating firmware",
}
_AT_REST_MM_S = 1.0  # the tool counts as still below this speed
_STALE_S = 0.25  # how long "done but not there" may last before it is believed


def _import_rtde() -> tuple[Any, Any]:
    try:
        import rtde_control
        import rtde_receive
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise NotInstalledError("ur-rtde", "ur") from exc
    return rtde_control.RTDEControlInterface, rtde_receive.RTDEReceiveInterface


class URDriver:
    """A UR arm as a `Driver`.

    Args:
        host: the controller's address.
        speed_mm_s: the tool speed of a move, mm/s.
        acceleration_mm_s2: the tool acceleration of a move and of a stop, mm/s².
        guarded_speed_mm_s: the tool speed of a guarded move, mm/s.
        origin_mm: (3,) the task frame's origin in the base frame, mm.
        repeatability_mm: the arm's stated repeatability (ISO 9283), mm: UR5e and UR3e
            0.03, UR10e 0.05, the CB3 arms 0.1.
        arrival_mm: a move has arrived when the tool is this close to its target, mm.
        reconnect_attempts: how often a lost link is re-made before giving up.
        reconnect_wait_s: the wait between two attempts, s.
        poll_s: the period at which a running move is watched, s.
        control_factory: makes the control interface from the host (default
            `rtde_control.RTDEControlInterface`; tests give a stand-in).
        receive_factory: makes the receive interface (default
            `rtde_receive.RTDEReceiveInterface`).

    Raises:
        DriverError: the controller cannot be reached.
        ConfigError: a speed, acceleration or tolerance out of range.
    """

    name = "ur"

    def __init__(
        self,
        host: str,
        speed_mm_s: float = 100.0,
        acceleration_mm_s2: float = 500.0,
        guarded_speed_mm_s: float = 10.0,
        origin_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
        repeatability_mm: float = 0.1,
        arrival_mm: float = 0.2,
        reconnect_attempts: int = 3,
        reconnect_wait_s: float = 0.5,
        poll_s: float = 0.004,
        control_factory: Callable[[str], Any] | None = None,
        receive_factory: Callable[[str], Any] | None = None,
    ) -> None:
        # moveL's own bounds: tool speed 0..3 m/s, acceleration 0..150 m/s²
        for key, value, top in (
            ("ur.speed_mm_s", speed_mm_s, 3000.0),
            ("ur.guarded_speed_mm_s", guarded_speed_mm_s, 3000.0),
            ("ur.acceleration_mm_s2", acceleration_mm_s2, 150000.0),
        ):
            if not (math.isfinite(value) and 0 < value <= top):
                raise ConfigError(key, value, f"0 < value <= {top:g} (moveL's range)")
        for key, value in (
            ("ur.repeatability_mm", repeatability_mm),
            ("ur.arrival_mm", arrival_mm),
        ):
            if not (math.isfinite(value) and value >= 0):
                raise ConfigError(key, value, "a length in mm >= 0")
        if not (isinstance(reconnect_attempts, int) and reconnect_attempts >= 0):
            raise ConfigError("ur.reconnect_attempts", reconnect_attempts, "an integer >= 0")
        self.host = host
        self.move_speed_mm_s, self.acceleration_mm_s2 = speed_mm_s, acceleration_mm_s2
        self.guarded_speed_mm_s = guarded_speed_mm_s
        self.origin_mm = as_delta(origin_mm)
        self.repeatability_mm, self.arrival_mm = repeatability_mm, arrival_mm
        self.reconnect_attempts, self.reconnect_wait_s = reconnect_attempts, reconnect_wait_s
        self.poll_s = poll_s
        if control_factory is None or receive_factory is None:
            control_cls, receive_cls = _import_rtde()
            control_factory = control_factory or control_cls
            receive_factory = receive_factory or receive_cls
        self._lock = threading.Lock()
        self._halted = threading.Event()
        try:
            self._receive = receive_factory(host)
            self._control = control_factory(host)
        except RuntimeError as error:
            raise DriverError(
                f"cannot connect to the UR controller at {host!r} ({error}): check the "
                "address, that the arm is powered on and in remote control mode"
            ) from None
        self._orientation = list(self._call(self._receive.getActualTCPPose)[3:6])

    # --- Driver ---------------------------------------------------------------------

    def position_mm(self) -> FloatArray:
        self._connect()
        return self._tcp_m() * 1000.0 - self.origin_mm

    def move(self, delta_mm: FloatArray) -> None:
        self._run(as_delta(delta_mm), self.move_speed_mm_s, None)

    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> float:
        delta = as_delta(delta_mm)
        if not float(np.linalg.norm(delta)) > 0:
            raise DriverError("a guarded move needs a direction: the delta is 0 mm long")
        if not (math.isfinite(force_n) and force_n > 0):
            raise DriverError(f"a guarded move needs a force threshold > 0 N, not {force_n!r}")
        return self._run(delta, self.guarded_speed_mm_s, force_n)

    def reach_problem(self, delta_mm: FloatArray) -> str | None:
        self._connect()
        return self._limits_problem(self._target(as_delta(delta_mm)))

    def speed_mm_s(self, delta_mm: FloatArray, kind: MoveKind) -> float:
        if kind == "guarded":
            return self.guarded_speed_mm_s
        # a trapezoidal profile: a short move never reaches the set speed
        length = float(np.linalg.norm(as_delta(delta_mm)))
        return min(self.move_speed_mm_s, math.sqrt(self.acceleration_mm_s2 * length))

    def halt(self) -> None:
        self._halted.set()
        try:
            if self._call(self._control.isConnected):
                self._call(self._control.stopL, self.acceleration_mm_s2 / 1000.0)
        except Exception as error:  # a halt must not raise: the controller's stops remain
            log.error("stopL on %s failed: %s", self.host, error)

    def resume(self) -> None:
        self._halted.clear()

    def joints(self) -> tuple[float, ...]:
        return tuple(float(q) for q in self._call(self._receive.getActualQ))

    def close(self) -> None:
        self.halt()
        for name, call in (
            ("stopScript", self._control.stopScript),
            ("control disconnect", self._control.disconnect),
            ("receive disconnect", self._receive.disconnect),
        ):
            try:
                self._call(call)
            except Exception as error:
                log.warning("%s on %s failed: %s", name, self.host, error)

    # --- moving ---------------------------------------------------------------------

    def _run(self, delta: FloatArray, speed_mm_s: float, force_n: float | None) -> float:
        """Move by `delta` (mm) at `speed_mm_s`; stop on a halt or above `force_n`."""
        if self._halted.is_set():
            return math.nan
        self._ready()
        control, receive = self._control, self._receive
        target = self._target(delta)
        problem = self._limits_problem(target)
        if problem is not None:
            raise DriverError(problem)
        if force_n is not None:
            self._call(control.zeroFtSensor)
        acceleration = self.acceleration_mm_s2 / 1000.0
        if not self._call(control.moveL, target, speed_mm_s / 1000.0, acceleration, True):
            self._ready()  # names a stop or a lost script if that is why
            raise DriverError("the controller refused moveL (no reason given)")
        scaling = max(0.05, float(self._call(receive.getSpeedScalingCombined)))
        length = float(np.linalg.norm(delta))
        timeout = (length / speed_mm_s + speed_mm_s / self.acceleration_mm_s2) / scaling + 2.0
        started = time.monotonic()
        stale_since: float | None = None
        force = math.nan
        while True:
            if self._halted.is_set():
                self._wait_still(started + timeout)
                return force
            self._watch()
            tcp = self._tcp_m()
            if force_n is not None:
                force = float(np.linalg.norm(self._call(receive.getActualTCPForce)[:3]))
                if force > force_n:
                    self._call(control.stopL, acceleration)
                    self._wait_still(started + timeout)
                    return force
            running = self._call(control.getAsyncOperationProgressEx).isAsyncOperationRunning()
            still = self._speed_mm_s() < _AT_REST_MM_S
            off_mm = float(np.linalg.norm(tcp - np.asarray(target[:3]))) * 1000.0
            now = time.monotonic()
            if not running and still:
                if off_mm <= self.arrival_mm:
                    return force
                stale_since = stale_since if stale_since is not None else now
                if now - stale_since > _STALE_S:
                    raise DriverError(
                        f"the arm stopped {off_mm:.2f} mm from the target without a "
                        "protective stop (was it paused or stopped on the pendant?)"
                    )
            else:
                stale_since = None
            if now - started > timeout:
                self._call(control.stopL, acceleration)
                raise DriverError(
                    f"the move did not end within {timeout:.1f} s ({off_mm:.2f} mm to go): "
                    "stopped it"
                )
            time.sleep(self.poll_s)

    def _target(self, delta: FloatArray) -> list[float]:
        """The pose (base frame, m, rotation vector) `delta` mm from the tool's, in the
        orientation it had at connection."""
        return [*(self._tcp_m() + delta / 1000.0), *self._orientation]

    def _limits_problem(self, target: list[float]) -> str | None:
        """Why the controller would refuse the pose `target` (`isPoseWithinSafetyLimits`)."""
        if self._call(self._control.isPoseWithinSafetyLimits, target):
            return None
        return (
            f"the controller refuses the target {np.round(self._task(target), 2).tolist()} "
            "mm: outside its safety limits (safety planes, reach)"
        )

    def _wait_still(self, until: float) -> None:
        while self._speed_mm_s() >= _AT_REST_MM_S and time.monotonic() < until:
            self._watch()
            time.sleep(self.poll_s)

    # --- state ------------------------------------------------------------------------

    def _call(self, method: Callable[..., Any], *args: Any) -> Any:
        """`method(*args)` under the lock; ur_rtde's RuntimeError becomes a `DriverError`."""
        try:
            with self._lock:
                return method(*args)
        except RuntimeError as error:
            name = getattr(method, "__name__", "an RTDE call")
            raise DriverError(f"{name} on {self.host!r} failed: {error}") from None

    def _tcp_m(self) -> FloatArray:
        return np.asarray(self._call(self._receive.getActualTCPPose)[:3], dtype=float)

    def _task(self, pose: list[float]) -> FloatArray:
        return np.asarray(pose[:3]) * 1000.0 - self.origin_mm

    def _speed_mm_s(self) -> float:
        return float(np.linalg.norm(self._call(self._receive.getActualTCPSpeed)[:3])) * 1000.0

    def _connected(self) -> bool:
        return bool(self._call(self._control.isConnected)) and bool(
            self._call(self._receive.isConnected)
        )

    def _connect(self) -> None:
        """Re-make a lost link, `reconnect_attempts` times at most."""
        if self._connected():
            return
        problem = "no attempt"
        for attempt in range(1, self.reconnect_attempts + 1):
            log.warning("lost the link to %s: reconnecting (%d)", self.host, attempt)
            try:
                for interface in (self._receive, self._control):
                    if not self._call(interface.isConnected):
                        self._call(interface.reconnect)
            except DriverError as error:
                problem = str(error)
            if self._connected():
                log.info("reconnected to %s", self.host)
                return
            time.sleep(self.reconnect_wait_s)
        raise DriverError(
            f"lost the connection to the UR controller at {self.host!r}; "
            f"{self.reconnect_attempts} reconnect attempts failed ({problem})"
        )

    def _safety_problem(self) -> str | None:
        bits = int(self._call(self._receive.getSafetyStatusBits))
        set_ = [name for bit, name in SAFETY_STOPS.items() if bits >> bit & 1]
        if set_:
            return (
                f"the controller is in {' and '.join(set_)} (safety status bits {bits:#x}): "
                "remove the cause, clear it on the teach pendant, then send the next command"
            )
        mode = int(self._call(self._receive.getRobotMode))
        if mode != _ROBOT_RUNNING:
            return (
                f"the arm is not running (robot mode {mode}: {_ROBOT_MODES.get(mode, '?')}): "
                "power it on and release the brakes"
            )
        return None

    def _ready(self) -> None:
        """Connected, no safety stop, the control script running; else `DriverError`."""
        self._connect()
        problem = self._safety_problem()
        if problem is not None:
            raise DriverError(problem)
        if not self._call(self._control.isProgramRunning):
            log.warning("the control script is not running on %s: uploading it", self.host)
            if not (
                self._call(self._control.reuploadScript)
                and self._call(self._control.isProgramRunning)
            ):
                raise DriverError(
                    "the ur_rtde control script does not run on the controller: "
                    "check that the arm is in remote control mode"
                )
        running = self._call(self._control.getAsyncOperationProgressEx).isAsyncOperationRunning()
        if running or self._speed_mm_s() >= _AT_REST_MM_S:  # a move sent before a lost link
            log.warning("the arm on %s is still moving: stopping it first", self.host)
            self._call(self._control.stopL, self.acceleration_mm_s2 / 1000.0)
            self._wait_still(time.monotonic() + 5.0)

    def _watch(self) -> None:
        """During a move: the link is up and no safety stop is set; else `DriverError`."""
        if not self._connected():
            raise DriverError(
                f"lost the connection to {self.host!r} during the move: the controller may "
                "finish it; the next command reconnects"
            )
        problem = self._safety_problem()
        if problem is not None:
            at = np.round(self.position_mm(), 2).tolist()
            raise DriverError(f"stopped during the move at {at} mm: {problem}")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The UR driver's options."""
    group = parser.add_argument_group("--driver ur (not yet run on a real controller)")
    group.add_argument(
        "--ur-host", metavar="HOST", help="the controller's address (required with --driver ur)"
    )
    group.add_argument(
        "--ur-speed-mm-s", type=float, metavar="MM_S", default=100.0, help="moveL speed (100)"
    )
    group.add_argument(
        "--ur-acceleration-mm-s2",
        type=float,
        metavar="MM_S2",
        default=500.0,
        help="moveL acceleration (500)",
    )
    group.add_argument(
        "--ur-guarded-speed-mm-s",
        type=float,
        metavar="MM_S",
        default=10.0,
        help="guarded move speed (10)",
    )
    group.add_argument(
        "--ur-origin-mm",
        type=parse_triple,
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,Z",
        help="the task frame's origin in the base frame, mm (default 0,0,0)",
    )
    group.add_argument(
        "--ur-repeatability-mm",
        type=float,
        metavar="MM",
        default=0.1,
        help="the arm's stated repeatability (UR5e 0.03, UR10e 0.05, CB3 0.1; default 0.1)",
    )


def from_args(args: argparse.Namespace) -> URDriver:
    """The UR driver the options describe.

    Raises:
        ConfigError: no --ur-host, or a bad speed.
        DriverError: the controller cannot be reached.
    """
    if not args.ur_host:
        raise ConfigError("--ur-host", args.ur_host, "the UR controller's address")
    return URDriver(
        args.ur_host,
        speed_mm_s=args.ur_speed_mm_s,
        acceleration_mm_s2=args.ur_acceleration_mm_s2,
        guarded_speed_mm_s=args.ur_guarded_speed_mm_s,
        origin_mm=args.ur_origin_mm,
        repeatability_mm=args.ur_repeatability_mm,
    )
