"""NetworkWorld: the servo loop's `World` over a rig of camera and robot nodes (B = 1).

`observe()` publishes a `Trigger` and gathers, per camera, the first `Points` captured after
the robot reported the last move settled (`capture_ns >= settled_ns`): for a triggered
camera the one answering this trigger, for a free-running camera (`trigger` -1) the first
captured after the arm settled and after the frame it gave last. A camera with none
within the frame deadline is invalid for this frame (the servo's health monitor does the
rest). Late (answering an older trigger), stale (captured before the arm settled),
duplicate and out-of-order messages are dropped and counted per camera (`stats`).

`move()` sends one signed `Command` and waits for the `RobotState` answering it; never two
are in flight. A robot that does not answer in time, refuses the command, or reports
"halted" or "fault" stops the servo: the world sends a signed `Halt`, sends no command
again, `stop_reason` says why, and `position_mm()` is NaN from then on, which the
servo's motion check (`servo.test_moves`) turns into a stopped run with that reason.
A "halted" or "fault" state the robot publishes unasked (its watchdog, an operator's halt)
stops the servo at its next move, before that move is sent. Heartbeats go out from a
thread every `NetworkSettings.heartbeat_s`; `close()` stops them and sends a `Halt`.

Every `observe()` publishes a `Frame`: exactly what the loop was fed (`observation`
rebuilds the `Observation` from it, which is how `nodes.replay` re-runs a recording).

Zenoh calls the handlers on its own threads: they only classify the message under one
lock and notify a condition; the servo's thread does the waiting.
"""

from __future__ import annotations

import logging
import math
import threading
import time
import uuid
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError, EyefuseError
from ..scene.procedure import GuardedMove
from ..servo.test_moves import DEFAULT_REPEATABILITY_MM
from ..world import Observation
from .schema import (
    Command,
    Frame,
    Halt,
    Heartbeat,
    Message,
    Points,
    RobotState,
    S,
    Trigger,
    sign,
    verify,
)
from .transport import Bus

__all__ = [
    "LATENCY_SAMPLES",
    "CameraStats",
    "Latency",
    "NetworkSettings",
    "NetworkStats",
    "NetworkWorld",
    "RigError",
    "RobotStats",
    "alarm_reason",
    "answer_reason",
    "new_servo_id",
    "no_answer_reason",
    "observation",
]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_-")
_NAN3 = (math.nan, math.nan, math.nan)


class RigError(EyefuseError):
    """The rig is incomplete: a node did not appear in time, or the robot reports a fault."""


@dataclass(frozen=True)
class NetworkSettings:
    """How long the servo waits for the rig.

    Attributes:
        frame_deadline_s: a camera whose frame has not arrived this long after the trigger
            is invalid for that frame, s.
        command_timeout_s: a move's answer must arrive within this, s.
        guarded_timeout_s: the same for a guarded move (the insertion), s.
        command_deadline_s: the robot refuses to start a command it gets later than this
            after it was sent (`Command.deadline_ns`; a captured command cannot be replayed
            for longer; the clocks of the servo's and the robot's machines must agree to
            well within it), s.
        heartbeat_s: the interval of the heartbeats, s; well below the robot's watchdog
            (200 ms by default).
        silent_after: a camera that has sent nothing at all (not even a late or stale
            frame) for this many frames in a row is *silent*: the servo stops waiting
            for it, so a dead camera costs the frame deadline this many times, not on
            every frame. It is waited for again as soon as anything of it arrives.
    """

    frame_deadline_s: float = 0.5
    command_timeout_s: float = 10.0
    guarded_timeout_s: float = 60.0
    command_deadline_s: float = 1.0
    heartbeat_s: float = 0.05
    silent_after: int = 3

    def __post_init__(self) -> None:
        for name, high in (
            ("frame_deadline_s", 60.0),
            ("command_timeout_s", 600.0),
            ("guarded_timeout_s", 600.0),
            ("command_deadline_s", 60.0),
            ("heartbeat_s", 1.0),
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and 0 < value <= high):
                raise ConfigError(name, value, f"seconds in (0, {high:g}]")
        if isinstance(self.silent_after, bool) or not (
            isinstance(self.silent_after, int) and self.silent_after >= 1
        ):
            raise ConfigError("silent_after", self.silent_after, "an integer >= 1 (frames)")


@dataclass
class CameraStats:
    """What one camera sent, and what became of it.

    Attributes:
        used: frames fed to the loop.
        missed: frames for which it delivered nothing in time (invalid there).
        late: answers to an older trigger.
        stale: frames captured before the arm had settled.
        duplicate: a sequence number received before.
        out_of_order: a sequence number below one received before.
        unused: eligible frames after the one used (free-running cameras send many).
        unexpected: answers to a trigger this servo never sent.
        restarts: a new instance of the camera node appeared (`Points.instance`; its
            sequence numbers start again).
        silent: frames for which the servo did not wait for it, because it had sent
            nothing for `NetworkSettings.silent_after` frames (counted in `missed` too).
    """

    used: int = 0
    missed: int = 0
    late: int = 0
    stale: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    unused: int = 0
    unexpected: int = 0
    restarts: int = 0
    silent: int = 0

    @property
    def dropped(self) -> int:
        """Messages refused as late, stale, duplicate, out of order or unexpected."""
        return self.late + self.stale + self.duplicate + self.out_of_order + self.unexpected


@dataclass
class RobotStats:
    """What the servo sent the robot and how it answered.

    Attributes:
        commands: commands sent (moves and guarded moves).
        answered: commands answered "ready" (executed).
        checks: "check" commands sent (would the robot make a test move: `can_move`).
        cannot: checks the robot answered that it would not make the move.
        refused: commands answered "refused".
        halted: commands answered "halted" or "fault", and such states published unasked.
        timeouts: commands without an answer in time.
        late_answers: answers that came after their command's timeout.
        heartbeats: heartbeats sent.
    """

    commands: int = 0
    answered: int = 0
    checks: int = 0
    cannot: int = 0
    refused: int = 0
    halted: int = 0
    timeouts: int = 0
    late_answers: int = 0
    heartbeats: int = 0


LATENCY_SAMPLES = 10_000
"""How many values each `Latency` series keeps (the first ones; a run has one per frame)."""


@dataclass
class Latency:
    """Where the time from a frame to the move answering it goes, measured at the servo.

    Each series holds durations in ns, one per frame (or per points used, or per command),
    the first `LATENCY_SAMPLES` of them. All are `time.perf_counter_ns` differences in the
    servo's process, except `capture_to_arrival`, which compares the camera's clock
    (`Points.capture_ns`) with the servo's (`time.time_ns`): meaningful on one machine, or
    as well as the machines' clocks agree.

    Attributes:
        trigger_to_frame: the trigger published → the frame complete (its last camera
            message arrived; at the frame deadline where a camera missed it).
        capture_to_arrival: per points used: captured in the camera node → arrived at the
            servo (projecting or tracking, encoding, the transport, decoding).
        frame_to_command: the frame complete → the command that answers it published:
            the servo's whole latency (every command answers the frame observed last).
        frame_to_observed: the frame complete → `observe()` returned (the servo's thread
            woken, the `Frame` built and published, the `Observation` made).
        observed_to_move: `observe()` returned → `move()` called: the servo loop's own
            compute (for a test move, next to none; the check before it, `check_to_answer`,
            not counted here, though `frame_to_command` includes it).
        move_to_command: `move()` called → the command published (signed, encoded, sent).
        command_to_answer: the command handed to the transport → the robot's answer
            arrived (the transport both ways and the robot's move; per command answered;
            it can arrive before the publishing call returns).
        check_to_answer: a "check" command handed to the transport → the robot's answer
            (what asking before a test move costs, `can_move`; per check answered).
        partial: frames completed by the frame deadline (a camera missed).
    """

    trigger_to_frame: list[int] = field(default_factory=list)
    capture_to_arrival: list[int] = field(default_factory=list)
    frame_to_command: list[int] = field(default_factory=list)
    frame_to_observed: list[int] = field(default_factory=list)
    observed_to_move: list[int] = field(default_factory=list)
    move_to_command: list[int] = field(default_factory=list)
    command_to_answer: list[int] = field(default_factory=list)
    check_to_answer: list[int] = field(default_factory=list)
    partial: int = 0

    SERIES: ClassVar[tuple[str, ...]] = (
        "trigger_to_frame",
        "capture_to_arrival",
        "frame_to_command",
        "frame_to_observed",
        "observed_to_move",
        "move_to_command",
        "command_to_answer",
        "check_to_answer",
    )

    @staticmethod
    def add(series: list[int], ns: int) -> None:
        """Keep `ns` in `series` unless it is full."""
        if len(series) < LATENCY_SAMPLES:
            series.append(ns)

    def as_dict(self) -> dict[str, Any]:
        """Per series: n, median, p90, p99, max and every sample, in µs."""
        out: dict[str, Any] = {"unit": "us", "partial_frames": self.partial}
        for name in self.SERIES:
            us = np.asarray(getattr(self, name), dtype=float) / 1000.0
            stats: dict[str, Any] = {"n": int(us.size)}
            if us.size:
                p50, p90, p99 = np.percentile(us, [50, 90, 99])
                stats |= {"median": p50, "p90": p90, "p99": p99, "max": float(us.max())}
            out[name] = stats | {"samples": np.round(us, 1).tolist()}
        return out


@dataclass
class NetworkStats:
    """Per camera and for the robot; `unknown` counts points from cameras not in the rig;
    `forged` the points and robot states that did not verify under the rig key (by
    camera name, or the robot's key expression), none of which was used; `latency` says
    where the time of a servo iteration went."""

    cameras: dict[str, CameraStats]
    robot: RobotStats = field(default_factory=RobotStats)
    unknown: Counter[str] = field(default_factory=Counter)
    forged: Counter[str] = field(default_factory=Counter)
    latency: Latency = field(default_factory=Latency)

    def as_dict(self) -> dict[str, Any]:
        """Plain numbers, for summary.json."""
        return {
            "cameras": {
                name: {**asdict(s), "dropped": s.dropped} for name, s in self.cameras.items()
            },
            "robot": asdict(self.robot),
            "unknown_cameras": dict(self.unknown),
            "forged": dict(self.forged),
            "latency": self.latency.as_dict(),
        }


def observation(frame: Frame) -> Observation:
    """The `Observation` (B = 1) a `Frame` records: what the servo loop was fed."""
    return Observation(
        np.array(frame.tool_px, dtype=float).reshape(1, -1, 2),
        np.array(frame.target_px, dtype=float).reshape(1, -1, 2),
        np.array(frame.tool_valid, dtype=bool).reshape(1, -1),
        np.array(frame.target_valid, dtype=bool).reshape(1, -1),
    )


def new_servo_id() -> str:
    """A fresh random servo id ("servo-" and 12 hex digits)."""
    return f"servo-{uuid.uuid4().hex[:12]}"


def no_answer_reason(seq: int, timeout_s: float) -> str:
    """Why the servo stopped: no answer to command `seq` within `timeout_s`."""
    return f"the robot did not answer command {seq} within {timeout_s * 1000:.0f} ms"


def answer_reason(seq: int, answer: RobotState) -> str:
    """Why the servo must stop after the robot's `answer` to command `seq` ("": it may not,
    the robot executed it and says where it is)."""
    if answer.status != "ready":
        return f"the robot answered command {seq} '{answer.status}': {answer.reason or 'no reason'}"
    if not all(math.isfinite(x) for x in answer.position_mm):
        return (
            f"the robot answered command {seq} with the position {list(answer.position_mm)} mm, "
            "which is not finite (an encoder fault?)"
        )
    return ""


def alarm_reason(alarm: RobotState) -> str:
    """Why the servo stopped: the robot said, unasked, that it halted or failed."""
    return f"the robot reported '{alarm.status}': {alarm.reason or 'no reason'}"


def _pixel(points: Points | None, name: str) -> tuple[tuple[float, float], bool]:
    """The point `name` of a camera's frame: (u, v) px (NaN where not seen), seen."""
    if points is not None:
        for p in points.points:
            if p.name == name:
                seen = bool(p.valid) and math.isfinite(p.u) and math.isfinite(p.v)
                return ((float(p.u), float(p.v)) if seen else (math.nan, math.nan)), seen
    return (math.nan, math.nan), False


@dataclass
class _Camera:
    """One camera's bookkeeping (guarded by the world's lock)."""

    name: str
    stats: CameraStats = field(default_factory=CameraStats)
    instance: int | None = None  # the camera node's Points.instance
    last_seq: int = -1  # highest Points.seq received of that instance
    candidate: Points | None = None  # the frame for the next observe
    arrived_ns: int = 0  # when the candidate arrived (the clock)
    arrived_perf_ns: int = 0  # the same, `time.perf_counter_ns` (for `Latency`)
    seen: bool = False  # sent anything at all (for `wait_ready`)
    quiet: int = 0  # frames in a row it sent nothing at all for (`silent_after`)
    heard: bool = False  # sent something since the last frame


class NetworkWorld:
    """The rig behind a `Bus` as a `World` with one run and the cameras `cameras`.

    Use as a context manager, or call `close()`: it stops the heartbeats and halts the
    robot. Call `wait_ready` before the servo starts.

    Args:
        bus: the servo's bus (the world subscribes to points and robot states on it; the
            bus stays the caller's to close).
        cameras: the camera names, in the servo's order (J of them, unique).
        key: the rig key that signs commands, heartbeats and halts.
        servo_id: this servo's id in its commands (default: a fresh random one).
        settings: deadlines and the heartbeat interval.
        clock: `time.time_ns`, the stamps' clock (the cameras' and robot's must agree).

    Attributes:
        stats: what each camera and the robot sent and what became of it.
        stop_reason: why the robot was stopped ("" while it works).
        frames: every `Frame` published, in order.
    """

    def __init__(
        self,
        bus: Bus,
        cameras: Sequence[str],
        key: bytes,
        servo_id: str | None = None,
        settings: NetworkSettings | None = None,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        names = list(cameras)
        if len(set(names)) != len(names) or not all(n and set(n) <= _NAME_CHARS for n in names):
            raise ConfigError(
                "cameras", names, "unique names of letters, digits, '_' or '-' (cam0,cam1)"
            )
        if len(key) != 32:
            raise ConfigError("key", "<hidden>", "the 32-byte rig key")
        self.bus, self.cameras, self._key = bus, tuple(names), key
        self.servo_id = servo_id or new_servo_id()
        self.settings = settings or NetworkSettings()
        self._clock = clock
        self._cams = {n: _Camera(n) for n in names}
        self.stats = NetworkStats({n: c.stats for n, c in self._cams.items()})
        self.stop_reason = ""
        self.cannot_reason = ""
        """Why the last check (`can_move`) said no: the robot's reason, or why the robot
        stopped ("" if it can)."""
        self.frames: list[Frame] = []
        self._cond = threading.Condition()
        self._state: RobotState | None = None  # the latest robot state (highest seq)
        self._start: RobotState | None = None  # the state the run started from
        self._position: tuple[float, float, float] = _NAN3  # the last answer's position
        self._settled_ns = 0
        self._alarm: RobotState | None = None  # "halted"/"fault" published unasked
        self._trigger_seq = 0
        self._probes_upto = 0  # triggers up to this seq were `wait_ready`'s probes
        self._open = 0  # the trigger being gathered (0: none)
        self._command_seq = 0
        self._pending = 0  # the command in flight (0: none)
        self._answered = 0  # the last command whose answer was taken
        self._answer: RobotState | None = None
        self._answer_perf_ns = 0  # when it arrived (`Latency`)
        self._halt_seq = 0
        self._closed = False
        # `Latency`: when the frame not yet answered by a command completed and was
        # returned, and when `move()` was called (perf_counter_ns; 0: none)
        self._frame_perf_ns = self._observed_perf_ns = self._move_perf_ns = 0
        bus.subscribe("camera/*/points", self._on_points)
        bus.subscribe("robot/state", self._on_state)
        self._stop_beat = threading.Event()
        self._beat_seq = 0
        self._beat = threading.Thread(target=self._heartbeats, name="heartbeat", daemon=True)
        self._beat.start()

    # --- context -----------------------------------------------------------------------

    def __enter__(self) -> NetworkWorld:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self, reason: str = "the servo finished") -> None:
        """Stop the heartbeats and send a signed `Halt` (once)."""
        if self._closed:
            return
        self._closed = True
        self._stop_beat.set()
        self._beat.join(timeout=5.0)
        self._halt(reason)

    # --- World protocol ----------------------------------------------------------------

    @property
    def n_runs(self) -> int:
        return 1

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    @property
    def repeatability_mm(self) -> float:
        """The robot's stated repeatability (its first state's), else the servo's default."""
        stated = math.nan if self._start is None else self._start.repeatability_mm
        return float(stated) if math.isfinite(stated) else DEFAULT_REPEATABILITY_MM

    @property
    def settled_ns(self) -> int:
        """When the robot reported the last move settled (`time.time_ns()`; frames captured
        since show the arm there)."""
        with self._cond:
            return self._settled_ns

    def position_mm(self) -> FloatArray:
        """(1, 3) the position the robot reported in its answer to the last command (before
        the first: the state the run started from), mm; NaN once the robot was stopped."""
        return np.array([_NAN3 if self.stop_reason else self._position], dtype=float)

    def observe(self, survey: bool = False) -> Observation:
        """Trigger the cameras and gather one frame from each within the frame deadline.

        Args:
            survey: a frame of the survey before the run (`nodes.survey`): the trigger says
                so (an unmarked camera answers with its tool alone), and the frame is
                neither published as a `Frame` nor kept in `frames` or the latencies
                (what a replay feeds the loop are the loop's frames only).
        """
        latency = self.stats.latency
        with self._cond:
            self._trigger_seq += 1
            trigger = self._open = self._trigger_seq
            state_seq = -1 if self._state is None else self._state.seq
            position = self._position
        triggered_perf = time.perf_counter_ns()
        self.bus.publish(
            "servo/trigger",
            sign(
                Trigger(seq=trigger, state_seq=state_seq, stamp_ns=self._clock(), survey=survey),
                self._key,
            ),
        )
        deadline = time.monotonic() + self.settings.frame_deadline_s
        silent_after = self.settings.silent_after
        with self._cond:
            self._cond.wait_for(  # for every camera that is not silent (or has come back)
                lambda: all(
                    c.candidate is not None or (c.quiet >= silent_after and not c.heard)
                    for c in self._cams.values()
                ),
                timeout=max(0.0, deadline - time.monotonic()),
            )
            self._open = 0
            taken: list[Points | None] = []
            complete_ns = complete_perf = 0
            for cam in self._cams.values():
                taken.append(cam.candidate)
                cam.quiet = 0 if cam.heard else cam.quiet + 1
                if cam.candidate is None and cam.quiet > silent_after:
                    cam.stats.silent += 1
                cam.heard = False
                if cam.candidate is None:
                    cam.stats.missed += 1
                else:
                    cam.stats.used += 1
                    complete_ns = max(complete_ns, cam.arrived_ns)
                    complete_perf = max(complete_perf, cam.arrived_perf_ns)
                    if not survey:
                        latency.add(
                            latency.capture_to_arrival, cam.arrived_ns - cam.candidate.capture_ns
                        )
                    cam.candidate = None
        if survey:
            self._frame_perf_ns = 0  # no latency for the survey's moves either
            return observation(
                self._frame(taken, state_seq, position, complete_ns, len(self.frames))
            )
        if None in taken or not complete_perf:  # completed by the deadline
            latency.partial += 1
            complete_perf = time.perf_counter_ns()
        latency.add(latency.trigger_to_frame, complete_perf - triggered_perf)
        frame = self._frame(taken, state_seq, position, complete_ns, len(self.frames))
        self.frames.append(frame)
        self.bus.publish("servo/frame", frame)
        seen = observation(frame)
        self._frame_perf_ns, self._observed_perf_ns = complete_perf, time.perf_counter_ns()
        latency.add(latency.frame_to_observed, self._observed_perf_ns - complete_perf)
        return seen

    def _frame(
        self,
        taken: list[Points | None],
        state_seq: int,
        position: tuple[float, float, float],
        complete_ns: int,
        seq: int,
    ) -> Frame:
        tool = [_pixel(p, "tool") for p in taken]
        target = [_pixel(p, "target") for p in taken]
        return Frame(
            seq=seq,
            state_seq=state_seq,
            cameras=self.cameras,
            used=tuple(-1 if p is None else p.seq for p in taken),
            tool_px=tuple(px for px, _ in tool),
            target_px=tuple(px for px, _ in target),
            tool_valid=tuple(ok for _, ok in tool),
            target_valid=tuple(ok for _, ok in target),
            position_mm=position,
            complete_ns=complete_ns or self._clock(),
            repeatability_mm=self.repeatability_mm,
        )

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        """Send the move `delta_mm` (1, 3) mm and wait for the robot's answer (run 0 active)."""
        self._move_perf_ns = time.perf_counter_ns()
        if not bool(np.asarray(active).reshape(-1)[0]):
            return
        delta = np.asarray(delta_mm, dtype=float).reshape(3)
        self._command(delta, "move", 0.0, self.settings.command_timeout_s)

    def can_move(self, delta_mm: FloatArray, active: BoolArray) -> BoolArray:
        """(1,) whether the robot says it would make the move `delta_mm` (1, 3) mm from where
        it is (a "check" command: its workspace box, the arm's reach, the controller's
        safety limits; nothing moves); True where not `active`. False once the robot is
        stopped (`stop_reason`), as after a check it does not answer in time. Why not:
        `cannot_reason`."""
        if not bool(np.asarray(active).reshape(-1)[0]):
            return np.ones(1, dtype=bool)
        delta = np.asarray(delta_mm, dtype=float).reshape(3)
        asked = time.perf_counter_ns()
        answer = self._command(delta, "check", 0.0, self.settings.command_timeout_s)
        self._observed_perf_ns += time.perf_counter_ns() - asked  # not the loop's compute
        if answer is None:
            self.cannot_reason = self.stop_reason
        elif answer.feasible:
            self.cannot_reason = ""
        else:
            self.cannot_reason = answer.reason or "the robot gave no reason"
            self.stats.robot.cannot += 1
            log.info(
                "the robot cannot move by %s mm: %s", delta.round(2).tolist(), self.cannot_reason
            )
        return np.array([answer is not None and answer.feasible])

    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> GuardedMove | None:
        """Move by `delta_mm` (3,) mm until the contact force exceeds `force_n` N; where the
        robot says the arm stopped (None: it did not make the move, `stop_reason` says why)."""
        self._move_perf_ns = time.perf_counter_ns()
        delta = np.asarray(delta_mm, dtype=float).reshape(3)
        answer = self._command(delta, "guarded", float(force_n), self.settings.guarded_timeout_s)
        if answer is None:
            return None
        return GuardedMove(answer.position_mm, float(answer.force_n))

    # --- readiness ---------------------------------------------------------------------

    def sign(self, message: S) -> S:
        """`message` signed with the rig key (what this servo publishes for others to act on)."""
        return sign(message, self._key)

    def probe(self) -> None:
        """Ask every camera who is there: a probe `Trigger`, answered without capturing
        (the operator's page waits this way for the start, `nodes.operator`)."""
        with self._cond:
            self._trigger_seq += 1
            self._probes_upto = self._trigger_seq
            probe, state_seq = self._trigger_seq, -1 if self._state is None else self._state.seq
        self.bus.publish(
            "servo/trigger",
            sign(
                Trigger(seq=probe, state_seq=state_seq, stamp_ns=self._clock(), probe=True),
                self._key,
            ),
        )

    def wait_ready(self, timeout_s: float) -> None:
        """Wait until the robot has paired with this servo (its state says so: it has this
        servo's heartbeats, and takes its commands) and every camera has sent points.

        Triggered cameras send only when asked: the wait sends a probe `Trigger` every
        0.2 s, which they answer without capturing (the answers are not counted as late).

        Raises:
            RigError: something missing after `timeout_s` (the message names it), or the
                robot reports a fault.
        """
        end = time.monotonic() + timeout_s
        while True:
            with self._cond:
                state = self._state
                missing = [c.name for c in self._cams.values() if not c.seen]
                paired = state is not None and (
                    state.paired == self.servo_id or state.status == "fault"
                )
                if paired and not missing:
                    break
            left = end - time.monotonic()
            if left <= 0:
                parts = []
                forged = sum(self.stats.forged.values())
                if state is None:
                    parts.append("no state from the robot node")
                elif not paired:
                    parts.append(
                        f"the robot has not paired with this servo {self.servo_id!r} (it "
                        f"says: paired with {state.paired!r}, {state.reason!r})"
                    )
                if missing:
                    parts.append("no points from camera " + ", ".join(missing))
                if forged:
                    parts.append(
                        f"{forged} robot states or points not signed with this servo's rig "
                        "key were ignored (from "
                        + ", ".join(sorted(self.stats.forged))
                        + "): do those nodes hold this rig's key?"
                    )
                raise RigError(
                    f"the rig '{self.bus.network.rig}' is incomplete after {timeout_s:g} s: "
                    + "; ".join(parts)
                    + " (are those nodes running, on this rig and these endpoints, with "
                    "these camera names?)"
                )
            self.probe()
            with self._cond:
                self._cond.wait(timeout=min(0.2, left))
        assert state is not None  # the loop ends only with a state
        if state.status == "fault":
            raise RigError(f"the robot reports a fault: {state.reason or 'no reason given'}")
        if not all(math.isfinite(x) for x in state.position_mm):
            raise RigError(
                f"the robot reports the position {list(state.position_mm)} mm, which is not "
                "finite (an encoder fault?): nothing may be moved relative to it"
            )
        with self._cond:
            self._start = state
            self._position = state.position_mm
            self._settled_ns = max(self._settled_ns, state.settled_ns)
        log.info(
            "rig ready: robot at %s mm (state %d), cameras %s",
            state.position_mm,
            state.seq,
            ", ".join(self.cameras),
        )

    # --- commands ----------------------------------------------------------------------

    def _command(
        self,
        delta: FloatArray,
        kind: Literal["move", "guarded", "check"],
        force_n: float,
        timeout_s: float,
    ) -> RobotState | None:
        """Send one command and wait for its answer; None (and the robot halted) if the
        robot was stopped before, or does not execute this one (a "check" it answers
        "ready" either way, `RobotState.feasible`)."""
        with self._cond:
            if self.stop_reason:
                return None
            alarm = self._alarm
            if alarm is None:
                self._command_seq += 1
                seq = self._pending = self._command_seq
                self._answer = None
        if alarm is not None:
            self._stop(alarm_reason(alarm))
            return None
        command = sign(
            Command(
                seq=seq,
                servo=self.servo_id,
                deadline_ns=self._clock() + int(self.settings.command_deadline_s * 1e9),
                delta_mm=(float(delta[0]), float(delta[1]), float(delta[2])),
                kind=kind,
                force_n=force_n,
            ),
            self._key,
        )
        if kind == "check":
            self.stats.robot.checks += 1
        else:
            self.stats.robot.commands += 1
        handed_perf = time.perf_counter_ns()
        self.bus.publish("robot/command", command)
        if kind != "check":  # the latencies are those of the moves answering frames
            self._sent(time.perf_counter_ns())
        with self._cond:
            self._cond.wait_for(lambda: self._answer is not None, timeout=timeout_s)
            answer, self._answer, self._pending = self._answer, None, 0
            if answer is not None:  # from now on a state for `seq` is no late answer
                self._answered = seq
        if answer is not None:
            latency = self.stats.latency
            series = latency.check_to_answer if kind == "check" else latency.command_to_answer
            latency.add(series, self._answer_perf_ns - handed_perf)
        if answer is None:
            self.stats.robot.timeouts += 1
            self._stop(no_answer_reason(seq, timeout_s))
            return None
        reason = answer_reason(seq, answer)
        if reason:
            if answer.status == "refused":
                self.stats.robot.refused += 1
            elif answer.status != "ready":
                self.stats.robot.halted += 1
            self._stop(reason)
            return None
        if kind != "check":
            self.stats.robot.answered += 1
        with self._cond:
            self._position = answer.position_mm
        return answer

    def _sent(self, sent_perf_ns: int) -> None:
        """`Latency`: a command went out at `sent_perf_ns`, answering the last frame."""
        if not self._frame_perf_ns:  # no frame since the last command (none so far)
            return
        latency = self.stats.latency
        latency.add(latency.frame_to_command, sent_perf_ns - self._frame_perf_ns)
        latency.add(latency.observed_to_move, self._move_perf_ns - self._observed_perf_ns)
        latency.add(latency.move_to_command, sent_perf_ns - self._move_perf_ns)
        self._frame_perf_ns = 0

    def _stop(self, reason: str) -> None:
        """Stop the robot for good: no command is sent again; say why."""
        log.error("stopping the robot: %s", reason)
        self.stop_reason = reason
        self._halt(reason)

    def _halt(self, reason: str) -> None:
        self._halt_seq += 1
        halt = Halt(servo=self.servo_id, seq=self._halt_seq, stamp_ns=self._clock(), reason=reason)
        self.bus.publish("robot/halt", sign(halt, self._key))

    def _heartbeats(self) -> None:
        while True:
            self._beat_seq += 1
            beat = Heartbeat(servo=self.servo_id, seq=self._beat_seq, stamp_ns=self._clock())
            try:
                self.bus.publish("robot/heartbeat", sign(beat, self._key))
                self.stats.robot.heartbeats += 1
            except Exception:  # the session closing under us: the next wait ends the loop
                log.debug("heartbeat not sent", exc_info=True)
            if self._stop_beat.wait(self.settings.heartbeat_s):
                return

    # --- handlers (Zenoh's threads: classify under the lock, never block) ----------------

    def _on_points(self, key: str, message: Message) -> None:
        parts = key.split("/")
        name = parts[1] if len(parts) == 3 else key
        cam = self._cams.get(name)
        if cam is None or not isinstance(message, Points) or message.camera != name:
            self.stats.unknown[name] += 1
            return
        if not verify(message, self._key):  # not from a camera of this rig: never used
            self.stats.forged[name] += 1
            return
        arrived, arrived_perf = self._clock(), time.perf_counter_ns()
        with self._cond:
            cam.seen = True
            if not cam.heard:
                cam.heard = True
                self._cond.notify_all()  # a silent camera is back: wait for it again
            if message.instance != cam.instance:  # (re)started: its numbers begin again
                cam.stats.restarts += cam.instance is not None
                cam.instance, cam.last_seq, cam.candidate = message.instance, -1, None
            if message.seq <= cam.last_seq:
                if message.seq == cam.last_seq:
                    cam.stats.duplicate += 1
                else:
                    cam.stats.out_of_order += 1
                return
            cam.last_seq = message.seq
            if message.trigger >= 0:
                if message.trigger <= self._probes_upto:
                    return  # a probe's answer: the camera is there
                if message.trigger > self._trigger_seq:
                    cam.stats.unexpected += 1
                    return
                if message.trigger != self._open:
                    cam.stats.late += 1
                    return
            if message.capture_ns < self._settled_ns:
                cam.stats.stale += 1
                return
            if cam.candidate is not None:
                cam.stats.unused += 1
                return
            cam.candidate, cam.arrived_ns, cam.arrived_perf_ns = message, arrived, arrived_perf
            self._cond.notify_all()

    def _on_state(self, key: str, message: Message) -> None:
        if not isinstance(message, RobotState):
            self.stats.unknown[key] += 1
            return
        if not verify(message, self._key):  # not from this rig's robot node: never used
            self.stats.forged[key] += 1
            return
        with self._cond:
            if self._state is not None and message.seq <= self._state.seq:
                return  # the periodic re-publication of a state already known
            self._state = message
            # a robot that leaves `servo` empty is trusted to answer only its paired servo
            ours = message.servo in ("", self.servo_id)
            answering = ours and self._pending and message.command_seq == self._pending
            if answering and self._answer is None:  # the first state for it is the answer
                self._answer, self._answer_perf_ns = message, time.perf_counter_ns()
                self._settled_ns = max(self._settled_ns, message.settled_ns)
                for cam in self._cams.values():  # frames captured during the move
                    if cam.candidate is not None and cam.candidate.capture_ns < self._settled_ns:
                        cam.candidate = None
                        cam.stats.stale += 1
            elif self._closed:
                pass  # the robot acknowledging this servo's own closing halt: no alarm
            elif message.status in ("halted", "fault") and self._command_seq > 0:
                self._alarm = message  # unasked: the next move stops before it is sent
                self.stats.robot.halted += 1
            elif ours and not answering and self._answered < message.command_seq:
                self.stats.robot.late_answers += 1  # after its command had timed out
            self._cond.notify_all()
