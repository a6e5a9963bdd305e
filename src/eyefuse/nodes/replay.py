"""`eyefuse replay FILE`: re-run the servo offline from a recording (`nodes.record`).

Exact replay. `ReplayWorld` feeds the servo loop the recorded `Frame`s in order (what the
live servo's `NetworkWorld` fed it, `nodes.world.observation`) and, after each command,
the position of the recorded robot state answering it; the procedure of the recording's
configuration runs on it as it ran live (`nodes.servo.run_task`). Every command the
replayed servo issues is compared with the recorded one: its sequence number, kind,
displacement (each float64 to the last bit) and force. The first difference stops the
replay and is reported precisely (exit status 1); so is a replay that asks for more or
fewer frames or commands than were recorded. Deadlines and signatures depend on the
clock and are not compared.

Open-loop comparison (`--method X`). Another estimator runs on the same recorded frames,
in the same order; its commands are not executed anywhere: the robot is taken to have done
exactly what it was told (its position is the sum of the commands). The report says how
its commands differ from the recorded ones. What that means: how the estimator responds
to the same measurements — the test moves are the same, so the first correction moves
compare like with like. What it does not mean: how the estimator would have done on the
rig. From its first command that differs from the recorded one, the frames show poses the
recorded servo commanded, not the ones it commanded, so its later commands answer images
of a robot that did not do what it asked; no residual or convergence claim follows.
"""

from __future__ import annotations

import argparse
import math
import struct
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import msgspec
import numpy as np
from numpy.typing import NDArray

from ..core.status import Status
from ..errors import EyefuseError
from ..scene.procedure import GuardedMove
from ..servo.test_moves import DEFAULT_REPEATABILITY_MM
from ..world import Observation
from .record import Recording, RecordingError, read_recording
from .schema import Command, Frame, RobotState
from .world import alarm_reason, answer_reason, no_answer_reason, observation

if TYPE_CHECKING:
    from ..scene.config import DemoConfig

__all__ = [
    "FramesExhausted",
    "RecordedRun",
    "ReplayMismatch",
    "ReplayWorld",
    "add_arguments",
    "replay",
    "run",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

Kind = Literal["move", "guarded", "check"]


class ReplayMismatch(EyefuseError):
    """The replayed servo did not do what the recorded one did; the message says where."""


class FramesExhausted(EyefuseError):
    """The replayed servo asked for a frame beyond the last one recorded."""


@dataclass(frozen=True)
class Issued:
    """One command as a servo issued it: the fields a replay compares."""

    seq: int
    kind: str
    delta_mm: tuple[float, float, float]
    force_n: float

    @classmethod
    def of(cls, command: Command) -> Issued:
        return cls(command.seq, command.kind, command.delta_mm, command.force_n)

    def describe(self) -> str:
        return f"{self.kind} {list(self.delta_mm)} mm" + (
            f" until {self.force_n:g} N" if self.kind == "guarded" else ""
        )


def _bits(x: float) -> str:
    return struct.pack(">d", x).hex()


def first_difference(replayed: Issued, recorded: Issued) -> str | None:
    """None where the two are equal bit for bit, else which field differs and how."""
    if replayed.seq != recorded.seq:
        return f"seq {replayed.seq} != recorded {recorded.seq}"
    if replayed.kind != recorded.kind:
        return f"kind '{replayed.kind}' != recorded '{recorded.kind}'"
    for axis, a, b in zip("xyz", replayed.delta_mm, recorded.delta_mm, strict=True):
        if _bits(a) != _bits(b):
            return (
                f"delta_mm along {axis}: {a!r} (0x{_bits(a)}) != recorded {b!r} (0x{_bits(b)}), "
                f"off by {a - b:.3g} mm"
            )
    if _bits(replayed.force_n) != _bits(recorded.force_n):
        return f"force_n {replayed.force_n!r} != recorded {recorded.force_n!r}"
    return None


@dataclass(frozen=True)
class RecordedRun:
    """The servo's side of a recording.

    Attributes:
        config: the scene configuration the servo ran (its procedure included).
        task: "peg-in-hole" or "servo".
        method: the procedure's name or estimator.
        servo_id: the recorded servo's id.
        settings: the recorded servo's deadlines (for its reasons' wording).
        frames: the `Frame`s it published, in order.
        commands: its commands, in order of seq.
        answers: command seq -> the robot state answering it.
        alarms: "halted" / "fault" states the robot published unasked.
        result: how the recorded run ended (status, iterations, ...), if recorded.
        commands_before: commands the servo's survey sent before the procedure (not in
            `commands`; the procedure's are numbered after them).
    """

    config: DemoConfig
    task: str
    method: str
    servo_id: str
    settings: dict[str, float]
    frames: tuple[Frame, ...]
    commands: tuple[Command, ...]
    answers: dict[int, RobotState]
    alarms: tuple[RobotState, ...]
    result: dict[str, str] = field(default_factory=dict)
    commands_before: int = 0

    @classmethod
    def of(cls, recording: Recording) -> RecordedRun:
        """The run a servo node recorded (`eyefuse node servo --record`).

        Raises:
            RecordingError: the metadata lacks the configuration, or no frame was recorded.
        """
        from ..scene.config import DemoConfig
        from .servo import RESULT, SURVEYED

        try:
            config = msgspec.convert(recording.setting("config"), DemoConfig)
        except (msgspec.ValidationError, EyefuseError) as error:
            raise RecordingError(f"{recording.path}: its configuration: {error}") from None
        servo_id = recording.setting("servo_id")
        frames = sorted(
            (m for m in recording.decoded("servo/frame") if isinstance(m, Frame)),
            key=lambda f: f.seq,
        )
        if not frames:
            raise RecordingError(f"{recording.path}: no servo/frame message was recorded")
        surveyed = [m for m in recording.notes if m[0] == SURVEYED]
        before = int(surveyed[-1][1].get("commands", 0)) if surveyed else 0
        commands = sorted(
            (
                m
                for m in recording.decoded("robot/command")
                if isinstance(m, Command) and m.servo == servo_id and m.seq > before
            ),
            key=lambda c: c.seq,
        )
        answers: dict[int, RobotState] = {}
        alarms = []
        seen: set[int] = set()
        for m in recording.decoded("robot/state"):
            if not isinstance(m, RobotState) or m.seq in seen:
                continue
            seen.add(m.seq)
            if m.servo in ("", servo_id) and 0 < m.command_seq and m.command_seq not in answers:
                answers[m.command_seq] = m
            elif m.status in ("halted", "fault"):
                alarms.append(m)
        result = {}
        notes = [m for m in recording.notes if m[0] == RESULT]
        if notes:
            result = notes[-1][1]
        return cls(
            config=config,
            task=recording.setting("task"),
            method=recording.setting("method"),
            servo_id=servo_id,
            settings=recording.setting("settings"),
            frames=tuple(frames),
            commands=tuple(commands),
            answers=answers,
            alarms=tuple(alarms),
            result=result,
            commands_before=before,
        )


class ReplayWorld:
    """A recorded run as a `World` (B = 1): the recorded frames, the robot's recorded answers.

    Args:
        run: the recording's servo side.
        open_loop: False: compare every command with the recorded one (a difference raises
            `ReplayMismatch`) and take the robot's position from its recorded answers;
            True: compare nothing here, and take the robot to have done what it was told.

    Attributes:
        issued: every command the replayed servo issued, in order.
        frames_used: frames handed to the loop.
        stop_reason: as `NetworkWorld.stop_reason`, reproduced from the recording.
    """

    def __init__(self, run: RecordedRun, open_loop: bool = False) -> None:
        self.run, self.open_loop = run, open_loop
        self.issued: list[Issued] = []
        self.frames_used = 0
        self.stop_reason = ""
        first = run.frames[0]
        self._position = np.asarray(first.position_mm, dtype=float)
        self._cameras = len(first.cameras)
        stated = first.repeatability_mm
        self.repeatability_mm = float(stated) if math.isfinite(stated) else DEFAULT_REPEATABILITY_MM
        self._commands = {c.seq: c for c in run.commands}

    @property
    def n_runs(self) -> int:
        return 1

    @property
    def n_cameras(self) -> int:
        return self._cameras

    def observe(self) -> Observation:
        """The next recorded frame.

        Raises:
            FramesExhausted: the recording has no more.
        """
        if self.frames_used >= len(self.run.frames):
            raise FramesExhausted(
                f"the replayed servo asked for frame {self.frames_used + 1}; the recording "
                f"has {len(self.run.frames)}"
            )
        frame = self.run.frames[self.frames_used]
        self.frames_used += 1
        return observation(frame)

    def position_mm(self) -> FloatArray:
        return np.array([self._position if not self.stop_reason else [math.nan] * 3])

    def move(self, delta_mm: FloatArray, active: BoolArray) -> None:
        if bool(np.asarray(active).reshape(-1)[0]):
            self._command(np.asarray(delta_mm, dtype=float).reshape(3), "move", 0.0)

    def can_move(self, delta_mm: FloatArray, active: BoolArray) -> BoolArray:
        """The recorded robot's answer to the replayed check (open loop: it can)."""
        if not bool(np.asarray(active).reshape(-1)[0]):
            return np.ones(1, dtype=bool)
        answer = self._command(np.asarray(delta_mm, dtype=float).reshape(3), "check", 0.0)
        return np.array([answer is not None and answer.feasible])

    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> GuardedMove | None:
        delta = np.asarray(delta_mm, dtype=float).reshape(3)
        answer = self._command(delta, "guarded", float(force_n))
        if answer is None:
            return None
        if self.open_loop:
            return GuardedMove(answer.position_mm, math.nan)
        return GuardedMove(answer.position_mm, float(answer.force_n))

    def _command(self, delta: FloatArray, kind: Kind, force_n: float) -> RobotState | None:
        """Issue one command the way `NetworkWorld` does; compare; the robot's answer."""
        if self.stop_reason:
            return None
        seq = len(self.issued) + 1 + self.run.commands_before
        issued = Issued(seq, kind, (float(delta[0]), float(delta[1]), float(delta[2])), force_n)
        if self.open_loop:
            self.issued.append(issued)
            if kind != "check":
                self._position = self._position + delta
            p = self._position
            return RobotState(
                seq=seq,
                stamp_ns=0,
                settled_ns=0,
                position_mm=(float(p[0]), float(p[1]), float(p[2])),
                command_seq=seq,
            )
        recorded = self._commands.get(seq)
        if recorded is None:
            alarm = self._alarm_after(seq - 1)
            if alarm is not None:  # the live servo stopped here without sending
                self.stop_reason = alarm_reason(alarm)
                return None
            raise ReplayMismatch(
                f"the replayed servo issued command {seq} ({issued.describe()}); the recorded "
                f"servo sent {len(self._commands)} commands"
            )
        self.issued.append(issued)
        difference = first_difference(issued, Issued.of(recorded))
        if difference is not None:
            raise ReplayMismatch(
                f"command {seq} differs from the recorded one: {difference} (replayed "
                f"{issued.describe()}, recorded {Issued.of(recorded).describe()}; frames "
                f"replayed so far: {self.frames_used})"
            )
        answer = self.run.answers.get(seq)
        timeout = self.run.settings[
            "guarded_timeout_s" if kind == "guarded" else "command_timeout_s"
        ]
        timed_out = no_answer_reason(seq, timeout)
        if answer is None or self.run.result.get("stop_reason") == timed_out:
            self.stop_reason = timed_out  # (an answer after the timeout came too late)
            return None
        reason = answer_reason(seq, answer)
        if reason:
            self.stop_reason = reason
            return None
        self._position = np.asarray(answer.position_mm, dtype=float)
        return answer

    def _alarm_after(self, seq: int) -> RobotState | None:
        """A "halted"/"fault" state the robot published unasked after its answer to `seq`."""
        after = self.run.answers[seq].seq if seq in self.run.answers else -1
        return next((a for a in self.run.alarms if a.seq > after), None)


@dataclass(frozen=True)
class ReplayReport:
    """The outcome of a replay.

    Attributes:
        mode: "exact" or "open-loop".
        file: the recording.
        method: the estimator replayed.
        recorded_commands: the recorded servo's commands.
        replayed_commands: the replayed servo's.
        equal: (exact) every command equal bit for bit, and as many frames and commands.
        mismatch: (exact) the first difference, "" where none.
        status: how the replayed approach ended ("" where it did not end: a mismatch).
        recorded: how the recorded run ended (as recorded).
        differences: (open-loop) per compared move (the recorded approach's moves, in
            order), |replayed - recorded| in mm.
        first_different: (open-loop) the first command seq whose displacement differs.
        note: what the comparison means.
    """

    mode: str
    file: str
    method: str
    recorded_commands: int
    replayed_commands: int
    equal: bool
    mismatch: str
    status: str
    recorded: dict[str, str]
    differences: list[float] = field(default_factory=list)
    first_different: int | None = None
    note: str = ""

    def text(self) -> str:
        """A short account."""
        head = (
            f"{self.file}: {self.recorded_commands} commands recorded "
            f"({self.recorded.get('status', 'status not recorded')}); "
        )
        if self.mode == "exact":
            if self.equal:
                return head + (
                    f"the replay issued the same {self.replayed_commands} commands bit for bit "
                    f"and ended {self.status}"
                )
            return head + f"the replay DIFFERS: {self.mismatch}"
        d = np.asarray(self.differences)
        where = (
            f"the first different command is {self.first_different}"
            if self.first_different is not None
            else "no command differs"
        )
        spread = (
            f"; |difference| max {d.max():.3g} mm, mean {d.mean():.3g} mm over {d.size} "
            "compared commands"
            if d.size
            else ""
        )
        return (
            head + f"{self.method} on the same frames, open loop, issued "
            f"{self.replayed_commands} ({self.status or 'ran out of frames'}): {where}{spread}. "
            + self.note
        )


_OPEN_LOOP_NOTE = (
    "Open loop: the frames are the recorded run's, whatever this estimator commanded; from "
    "its first different command on, it answers images of poses it did not ask for. This "
    "compares the estimators' responses to the same measurements, not how it would do on "
    "the rig."
)


def replay(path: str | Path, method: str | None = None) -> ReplayReport:
    """Replay the recording `path` exactly, or (with `method`) another procedure open loop.

    Args:
        path: an `eyefuse node servo --record` file.
        method: None: the recorded procedure, exactly; a name in `scene.procedure.PROCEDURES`:
            that procedure's estimator, gain and stopping rule, open loop.

    Raises:
        RecordingError: not a readable recording of a servo run.
        ConfigError: an unknown method.
    """
    run = RecordedRun.of(read_recording(path))
    return _exact(str(path), run) if method is None else _open_loop(str(path), run, method)


def _exact(path: str, run: RecordedRun) -> ReplayReport:
    from .servo import run_task

    world = ReplayWorld(run)
    recorded = run.result
    status, mismatch = "", ""
    try:
        done = run_task(world, run.config, run.task)
        status = Status(int(done.result.status[0])).name
        if world.frames_used != len(run.frames):
            mismatch = (
                f"the replayed servo took {world.frames_used} frames; the recorded one "
                f"{len(run.frames)}"
            )
        elif len(world.issued) != len(run.commands):
            mismatch = (
                f"the replayed servo issued {len(world.issued)} commands; the recorded one "
                f"{len(run.commands)}"
            )
        elif recorded.get("status", status) != status:
            mismatch = f"the replay ended {status}; the recorded run {recorded['status']}"
    except (ReplayMismatch, FramesExhausted) as error:
        mismatch = str(error)
    except EyefuseError as error:  # the servo refused to go on, as it may have live
        status = f"{type(error).__name__}: {error}"
        if recorded.get("status") != status:
            mismatch = f"the replay raised {status}; the recorded run ended {recorded}"
    return ReplayReport(
        "exact", path, run.method, len(run.commands), len(world.issued), not mismatch,
        mismatch, status, recorded,
    )  # fmt: skip


def _open_loop(path: str, run: RecordedRun, method: str) -> ReplayReport:
    from ..scene.procedure import with_method
    from .servo import run_task

    procedure = with_method(run.config.procedure, method)
    world = ReplayWorld(run, open_loop=True)
    status = ""
    try:  # the approach only: an insertion would be judged on a robot that did not move
        done = run_task(world, msgspec.structs.replace(run.config, procedure=procedure), "servo")
        status = Status(int(done.result.status[0])).name
    except FramesExhausted:
        pass
    differences, first = [], None
    moves = [c for c in run.commands if c.kind == "move"]  # the approach's, not the insertion
    issued_moves = [i for i in world.issued if i.kind == "move"]  # not the checks
    for issued, recorded in zip(issued_moves, moves, strict=False):
        differences.append(float(np.linalg.norm(np.subtract(issued.delta_mm, recorded.delta_mm))))
        if first is None and first_difference(issued, Issued.of(recorded)):
            first = issued.seq
    return ReplayReport(
        "open-loop", path, method, len(run.commands), len(world.issued), False, "", status,
        run.result, differences, first, _OPEN_LOOP_NOTE,
    )  # fmt: skip


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`eyefuse replay`'s options."""
    from ..scene.procedure import PROCEDURES

    parser.add_argument("file", type=Path, metavar="FILE", help="a recording (.mcap)")
    parser.add_argument(
        "--method",
        choices=list(PROCEDURES),
        help="run this procedure's estimator on the same frames, open loop, and compare",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="write replay.json here (default: print only)"
    )


def run(args: argparse.Namespace) -> int:
    """`eyefuse replay`: 0 equal (or an open-loop comparison made), 1 a mismatch."""
    from ..experiments.common import check_out, write_json

    if args.out is not None:
        check_out(args.out)
    report = replay(args.file, args.method)
    print(report.text())
    if args.out is not None:
        print(f"wrote {write_json(args.out, 'replay', asdict(report))}")
    return 0 if report.equal or report.mode == "open-loop" else 1
