"""The servo node: the fusing servo of a networked rig, and by default its hub.

It waits (at most --wait-s) for the robot's first state and every camera's first points,
then runs the scene configuration's peg-in-hole procedure (`scene.procedure`: the
approach to 50 mm above the hole, new test moves near it, the robot's own force-guarded
insertion) on a `NetworkWorld`, or the approach alone (--task servo), halts the robot
and writes summary.json to --out as `eyefuse demo` does; the residual there is measured
from the robot's reported position and the configured hole (no ground truth), and the
network's counts (frames used, missed, late, stale, duplicate, refused) and the camera
monitor's view of each camera (`health`: its decisions, its last state) are added.
--record FILE.mcap records every message of the rig (`eyefuse replay FILE` re-runs it).
The servo's status goes to `servo/status` for the operator's page (`eyefuse ui`; off with
--no-status); with --operator it waits for the page's start, takes the target the operator
clicked in each camera and holds while paused (`nodes.operator`); with --survey-mm as well,
the operator's "survey" makes the survey before the start (`nodes.survey`: the cameras
self-calibrated from it, for marking the target in one view).

--task check moves nothing: it waits for the rig as above, takes one frame and asks the
robot about each test move both ways and about the configured goal (`nodes.preflight`),
prints what every camera sees, which test moves the robot can make and whether it can
reach the goal, and writes preflight.json; run it first on a new rig.

Exit status: 0 the goal was reached (the approach converged, and for peg-in-hole the peg
went in; for check: the run could start); 1 the procedure ran but did not reach it
(summary.json says how it ended and, where the robot was stopped, why; for check: what
keeps it from starting); 2 a configuration or an incomplete rig (nothing moved); 130 or
143 on SIGINT or SIGTERM (the robot halted, the recording completed).
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import msgspec
import numpy as np

from ..core.status import Status
from ..errors import ConfigError, EyefuseError
from ..servo import ServoResult
from .cli import add_network_arguments, load_key, network_from_args
from .transport import Bus
from .world import NetworkSettings, NetworkWorld, new_servo_id

if TYPE_CHECKING:
    from ..scene.config import DemoConfig
    from ..scene.world import InsertionResult
    from .operator import LiveStatus

__all__ = ["RESULT", "TASKS", "add_arguments", "run", "run_task"]

log = logging.getLogger(__name__)

RESULT = "eyefuse.result"
"""The metadata record in which a recording keeps how the run ended."""

SURVEYED = "eyefuse.survey"
"""The metadata record in which a recording keeps how many commands the survey sent before
the procedure (`{"commands": N}`; the procedure's commands are numbered after them)."""

TASKS = ("peg-in-hole", "servo", "check")
"""peg-in-hole: approach then insertion; servo: the approach alone (to the configured goal);
check: ask the rig whether the run could start, moving nothing (`nodes.preflight`)."""


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived (the exit status is 128 + the signal)."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _milliseconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0 < value <= 600_000):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: milliseconds in (0, 600000]")
    return value


def _frames(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: an integer >= 1 (frames)")
    return value


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (0 < value <= 3600):
        raise argparse.ArgumentTypeError(f"{text!r} is not allowed: seconds in (0, 3600]")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The servo node's options (and the network's, as the hub)."""
    from ..scene.procedure import PROCEDURES

    parser.add_argument("--config", type=Path, help="scene TOML (examples/scene.toml)")
    parser.add_argument(
        "--cameras",
        help="the camera names in the servo's order, comma-separated "
        "(default cam0,cam1,... one per camera of the config)",
    )
    parser.add_argument(
        "--method",
        choices=list(PROCEDURES),
        help="the procedure's estimator, gain and stopping rule (default: the config's)",
    )
    parser.add_argument(
        "--task",
        choices=TASKS,
        default="peg-in-hole",
        help="default peg-in-hole; check: move nothing, ask every camera and the robot whether "
        "the run could start (each test move both ways, the goal), write preflight.json",
    )
    parser.add_argument("--record", type=Path, metavar="FILE.mcap", help="record the run")
    parser.add_argument("--out", type=Path, default=Path("out/servo"), help="summary.json here")
    parser.add_argument(
        "--frame-deadline-ms",
        type=_milliseconds,
        default=500.0,
        help="a camera's frame must arrive this long after the trigger (default 500)",
    )
    parser.add_argument(
        "--silent-after",
        type=_frames,
        default=3,
        metavar="FRAMES",
        help="stop waiting for a camera that has sent nothing for this many frames, until it "
        "sends again (default 3)",
    )
    parser.add_argument(
        "--command-timeout-ms",
        type=_milliseconds,
        default=10_000.0,
        help="the robot must answer a move within this (default 10000)",
    )
    parser.add_argument(
        "--wait-s",
        type=_seconds,
        default=30.0,
        help="how long to wait for the robot and the cameras to appear (default 30)",
    )
    parser.add_argument("--servo-id", help="this servo's id in its commands (default random)")
    page = parser.add_argument_group("the operator's page (eyefuse ui)")
    page.add_argument(
        "--operator",
        action="store_true",
        help="wait for the operator's start on the page (with the target clicked per camera)",
    )
    page.add_argument(
        "--operator-wait-s",
        type=float,
        default=3600.0,
        help="how long to wait for the operator's start (default 3600)",
    )
    page.add_argument(
        "--survey-mm",
        type=float,
        metavar="MM",
        help="with --operator: on the operator's request before the start, move the tool "
        "through the corners of a box of this side (10-150 mm; free space around the tool "
        "needed) and self-calibrate every camera from it (default: no survey)",
    )
    page.add_argument(
        "--no-status", action="store_true", help="publish no status for the operator's page"
    )
    add_network_arguments(parser, hub=True)


@dataclass(frozen=True)
class TaskResult:
    """What the procedure did on the rig.

    Attributes:
        result: the approach.
        insertion: the guarded insertion (None: --task servo).
        seconds: wall-clock seconds of the approach and the insertion.
    """

    result: ServoResult
    insertion: InsertionResult | None
    seconds: dict[str, float]


def check_goal(config: DemoConfig) -> None:
    """Refuse a goal (hole + Δc) outside the workspace box before anything moves.

    Raises:
        ConfigError: naming `procedure.goal_offset_mm`.
    """
    proc = config.procedure
    goal = np.asarray(config.scene.hole_mm) + np.asarray(proc.goal_offset_mm)
    lo, hi = np.asarray(proc.workspace_min_mm), np.asarray(proc.workspace_max_mm)
    if not np.all((lo <= goal) & (goal <= hi)):
        raise ConfigError(
            "procedure.goal_offset_mm",
            proc.goal_offset_mm,
            f"the goal hole_mm + goal_offset_mm = {goal.round(1).tolist()} mm inside the box "
            f"{lo.tolist()}..{hi.tolist()} mm (the servo would stop at the wall)",
        )


def run_task(
    world: Any, config: DemoConfig, task: str, live: LiveStatus | None = None
) -> TaskResult:
    """The procedure of `config` on a networked rig `world` (`NetworkWorld`, or a replay).

    Args:
        world: the rig (`guarded_move` for the insertion).
        config: the procedure and the hole.
        task: one of `TASKS`.
        live: the operator page's status (None: none); its estimator wrapper hands every
            call on, so the run is `approach`'s.
    """
    from ..methods import make_estimator
    from ..scene.procedure import RobotInsertion, approach, insert
    from ..servo import servo
    from .operator import LiveEstimator

    rig = RobotInsertion(world, config.scene)
    t0, cpu0 = time.perf_counter(), time.process_time()
    if live is None:
        result = approach(rig, config.procedure)
    else:
        proc = config.procedure
        estimator = LiveEstimator(make_estimator(proc.estimator), live)
        result = servo(rig, estimator, proc.servo_config())
    t1, cpu1 = time.perf_counter(), time.process_time()
    insertion = insert(rig, result) if task == "peg-in-hole" else None
    seconds = {"servo": t1 - t0, "insertion": time.perf_counter() - t1}
    return TaskResult(result, insertion, seconds | {"servo_cpu": cpu1 - cpu0})


def summary(config: DemoConfig, task: str, done: TaskResult, frames: list[Any]) -> dict[str, Any]:
    """summary.json's numbers, as `eyefuse demo` writes them, from the robot's reports."""
    result, insertion = done.result, done.insertion
    hole = np.asarray(config.scene.hole_mm, dtype=float)
    goal = hole + np.asarray(config.procedure.goal_offset_mm, dtype=float)
    at = result.trajectory_mm[-1, 0]  # the robot's last report before the insertion
    offset = at - goal
    status = Status(int(result.status[0]))
    iterations = int(result.iterations[0])
    retest = config.procedure.retest_after
    valid = np.array([np.logical_and(f.tool_valid, f.target_valid) for f in frames])
    return {
        "status": status.name,
        "iterations": iterations,
        "residual_mm": float(np.linalg.norm(offset)),
        "lateral_mm": float(np.linalg.norm((at - hole)[:2])),
        "inserted": bool(insertion.inserted) if insertion is not None else None,
        "depth_mm": insertion.depth_mm if insertion is not None else None,
        "cameras": result.camera_state.shape[1],
        "test_moves": 3 * (2 if 0 < retest < iterations else 1),
        "task": task,
        "end_offset_mm": offset,
        "valid_fraction": valid.mean(axis=0) if len(valid) else [],
        "contact_force_n": insertion.force_n if insertion is not None else None,
        "frames": len(frames),
        "reason": result.reasons[0] if result.reasons else "",
        "measured_from": "the robot's reported position and the configured hole",
    }


def health(result: ServoResult, cameras: Sequence[str]) -> dict[str, Any]:
    """The camera monitor's view of the run, per camera by name.

    Returns:
        "events": its ISOLATE, READMIT and BLIND decisions (iteration, camera, the checks
        behind them); "last_state": each camera's `CameraState` at the last iteration;
        "iterations_in_state": how many iterations each camera spent in each state (UNSEEN:
        no valid frame, e.g. none delivered within the frame deadline).
    """
    from ..core.health import CameraState, Check, Decision

    ev = result.events
    events = [
        {
            "iteration": int(it),
            "camera": cameras[int(j)],
            "decision": Decision(int(d)).name,
            "checks": [c.name for c in Check if c and int(r) & c],
        }
        for it, j, d, r in zip(ev.iteration, ev.camera, ev.decision, ev.reason, strict=True)
    ]
    states = result.log.camera_state[:, 0, :]  # (K, J) of the one run
    in_state = {}
    for j, name in enumerate(cameras):
        codes, counts = np.unique(states[:, j], return_counts=True)
        in_state[name] = {
            CameraState(int(c)).name: int(n) for c, n in zip(codes, counts, strict=True)
        }
    last = {
        n: CameraState(int(c)).name for n, c in zip(cameras, result.camera_state[0], strict=True)
    }
    return {"events": events, "last_state": last, "iterations_in_state": in_state}


def reached(data: dict[str, Any]) -> bool:
    """The goal of the task was reached: converged, and (peg-in-hole) inserted."""
    converged = Status[data["status"]].converged
    return converged and (data["task"] != "peg-in-hole" or bool(data["inserted"]))


class _Signals:
    """While inside, SIGINT and SIGTERM raise `Interrupted` in the main thread, once; not
    while `quiet` (the clean-up that halts the robot and completes the recording)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self.quiet = False

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        if self.received is None:
            self.received = signum
        if not self.quiet:
            self.quiet = True
            raise Interrupted(signum)

    @contextmanager
    def installed(self) -> Iterator[_Signals]:
        previous = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for s, h in previous.items():
                signal.signal(s, h)


@dataclass(frozen=True)
class _Run:
    done: TaskResult
    world: NetworkWorld
    network: dict[str, Any]
    files: list[str]
    setup_s: float


def _camera_names(args: argparse.Namespace, n: int) -> list[str]:
    if not args.cameras:
        return [f"cam{j}" for j in range(n)]
    names = [c.strip() for c in args.cameras.split(",")]
    if len(names) < 2 or not all(names):
        raise ConfigError("--cameras", args.cameras, "two or more names, comma-separated")
    return names


def _settings(args: argparse.Namespace) -> NetworkSettings:
    return NetworkSettings(
        frame_deadline_s=args.frame_deadline_ms / 1000,
        command_timeout_s=args.command_timeout_ms / 1000,
        silent_after=args.silent_after,
    )


def _preflight(args: argparse.Namespace, config: DemoConfig, network: Any) -> int:
    """--task check: wait for the rig, ask it (`nodes.preflight`), write preflight.json;
    0 ready, 1 not."""
    from ..experiments.common import write_json
    from .preflight import preflight

    for flag, given in (("--record", args.record), ("--operator", args.operator)):
        if given:
            log.warning("%s is not used by --task check (it moves nothing)", flag)
    cameras = _camera_names(args, config.scene.n_cameras)
    key = load_key(args.key_file)
    with Bus(network) as bus:
        world = NetworkWorld(bus, cameras, key, args.servo_id or new_servo_id(), _settings(args))
        try:
            world.wait_ready(args.wait_s)
            found = preflight(world, config)
        finally:
            world.close("the check finished (nothing was moved)")
    path = write_json(args.out, "preflight", found.as_dict())
    print(found.text())
    print(f"wrote {path}")
    return 0 if found.ready else 1


def _on_rig(bus: Bus, args: argparse.Namespace, config: DemoConfig, signals: _Signals) -> _Run:
    """Wait for the rig, run the task, halt the robot and complete the recording."""
    from .record import Recorder

    t0 = time.perf_counter()
    settings = _settings(args)
    cameras = _camera_names(args, config.scene.n_cameras)
    servo_id = args.servo_id or new_servo_id()
    recorder = None
    if args.record is not None:
        recorder = Recorder(bus, args.record, _metadata(config, args, cameras, servo_id, settings))
    files: list[str] = []
    live: LiveStatus | None = None
    reason = "the servo finished"
    try:
        world = NetworkWorld(bus, cameras, load_key(args.key_file), servo_id, settings)
        try:
            world.wait_ready(args.wait_s)
            live, rig = _live(bus, args, config, world, cameras)
            before = world.stats.robot.commands + world.stats.robot.checks  # the survey's
            if recorder is not None and before:
                recorder.note(SURVEYED, {"commands": str(before)})
            setup_s = time.perf_counter() - t0
            done = run_task(rig, config, args.task, live)
            if live is not None:
                live.publish("done", world, message=_ending(done, world))
            if recorder is not None:
                recorder.note(RESULT, _result_note(done, world))
        except Interrupted as stop:
            reason = f"the servo was stopped ({stop})"
            raise
        except EyefuseError as error:  # the servo refused to go on: recorded too
            reason = f"the servo failed: {error}"
            if recorder is not None:
                recorder.note(RESULT, {"status": f"{type(error).__name__}: {error}"})
            raise
        finally:
            signals.quiet = True
            if live is not None:
                live.close()
            world.close(reason)
    finally:
        signals.quiet = True
        if recorder is not None:
            files.append(str(recorder.close()))
    network = world.stats.as_dict()
    network["refused_undecodable"] = dict(bus.stats.refused)
    if live is not None:  # the operator page's status: how many, and their cost here
        network["status"] = {"messages": live.seq, "publish_us": live.publish_ns / 1000}
    return _Run(done, world, network, files, setup_s)


def _live(
    bus: Bus, args: argparse.Namespace, config: DemoConfig, world: NetworkWorld, cameras: list[str]
) -> tuple[LiveStatus | None, Any]:
    """The status for the operator's page and the world the procedure runs on; with
    --operator, after the operator's start (the marks sent to the cameras)."""
    from .operator import LiveStatus, OperatorChannel, OperatorWorld

    if args.no_status and not args.operator:
        return None, world
    goal = np.asarray(config.scene.hole_mm) + np.asarray(config.procedure.goal_offset_mm)
    live = LiveStatus(
        bus, world.servo_id, cameras, goal, enabled=not args.no_status, sign=world.sign
    ).start()
    channel = None
    if args.operator:
        channel = OperatorChannel(bus, load_key(args.key_file), cameras)
        try:
            survey = None
            if args.survey_mm is not None:
                from .survey import Survey

                survey = Survey(world, args.survey_mm, config.procedure.safety(), live)
            channel.wait_start(world, live, args.operator_wait_s, survey)
        except BaseException:
            live.close()
            raise
    return live, OperatorWorld(world, live, channel)


def _ending(done: TaskResult, world: NetworkWorld) -> str:
    """How the run ended, in a line for the operator."""
    status = Status(int(done.result.status[0])).name
    line = f"{status} after {int(done.result.iterations[0])} iterations"
    if done.insertion is not None:
        line += "; inserted" if done.insertion.inserted else "; NOT inserted"
    if world.stop_reason:
        line += f"; stopped: {world.stop_reason}"
    return line


def run(args: argparse.Namespace) -> int:
    """Run the servo node; the exit status as the module says."""
    from ..experiments.common import check_out, write_json
    from ..scene.config import load_demo_config
    from ..scene.procedure import with_method

    config = load_demo_config(args.config)
    if args.method is not None:
        config = msgspec.structs.replace(
            config, procedure=with_method(config.procedure, args.method)
        )
    config.procedure.servo_config()  # contradicting settings are refused before the rig
    if args.survey_mm is not None and not (args.operator and 10 <= args.survey_mm <= 150):
        raise ConfigError("--survey-mm", args.survey_mm, "a side in [10, 150] mm, with --operator")
    check_goal(config)
    load_key(args.key_file)  # a missing key is refused before the rig, too
    network = network_from_args(args)
    check_out(args.out)
    if args.task == "check":
        return _preflight(args, config, network)
    t0 = time.perf_counter()
    signals = _Signals()
    try:
        with signals.installed(), Bus(network) as bus:
            ran = _on_rig(bus, args, config, signals)
    except Interrupted as stop:
        log.warning("%s: the robot was halted; stopping", stop)
        return 128 + stop.signum
    if signals.received is not None:  # arrived during the clean-up: done, but say so
        return 128 + signals.received
    done, world = ran.done, ran.world
    data = summary(config, args.task, done, world.frames)
    data["method"] = args.method or config.procedure.estimator
    data["stop_reason"] = world.stop_reason
    data["network"] = ran.network
    data["health"] = health(done.result, world.cameras)
    data["seconds"] = {"setup": ran.setup_s, **done.seconds, "total": time.perf_counter() - t0}
    files = [*ran.files, str(args.out / "summary.json")]
    data["files"] = files
    write_json(args.out, "summary", data)
    inserted = {True: "; inserted", False: "; NOT inserted", None: ""}[data["inserted"]]
    stopped = f"; the robot was stopped: {world.stop_reason}" if world.stop_reason else ""
    print(
        f"{data['status']} after {data['iterations']} iterations; residual "
        f"{data['residual_mm']:.2f} mm from the goal (the robot's report){inserted}{stopped}; "
        f"wrote {', '.join(files)}"
    )
    return 0 if reached(data) else 1


def _metadata(
    config: DemoConfig,
    args: argparse.Namespace,
    cameras: list[str],
    servo_id: str,
    settings: NetworkSettings,
) -> dict[str, str]:
    """What a replay needs besides the messages: the configuration and the settings."""
    return {
        "config": msgspec.json.encode(config).decode(),
        "task": json.dumps(args.task),
        "method": json.dumps(args.method or config.procedure.estimator),
        "cameras": json.dumps(cameras),
        "servo_id": json.dumps(servo_id),
        "settings": json.dumps(
            {
                "frame_deadline_s": settings.frame_deadline_s,
                "command_timeout_s": settings.command_timeout_s,
                "guarded_timeout_s": settings.guarded_timeout_s,
                "silent_after": settings.silent_after,
            }
        ),
    }


def _result_note(done: TaskResult, world: NetworkWorld) -> dict[str, str]:
    """How the run ended, for the replay to compare with."""
    result = done.result
    return {
        "status": Status(int(result.status[0])).name,
        "iterations": str(int(result.iterations[0])),
        "commands": str(world.stats.robot.commands),
        "frames": str(len(world.frames)),
        "stop_reason": world.stop_reason,
    }
