"""`eyefuse node robot`: execute the paired servo's signed moves on an arm, within limits.

The node moves an arm through a `Driver` (`nodes.drivers`: kinematic, scene, ur) and
publishes a `RobotState` on `robot/state` after every command it is sent (executed:
"ready"; not executed: "refused" with the reason; stopped: "halted"; the driver failed:
"fault"), once at start, and again every `--state-period-ms` (the same message, for
late joiners). What it executes, whatever the sender says:

- only a `Command` signed with the rig key, from the paired servo, before its deadline
  (and with a deadline at most `--max-deadline-ms` ahead), with a seq above the last
  this servo had executed;
- only a move no longer than `--max-step-mm`, whose target (the position the driver
  reports + the delta) lies in the workspace box, at a speed (the driver's, for this move)
  no higher than `--max-speed-mm-s`. It refuses, it never clips.

A "check" command (authorized the same way) moves nothing: its answer is a "ready" state
whose `feasible` says whether the move's target lies in the workspace box and the driver
can reach it (`Driver.reach_problem`: the scene's inverse kinematics, the UR controller's
`isPoseWithinSafetyLimits`), and `reason` why not. The servo asks before every test move
and makes it the other way where the robot cannot (`World.can_move`).

Pairing: the first servo whose signed heartbeat arrives is paired. The node halts the arm
on a signed `Halt` and when the paired servo's heartbeats stop for `--watchdog-ms`
(interrupting a move in progress); after a halt nothing executes until a servo pairs
anew, which it can once the old servo's heartbeats have stopped for a watchdog period.
"""

from __future__ import annotations

import argparse
import logging
import math
import queue
import signal
import threading
import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from ..errors import ConfigError
from .cli import add_network_arguments, load_key, network_from_args
from .drivers import Driver, MoveKind
from .drivers import add_arguments as add_driver_arguments
from .drivers import from_args as driver_from_args
from .drivers.base import parse_triple
from .schema import Command, Halt, Heartbeat, Message, RobotState, sign, verify
from .transport import Bus

__all__ = ["RobotLimits", "RobotNode", "add_arguments", "run"]

log = logging.getLogger(__name__)

Vector = tuple[float, float, float]
Status = Literal["ready", "refused", "halted", "fault"]

UNVERIFIED = "?"
"""`RobotState.servo` of the answer to a command whose signature does not verify: its
sender is unknown, and no servo takes that refusal for the answer to a command of its own
with the same seq (the sender may have claimed its id)."""


def _mm(values: Any) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in values) + ")"


@dataclass(frozen=True)
class RobotLimits:
    """What the robot node refuses to do, whatever the sender says.

    Attributes:
        max_step_mm: the longest move, mm.
        workspace_min_mm: (3,) corner of the box every target must lie in, task frame, mm
            (None: no box).
        workspace_max_mm: (3,) the opposite corner.
        max_speed_mm_s: the highest tool speed a move may reach at the driver's settings.
        max_deadline_s: a command whose deadline lies further ahead is refused (it could
            be replayed for that long).
    """

    max_step_mm: float = 250.0
    workspace_min_mm: Vector | None = None
    workspace_max_mm: Vector | None = None
    max_speed_mm_s: float = 500.0
    max_deadline_s: float = 10.0

    def __post_init__(self) -> None:
        for key in ("max_step_mm", "max_speed_mm_s", "max_deadline_s"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"robot.{key}", value, "a finite number > 0")
        lo, hi = self.workspace_min_mm, self.workspace_max_mm
        if (lo is None) != (hi is None):
            raise ConfigError("robot.workspace_min_mm/workspace_max_mm", (lo, hi), "both or none")
        if lo is not None and hi is not None:
            ok = len(lo) == len(hi) == 3 and np.all(np.isfinite([*lo, *hi]))
            if not ok or not np.all(np.less(lo, hi)):
                raise ConfigError(
                    "robot.workspace_min_mm", (lo, hi), "finite corners with min < max per axis"
                )

    def refusal(
        self, position: np.ndarray, delta: np.ndarray, kind: MoveKind, force_n: float, speed: float
    ) -> str | None:
        """Why the move `delta` from the reported `position` is refused (None: it is not)."""
        not_finite = self.not_finite(position, delta)
        if not_finite is not None:
            return not_finite
        length = float(np.linalg.norm(delta))
        if length > self.max_step_mm:
            return f"the step of {length:.2f} mm exceeds the limit {self.max_step_mm:g} mm"
        if kind == "guarded":
            if length == 0.0:
                return "a guarded move needs a direction: its delta is 0 mm long"
            if not (math.isfinite(force_n) and force_n > 0):
                return f"a guarded move needs a contact force > 0 N, not {force_n!r}"
        outside = self.outside_box(position, delta)
        if outside is not None:
            return outside
        if not speed <= self.max_speed_mm_s:
            return (
                f"the driver would move at {speed:.1f} mm/s, above the limit "
                f"{self.max_speed_mm_s:g} mm/s"
            )
        return None

    @staticmethod
    def not_finite(position: np.ndarray, delta: np.ndarray) -> str | None:
        """Why the move `delta` from the reported `position` cannot even be judged (None:
        both are finite)."""
        if not np.all(np.isfinite(delta)):
            return f"the move {_mm(delta)} mm is not finite"
        if not np.all(np.isfinite(position)):
            return f"the driver reports the position {_mm(position)} mm, which is not finite"
        return None

    def outside_box(self, position: np.ndarray, delta: np.ndarray) -> str | None:
        """Why the target `position` + `delta` is not in the workspace box (None: it is,
        or there is no box); both finite."""
        if self.workspace_min_mm is None or self.workspace_max_mm is None:
            return None
        target = position + delta
        lo, hi = np.asarray(self.workspace_min_mm), np.asarray(self.workspace_max_mm)
        for axis in range(3):
            if not lo[axis] <= target[axis] <= hi[axis]:
                return (
                    f"the target {_mm(target)} mm leaves the workspace box "
                    f"{_mm(lo)}..{_mm(hi)} mm: {'xyz'[axis]} = {target[axis]:.2f} is "
                    f"outside [{lo[axis]:g}, {hi[axis]:g}]"
                )
        return None


class RobotNode:
    """The robot node's logic on a bus: pairing, watchdog, limits, the worker thread.

    `run(stop)` serves until `stop` is set, then halts the arm, publishes a last
    "halted" state and closes the driver (the caller closes the bus).

    Args:
        driver: the arm (the node closes it).
        bus: an open bus on the rig.
        key: the rig key (32 bytes) commands, heartbeats and halts must be signed with.
        limits: what the node refuses.
        watchdog_s: halt when the paired servo's heartbeats stop for this long, s.
        state_period_s: re-publish the latest state this often, s.
    """

    def __init__(
        self,
        driver: Driver,
        bus: Bus,
        key: bytes,
        limits: RobotLimits | None = None,
        watchdog_s: float = 0.2,
        state_period_s: float = 0.5,
    ) -> None:
        for name, value in (("watchdog_s", watchdog_s), ("state_period_s", state_period_s)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"robot.{name}", value, "a duration in s > 0")
        self.driver, self.bus, self._key = driver, bus, key
        self.limits = limits or RobotLimits()
        self.watchdog_s, self.state_period_s = watchdog_s, state_period_s
        self._lock = threading.Lock()
        self._jobs: queue.Queue[tuple[str, Any] | None] = queue.Queue()
        self._paired: str | None = None
        self._previous: str | None = None  # the servo of the last pairing
        self._halted, self._halt_reason, self._halts = False, "", 0
        self._reported_halts = 0
        self._last_heartbeat = 0.0  # monotonic arrival of the paired servo's last heartbeat
        self._seen: dict[str, float] = {}  # monotonic arrival of each servo's last heartbeat
        self._stamps: dict[tuple[str, str], int] = {}  # (kind, sender) -> last stamp_ns
        self._executed: dict[str, int] = {}  # servo -> the last seq it had executed
        self._ignored: set[str] = set()
        self._answered = -1
        self._answered_servo = ""  # the servo whose command `_answered` is
        self._settled_ns = time.time_ns()
        self._seq = -1
        self._published_at = 0.0
        self.latest: RobotState | None = None
        """The last state published."""
        self._worker = threading.Thread(target=self._work, name="robot-worker", daemon=True)

    # --- serving --------------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        """Serve until `stop` is set; then halt, report and close the driver."""
        self.bus.subscribe("robot/command", self._on_command)
        self.bus.subscribe("robot/heartbeat", self._on_heartbeat)
        self.bus.subscribe("robot/halt", self._on_halt)
        self._publish("ready", "waiting for a servo to pair")  # listening: a servo may pair
        self._worker.start()
        try:
            self._spin(stop)
        finally:
            self._halt("the robot node is shutting down")
            self._jobs.put(None)
            self._worker.join(timeout=30.0)
            try:
                self.driver.close()
            except Exception:
                log.exception("closing the %s driver failed", self.driver.name)

    def _spin(self, stop: threading.Event) -> None:
        """The watchdog and the periodic state, until `stop`."""
        while not stop.is_set():
            now = time.monotonic()
            with self._lock:
                if self.latest is not None and now - self._published_at >= self.state_period_s:
                    self.bus.publish("robot/state", self.latest)  # under the lock: in order
                    self._published_at = now
                wait = self.state_period_s - (now - self._published_at)
                paired, last = self._paired, self._last_heartbeat
            if paired is not None:
                age = now - last
                if age > self.watchdog_s:
                    self._halt(
                        f"watchdog: no heartbeat from servo {paired!r} for {age * 1000:.0f} ms "
                        f"(limit {self.watchdog_s * 1000:.0f} ms)",
                        paired,
                    )
                    continue
                wait = min(wait, self.watchdog_s - age + 0.001)
            stop.wait(max(0.001, wait))

    # --- messages (Zenoh's threads) ----------------------------------------------------

    def _fresh(self, kind: str, sender: str, stamp_ns: int) -> bool:
        """A heartbeat or halt newer than the last of its sender (older: a replay)."""
        last = self._stamps.get((kind, sender))
        if last is not None and stamp_ns <= last:
            return False
        self._stamps[(kind, sender)] = stamp_ns
        return True

    def _on_heartbeat(self, key: str, message: Message) -> None:
        if not isinstance(message, Heartbeat) or not verify(message, self._key):
            self._ignore(message, "an unsigned or badly signed heartbeat")
            return
        now = time.monotonic()
        with self._lock:
            if not self._fresh("heartbeat", message.servo, message.stamp_ns):
                return  # a replay or a duplicate
            quiet = self._previous is None or (
                now - self._seen.get(self._previous, -math.inf) >= self.watchdog_s
            )
            self._seen[message.servo] = now
            if self._paired == message.servo:
                self._last_heartbeat = now
                return
            if self._paired is not None or not quiet:
                why = (
                    f"paired with {self._paired!r}"
                    if self._paired
                    else f"halted: a servo pairs once the heartbeats of {self._previous!r} "
                    f"have stopped for {self.watchdog_s * 1000:.0f} ms"
                )
                self._ignore(message, f"a heartbeat from servo {message.servo!r} ({why})")
                return
            self._paired = self._previous = message.servo
            self._last_heartbeat = now
            self._halted, self._halt_reason = False, ""
            self._ignored.clear()
            self.driver.resume()
        log.info("paired with servo %r", message.servo)
        self._jobs.put(("paired", message.servo))

    def _on_halt(self, key: str, message: Message) -> None:
        if not isinstance(message, Halt):
            self._jobs.put(("refuse", f"a {type(message).__name__} message on robot/halt"))
            return
        if not message.signature or not verify(message, self._key):
            self._jobs.put(("refuse", f"an unsigned or badly signed halt from {message.servo!r}"))
            return
        with self._lock:
            fresh = self._fresh("halt", message.servo, message.stamp_ns)
        if fresh:
            self._halt(f"halt from {message.servo!r}: {message.reason or 'no reason given'}")

    def _on_command(self, key: str, message: Message) -> None:
        self._jobs.put(("command", message))

    def _ignore(self, message: Message, what: str) -> None:
        name = getattr(message, "servo", type(message).__name__)
        if name not in self._ignored:  # once per sender and pairing: heartbeats come often
            self._ignored.add(name)
            log.warning("ignored %s", what)

    def _halt(self, reason: str, servo: str | None = None) -> None:
        """Halt now (any thread): stop the arm, unpair, report once the arm is at rest."""
        with self._lock:
            if servo is not None and self._paired != servo:
                return  # the watchdog of a pairing that has already ended
            already = self._halted and self._paired is None
            self._halted, self._halt_reason = True, reason
            self._paired = None
            self._halts += 1
        self.driver.halt()
        if not already:
            log.warning("halted: %s", reason)
        self._jobs.put(("halted", self._halts))

    # --- the worker ---------------------------------------------------------------------

    def _work(self) -> None:
        while (job := self._jobs.get()) is not None:
            kind, payload = job
            try:
                if kind == "command":
                    self._execute(payload)
                elif kind == "halted" and payload > self._reported_halts:
                    self._reported_halts = self._halts
                    self._publish("halted", self._halt_reason)
                elif kind == "paired":
                    self._publish("ready", f"paired with servo {payload!r}")
                elif kind == "refuse":
                    log.warning("refused %s", payload)
                    self._publish("refused", payload)
            except Exception:  # the worker must outlive every bug
                log.exception("the robot node's worker failed on a %s job", kind)

    def _authorize(self, command: Command, signed: bool) -> str | None:
        """Why `command` (`signed`: its signature verifies) may not be executed by whom it
        comes from and when (None: it may)."""
        if not command.signature:
            return f"an unsigned command from {command.servo!r}"
        if not signed:
            return f"a command from {command.servo!r} not signed with this rig's key"
        with self._lock:
            paired, halted, reason = self._paired, self._halted, self._halt_reason
            last = self._executed.get(command.servo, -1)
        if paired is None:
            why = f"halted: {reason}" if halted else "waiting for a signed heartbeat"
            return f"no servo is paired ({why})"
        if command.servo != paired:
            return f"a command from servo {command.servo!r}: the robot is paired with {paired!r}"
        now = time.time_ns()
        if now > command.deadline_ns:
            return f"past its deadline by {(now - command.deadline_ns) / 1e6:.1f} ms"
        ahead_s = (command.deadline_ns - now) / 1e9
        if ahead_s > self.limits.max_deadline_s:
            return f"a deadline {ahead_s:.1f} s ahead, beyond {self.limits.max_deadline_s:g} s"
        if command.seq <= last:
            return f"seq {command.seq} is not above {last}, the last executed from {paired!r}"
        return None

    def _execute(self, message: Message) -> None:
        if not isinstance(message, Command):
            reason = f"a {type(message).__name__} message on robot/command is not a command"
            log.warning("refused %s", reason)
            self._publish("refused", reason)
            return
        command, seq = message, message.seq
        delta = np.asarray(command.delta_mm, dtype=float)
        signed = bool(command.signature) and verify(command, self._key)
        sender = command.servo if signed else UNVERIFIED
        refusal = self._authorize(command, signed)
        kind = command.kind
        if refusal is None and kind == "check":
            self._check(command)
            return
        if refusal is None and kind != "check":  # (a move: the check returned; for mypy)
            try:
                position = np.asarray(self.driver.position_mm(), dtype=float)
                speed = self.driver.speed_mm_s(delta, kind)
            except Exception as error:
                reason = f"the driver cannot say where it is: {error}"
                self._publish("fault", reason, seq, servo=sender)
                return
            refusal = self.limits.refusal(position, delta, kind, command.force_n, speed)
        with self._lock:
            if refusal is None and (self._halted or self._paired != command.servo):
                refusal = f"halted before it started: {self._halt_reason}"
            if refusal is None:
                self._executed[command.servo] = seq
            halts = self._halts
        if refusal is not None:
            log.warning("refused command %d: %s", seq, refusal)
            self._publish("refused", refusal, seq, servo=sender)
            return
        force = math.nan
        try:
            if command.kind == "guarded":
                force = self.driver.guarded_move(delta, command.force_n)
            else:
                self.driver.move(delta)
        except Exception as error:
            self._settled_ns = time.time_ns()
            log.error("command %d failed: %s", seq, error)
            self._publish("fault", f"{type(error).__name__}: {error}", seq, servo=sender)
            return
        self._settled_ns = time.time_ns()
        with self._lock:
            halted_meanwhile = self._halts != halts
            reason = self._halt_reason
        if halted_meanwhile:
            self._reported_halts = self._halts
            self._publish("halted", f"during command {seq}: {reason}", seq, force, sender)
        else:
            self._publish("ready", "", seq, force, sender)

    def _check(self, command: Command) -> None:
        """Answer an authorized "check": would the move be made now (the workspace box from
        where the driver says the tool is, the driver's `reach_problem`)? Nothing moves.
        The step and speed limits are not asked: they apply to each command, and the
        servo makes a long move in pieces."""
        delta = np.asarray(command.delta_mm, dtype=float)
        try:
            position = np.asarray(self.driver.position_mm(), dtype=float)
            problem = (
                self.limits.not_finite(position, delta)
                or self.limits.outside_box(position, delta)
                or self.driver.reach_problem(delta)
            )
        except Exception as error:
            reason = f"the driver cannot say whether it can make the move: {error}"
            self._publish("fault", reason, command.seq, servo=command.servo)
            return
        with self._lock:
            self._executed[command.servo] = command.seq
        if problem is not None:
            log.info("check %d: cannot: %s", command.seq, problem)
        self._publish(
            "ready", problem or "", command.seq, servo=command.servo, feasible=problem is None
        )

    def _publish(
        self,
        status: Status,
        reason: str,
        command_seq: int | None = None,
        force: float = math.nan,
        servo: str = "",
        feasible: bool = True,
    ) -> None:
        """Publish the state now (from the worker; before it starts, from `run`); a state
        answering command `command_seq` of `servo` says so (the others, the last answered);
        `feasible` answers a "check"."""
        if command_seq is not None:
            self._answered, self._answered_servo = command_seq, servo
        try:
            p = self.driver.position_mm()
            position: Vector = (float(p[0]), float(p[1]), float(p[2]))
            joints = self.driver.joints()
        except Exception as error:
            position, joints = (math.nan, math.nan, math.nan), ()
            status, reason = "fault", f"{reason}; the driver cannot say where it is: {error}"
        with self._lock:
            self._seq += 1
            state = RobotState(
                seq=self._seq,
                stamp_ns=time.time_ns(),
                settled_ns=self._settled_ns,
                position_mm=position,
                command_seq=self._answered,
                servo=self._answered_servo,
                status=status,
                reason=reason,
                force_n=force,
                joints=joints,
                paired=self._paired or "",
                repeatability_mm=self.driver.repeatability_mm,
                feasible=feasible,
            )
            state = sign(state, self._key)
            self.latest = state
            self._published_at = time.monotonic()
            self.bus.publish("robot/state", state)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`eyefuse node robot`'s options."""
    add_driver_arguments(parser)
    limits = parser.add_argument_group("limits (enforced on the position the driver reports)")
    limits.add_argument(
        "--max-step-mm", type=float, metavar="MM", default=250.0, help="longest move (250)"
    )
    for corner in ("min", "max"):
        limits.add_argument(
            f"--workspace-{corner}-mm",
            type=parse_triple,
            metavar="X,Y,Z",
            help=f"{corner} corner of the box every target must lie in, task frame, mm "
            "(default: none; the scene's procedure box deepened for the insertion with "
            "--driver scene; required with --driver ur)",
        )
    limits.add_argument(
        "--max-speed-mm-s",
        type=float,
        metavar="MM_S",
        default=500.0,
        help="highest tool speed (500)",
    )
    limits.add_argument(
        "--max-deadline-ms",
        type=float,
        metavar="MS",
        default=10000.0,
        help="refuse commands whose deadline lies further ahead (10000)",
    )
    timing = parser.add_argument_group("timing")
    timing.add_argument(
        "--watchdog-ms",
        type=float,
        metavar="MS",
        default=200.0,
        help="halt when heartbeats stop (200)",
    )
    timing.add_argument(
        "--state-period-ms",
        type=float,
        metavar="MS",
        default=500.0,
        help="re-publish the state (500)",
    )
    add_network_arguments(parser)


def _limits(args: argparse.Namespace) -> RobotLimits:
    lo, hi = args.workspace_min_mm, args.workspace_max_mm
    if lo is None and hi is None and args.driver == "scene":
        from ..scene.config import load_demo_config
        from .drivers.scene import workspace_box

        lo, hi = workspace_box(load_demo_config(args.config))
        log.info("workspace box %s..%s mm (the scene's)", _mm(lo), _mm(hi))
    if lo is None and hi is None:
        if args.driver == "ur":
            raise ConfigError("--workspace-min-mm/--workspace-max-mm", None, "a box for a real arm")
        log.warning("no workspace box: only the step and speed limits hold")
    return RobotLimits(args.max_step_mm, lo, hi, args.max_speed_mm_s, args.max_deadline_ms / 1000.0)


def run(args: argparse.Namespace) -> int:
    """Serve until SIGINT or SIGTERM; halt the arm, close the driver and the bus."""
    key = load_key(args.key_file)
    network = network_from_args(args)
    limits = _limits(args)
    stop = threading.Event()
    previous = {
        sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)
    }
    serving = False
    try:
        driver = driver_from_args(args)
        try:
            with Bus(network) as bus:
                node = RobotNode(
                    driver,
                    bus,
                    key,
                    limits,
                    args.watchdog_ms / 1000.0,
                    args.state_period_ms / 1000.0,
                )
                log.info("serving on %s with the %s driver", network.prefix, driver.name)
                serving = True
                node.run(stop)  # closes the driver
                if bus.stats.refused:
                    log.warning("refused undecodable messages: %s", dict(bus.stats.refused))
        finally:
            if not serving:
                driver.close()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return 0
