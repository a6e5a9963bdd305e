"""The simulated rig of the fault tests: pinhole cameras, a kinematic arm, real processes.

`fault_rig` is a `nodes.rig.SimulatedRig` on a free loopback port with a unique rig name:
`paper6_cameras` (which look at the origin from 2 m) see the target 50 mm below the origin
(the hole) and the tool, which starts 160 mm from the goal (the origin, 50 mm above the
hole); the procedure's box holds both. The arm moves at 200 mm/s in wall time, so that a
fault injected when a command is sent lands while the arm is moving, before the servo's
next frame. `Watcher` is the test's own node on the rig: it records every state, command,
frame and point with its arrival time, and waits for events with a bound. `intrude` is
run as a process of its own by the security test (`python fault_rig.py`).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from eyefuse.nodes.launch import Launcher, NodeSpec
from eyefuse.nodes.rig import SimulatedRig, free_endpoint
from eyefuse.nodes.schema import Command, Frame, Message, Points, RobotState, encode
from eyefuse.nodes.transport import Bus, Network

BOUND_S = 60.0
"""No wait of a fault test lasts longer (a run takes a few seconds)."""

START_MM = "120,-90,60"
TARGET_MM = "0,0,50"  # the hole; the goal is 50 mm above it (the default dc): the origin
BOX = ("-300,-300,-300", "300,300,300")  # the procedure's, and the robot node's own
TEST_MOVES = 3
FIRST_CORRECTION = 2 * TEST_MOVES + 1
"""The seq of the servo's first command after its three test moves, each of which it
first asks the robot about (a "check" command, `World.can_move`)."""

GEOMETRY = """\
[scene]
hole_mm = [0.0, 0.0, 50.0]
start_mm = [120.0, -90.0, 60.0]

[procedure]
workspace_min_mm = [-300.0, -300.0, -300.0]
workspace_max_mm = [300.0, 300.0, 300.0]
"""


def fault_rig(
    tmp_path: Path,
    n_cameras: int = 4,
    servo_args: Sequence[str] = (),
    frame_deadline_ms: float = SimulatedRig.frame_deadline_ms,
) -> SimulatedRig:
    """The rig of the fault tests (the approach alone, `--task servo`), its config in tmp_path."""
    config = tmp_path / "rig.toml"
    config.write_text(GEOMETRY, encoding="utf-8")
    return SimulatedRig(
        n_cameras=n_cameras,
        source="pinhole",
        driver="kinematic",
        config=config,
        rig=f"faults-{uuid.uuid4().hex[:8]}",
        endpoint=free_endpoint(),
        frame_deadline_ms=frame_deadline_ms,
        servo_args=("--task", "servo", *servo_args),
        robot_args=(
            *("--start-mm", START_MM, "--kinematic-speed-mm-s", "200"),
            *("--kinematic-time-scale", "1", f"--workspace-min-mm={BOX[0]}"),
            f"--workspace-max-mm={BOX[1]}",
        ),
        camera_args=("--target-mm", TARGET_MM, "--noise-px", "1.0", "--image-rate", "0"),
    )


def with_args(spec: NodeSpec, *args: str, name: str | None = None, **kw: Any) -> NodeSpec:
    """`spec` with more arguments (and another launcher name or `essential`)."""
    return dataclasses.replace(spec, name=name or spec.name, args=(*spec.args, *args), **kw)


def alive(pid: int) -> bool:
    """The process runs (a zombie does not)."""
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except (ProcessLookupError, OSError):
        return False


def gone(pids: Sequence[int], seconds: float = 10.0) -> bool:
    """Every one of `pids` has ended within `seconds`."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def servo_exit(launcher: Launcher, timeout_s: float = BOUND_S) -> int:
    """The servo node's exit status, waiting at most `timeout_s` (the others may have ended)."""
    return launcher.nodes["servo"].process.wait(timeout=timeout_s)


def summary(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    return data


@dataclasses.dataclass(frozen=True)
class Seen:
    """One message the watcher received: when (`time.monotonic()`, and `time.time_ns()`, the
    clock of the messages' stamps), on which key, what."""

    at: float
    wall_ns: int
    key: str
    message: Message


class Watcher:
    """The test's node on the rig: every robot state and command, servo frame and camera
    points, with the arrival time; `wait` blocks until a condition holds (bounded).

    Args:
        rig: the rig to watch (connects to its hub).
        launcher: the rig's; a wait ends early when its servo node has exited.
    """

    KEYS = ("robot/command", "servo/frame", "camera/*/points", "robot/state")
    """robot/state last: its declaration reaches the hub after the others' (in order, on
    one link), so a state received means the hub routes the others to the watcher too
    (`running_rig` waits for one before it starts the cameras)."""

    def __init__(self, rig: SimulatedRig, launcher: Launcher) -> None:
        self.bus = Bus(Network(rig.rig, (), (rig.endpoint,)))
        self.launcher = launcher
        self.seen: list[Seen] = []
        self._cond = threading.Condition()
        for key in self.KEYS:
            self.bus.subscribe(key, self._on)

    def _on(self, key: str, message: Message) -> None:
        with self._cond:
            self.seen.append(Seen(time.monotonic(), time.time_ns(), key, message))
            self._cond.notify_all()

    def close(self) -> None:
        self.bus.close()

    def wait(
        self,
        what: str,
        condition: Callable[[], bool],
        timeout_s: float = BOUND_S,
        servo_runs: bool = True,
    ) -> None:
        """Until `condition()` (called under the lock) holds.

        Raises:
            AssertionError: not within `timeout_s`, or (`servo_runs`) the servo node exited
                first; naming `what`.
        """
        deadline = time.monotonic() + timeout_s
        servo = self.launcher.nodes["servo"].process
        with self._cond:
            while not condition():
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {what} within {timeout_s:g} s")
                if servo_runs and servo.poll() is not None:
                    raise AssertionError(
                        f"the servo exited with {servo.returncode} before {what}:\n"
                        + self.launcher.tail("servo")
                    )
                self._cond.wait(timeout=min(left, 0.2))

    def first(
        self,
        what: str,
        match: Callable[[Seen], bool],
        timeout_s: float = BOUND_S,
        servo_runs: bool = True,
    ) -> Seen:
        """The first message received for which `match` holds, waiting for it (as `wait`)."""
        found: list[Seen] = []

        def condition() -> bool:
            found[:] = [s for s in self.seen if match(s)][:1]
            return bool(found)

        self.wait(what, condition, timeout_s, servo_runs)
        return found[0]

    def command_sent(self, seq: int, timeout_s: float = BOUND_S) -> Seen:
        """The servo's command `seq`, as the watcher received it."""
        return self.first(
            f"command {seq}",
            lambda s: isinstance(s.message, Command) and s.message.seq == seq,
            timeout_s,
        )

    def frames(self) -> list[Seen]:
        with self._cond:
            return [s for s in self.seen if isinstance(s.message, Frame)]

    def states(self) -> list[RobotState]:
        with self._cond:
            return [s.message for s in self.seen if isinstance(s.message, RobotState)]

    def points(self, camera: str) -> list[Seen]:
        with self._cond:
            return [
                s for s in self.seen if isinstance(s.message, Points) and s.message.camera == camera
            ]


@contextmanager
def running_rig(
    rig: SimulatedRig, out: Path, key: bytes, specs: Sequence[NodeSpec] | None = None
) -> Iterator[tuple[Launcher, Watcher]]:
    """The rig's nodes (or `specs`) started by a launcher, and a watcher on the rig; on exit
    (also on failure) everything is stopped and every node's process has ended.

    The watcher sees every command: the hub (the servo) starts first, then the watcher and
    the robot; the cameras start only once the watcher has received a robot state (its
    subscriptions are routed), and the servo sends no command before it has every
    camera's points. (Started all at once, a watcher whose connection to the hub came late
    under load missed the first two commands.)
    """
    launcher = Launcher(out / "logs", key=key)
    watcher = None
    try:
        nodes = list(specs) if specs is not None else rig.nodes(out)
        launcher.start(nodes[0])  # the hub first
        watcher = Watcher(rig, launcher)
        robots = [spec for spec in nodes[1:] if spec.name == "robot"]
        for spec in robots:
            launcher.start(spec)
        if robots:
            watcher.first("a robot state", lambda s: isinstance(s.message, RobotState))
        for spec in nodes[1:]:
            if spec.name != "robot":
                launcher.start(spec)
        yield launcher, watcher
    finally:
        pids = list(launcher.pids())
        try:
            launcher.stop()
        finally:
            if watcher is not None:
                watcher.close()
        assert gone(pids), "a node outlived the test"


# --- the intruder (a process of its own: python fault_rig.py ...) ---------------------


def intrude(args: argparse.Namespace) -> int:
    """Send the robot forged commands, heartbeats and halts until SIGTERM.

    For every command of the paired servo it sees, it sends the robot two commands with the
    servo's next seq, claiming its id: one signed with the key in $EYEFUSE_RIG_KEY (not the
    rig's), one unsigned; and a heartbeat and a halt signed with that key. It prints one
    line per forgery sent.
    """
    from eyefuse.nodes.cli import load_key
    from eyefuse.nodes.schema import Halt, Heartbeat, sign

    key = load_key(None)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    commands: list[Command] = []
    forgeries: set[bytes] = set()  # it receives its own too
    cond = threading.Condition()

    def on_command(_key: str, message: Message) -> None:
        if isinstance(message, Command) and encode(message) not in forgeries:
            with cond:
                commands.append(message)
                cond.notify_all()

    sent = 0
    with Bus(Network(args.rig, (), (args.connect,))) as bus:
        bus.subscribe("robot/command", on_command)
        print("intruder: up", flush=True)
        while not stop.is_set():
            with cond:
                cond.wait(timeout=0.1)
                todo = commands[sent:]
            for real in todo:
                sent += 1
                now = time.time_ns()
                forged = Command(
                    seq=real.seq + 1,
                    servo=real.servo,
                    deadline_ns=now + 1_000_000_000,
                    delta_mm=(50.0, 0.0, 0.0),
                )
                with cond:
                    forgeries.update(encode(m) for m in (forged, sign(forged, key)))
                bus.publish("robot/command", sign(forged, key))
                bus.publish("robot/command", forged)  # unsigned
                beat = Heartbeat(servo="intruder", seq=sent, stamp_ns=now)
                bus.publish("robot/heartbeat", sign(beat, key))
                halt = Halt(servo="intruder", seq=sent, stamp_ns=now, reason="intruder")
                bus.publish("robot/halt", sign(halt, key))
                print(f"intruder: forged command {forged.seq} of {real.servo}", flush=True)
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=intrude.__doc__)
    parser.add_argument("--rig", required=True)
    parser.add_argument("--connect", required=True)
    sys.exit(intrude(parser.parse_args()))
