"""In-process stand-ins for the camera and robot nodes, for NetworkWorld's tests.

`FakeRobot` is a kinematic point arm behind the robot node's protocol: it executes signed
commands (moves, and guarded moves that stop in the configured hole), publishes a
`RobotState` after each and re-publishes the latest one periodically. `FakeCamera` is a
triggered pinhole camera: it answers each `Trigger` with the projection (plus pixel noise)
of the robot's last reported position and of the target, once it has heard the robot state
the trigger names. Both do their work on their own thread, never on Zenoh's.

`loopback_rig()` opens the servo's bus (the hub) and the rig's bus on a free loopback port
and a unique rig name, and closes both whatever happens.
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from eyefuse.nodes.schema import (
    Command,
    Halt,
    Heartbeat,
    Message,
    Points,
    RobotState,
    TrackedPoint,
    Trigger,
    new_key,
    sign,
    verify,
)
from eyefuse.nodes.transport import Bus, Network
from eyefuse.scene.config import SceneConfig
from eyefuse.sim.camera import PinholeCamera, look_at

from .test_transport import free_port

_RIGS = itertools.count()


def eventually(predicate: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    """Whether `predicate()` became true within `timeout_s` (messages are on their way)."""
    end = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


@contextmanager
def loopback_rig() -> Iterator[tuple[Bus, Bus]]:
    """(servo bus = the hub, rig bus) on a free loopback port, a rig name of their own."""
    net = Network(f"t{next(_RIGS)}-{os.getpid()}", (), (f"tcp/127.0.0.1:{free_port()}",))
    with Bus(net.hub()) as servo_bus, Bus(net) as rig_bus:
        yield servo_bus, rig_bus


def scene_cameras(scene: SceneConfig) -> list[PinholeCamera]:
    """Pinhole cameras where the scene's cameras are (azimuth, elevation, distance, field
    of view around its look-at point), in the task frame (z down), without distortion."""
    lookat = np.asarray(scene.lookat_mm, dtype=float)
    cameras = []
    for c in scene.cameras:
        az, el = math.radians(c.azimuth_deg), math.radians(c.elevation_deg)
        # MuJoCo's frame 0 has y and z opposite to the task frame's
        direction = np.array(
            [math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), -math.sin(el)]
        )
        centre = lookat + c.distance_mm * direction
        focal_px = c.height / 2 / math.tan(math.radians(c.fovy_deg) / 2)
        cameras.append(
            PinholeCamera(
                look_at(centre, lookat, up=(0.0, 0.0, -1.0)),
                centre,
                focal_mm=focal_px,
                px_per_mm=1.0,
                principal_px=(c.width / 2, c.height / 2),
                resolution=(c.width, c.height),
            )
        )
    return cameras


class _Worker:
    """A thread that runs the queued jobs in order (handlers only queue)."""

    def __init__(self, name: str) -> None:
        self.jobs: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while (job := self.jobs.get()) is not None:
            job()

    def stop(self) -> None:
        self.jobs.put(None)
        self.thread.join(timeout=5.0)


class FakeRobot:
    """A kinematic point arm as a robot node on `bus`.

    Args:
        bus: the rig's bus.
        key: the rig key; unsigned or wrongly signed commands are refused.
        start_mm: (3,) where the tool point starts, mm.
        hole_mm: (3,) top centre of the hole: a guarded move down stops on the top face,
            or at the bottom (`hole_depth_mm` deeper) within `clearance_mm` of the axis.
        repeatability_mm: what the states say (NaN: not stated).

    Attributes:
        answering: False: commands are received but never answered (a dead robot).
        stop_after: answer only this many commands, then stop answering (None: all).
        alarm_after: after answering this many commands, publish "halted" unasked.
        refuse: command seqs to refuse.
        cannot: (position, delta) -> whether a "check" is answered not feasible (None:
            every move is).
        commands: every move or guarded move received, in order; checks: every "check";
        halts: every halt received.
    """

    def __init__(
        self,
        bus: Bus,
        key: bytes,
        start_mm: tuple[float, float, float],
        hole_mm: tuple[float, float, float] = (0.0, 0.0, 1e9),
        hole_depth_mm: float = 40.0,
        clearance_mm: float = 1.5,
        repeatability_mm: float = math.nan,
    ) -> None:
        self.bus, self.key = bus, key
        self.position = np.asarray(start_mm, dtype=float)
        self.hole, self.hole_depth_mm, self.clearance_mm = (
            np.asarray(hole_mm),
            hole_depth_mm,
            clearance_mm,
        )
        self.repeatability_mm = repeatability_mm
        self.answering = True
        self.stop_after: int | None = None
        self.alarm_after: int | None = None
        self.refuse: set[int] = set()
        self.cannot: Callable[[np.ndarray, np.ndarray], bool] | None = None
        self.commands: list[Command] = []
        self.checks: list[Command] = []
        self.halts: list[Halt] = []
        self.heartbeats = 0
        self.halted = False
        self.paired = ""
        self._last_seq = 0
        self._seq = 0
        self._lock = threading.Lock()
        self._worker = _Worker("fake-robot")
        self._state = self._publish(-1, "", "ready", "", time.time_ns())
        bus.subscribe("robot/command", self._on_command)
        bus.subscribe("robot/halt", self._on_halt)
        bus.subscribe("robot/heartbeat", self._on_heartbeat)
        self._stop = threading.Event()
        self._repeater = threading.Thread(target=self._repeat, daemon=True)
        self._repeater.start()

    def close(self) -> None:
        self._stop.set()
        self._repeater.join(timeout=5.0)
        self._worker.stop()

    def _publish(
        self,
        command_seq: int,
        servo: str,
        status: str,
        reason: str,
        settled_ns: int,
        force_n: float = math.nan,
        feasible: bool = True,
    ) -> RobotState:
        with self._lock:
            self._seq += 1
            state = RobotState(
                seq=self._seq,
                stamp_ns=time.time_ns(),
                settled_ns=settled_ns,
                position_mm=(
                    float(self.position[0]),
                    float(self.position[1]),
                    float(self.position[2]),
                ),
                command_seq=command_seq,
                servo=servo,
                status=status,  # type: ignore[arg-type]
                reason=reason,
                force_n=force_n,
                paired=self.paired,
                repeatability_mm=self.repeatability_mm,
                feasible=feasible,
            )
            state = sign(state, self.key)  # as the robot node signs its state
            self._state = state
        self.bus.publish("robot/state", state)
        return state

    def _repeat(self) -> None:
        while not self._stop.wait(0.1):
            with self._lock:
                state = self._state
            self.bus.publish("robot/state", state)

    def _on_heartbeat(self, key: str, message: Message) -> None:
        if isinstance(message, Heartbeat) and verify(message, self.key):
            self.heartbeats += 1
            if not self.paired:  # as the robot node: the first signed heartbeat pairs
                self.paired = message.servo
                self._worker.jobs.put(self._pair)

    def _pair(self) -> None:
        s = self._state
        self._publish(s.command_seq, s.servo, s.status, f"paired with {self.paired}", s.settled_ns)

    def _on_halt(self, key: str, message: Message) -> None:
        if isinstance(message, Halt) and verify(message, self.key):
            self.halts.append(message)
            self.halted = True

    def _on_command(self, key: str, message: Message) -> None:
        if isinstance(message, Command):
            self._worker.jobs.put(lambda: self._execute(message))

    def alarm(self, reason: str) -> None:
        """Publish a "halted" state unasked (an operator's halt, the watchdog)."""
        self.halted = True
        self._publish(
            self._state.command_seq, self._state.servo, "halted", reason, self._state.settled_ns
        )

    def _execute(self, c: Command) -> None:
        if c.kind == "check":
            self._check(c)
            return
        self.commands.append(c)
        if self.stop_after is not None and len(self.commands) > self.stop_after:
            self.answering = False
        if not self.answering:
            return
        settled = self._state.settled_ns
        if not verify(c, self.key):
            self._publish(c.seq, c.servo, "refused", "bad signature", settled)
        elif time.time_ns() > c.deadline_ns:
            self._publish(c.seq, c.servo, "refused", "past its deadline", settled)
        elif c.seq <= self._last_seq:
            self._publish(
                c.seq, c.servo, "refused", f"seq {c.seq} not above {self._last_seq}", settled
            )
        elif c.seq in self.refuse:
            self._last_seq = c.seq
            self._publish(c.seq, c.servo, "refused", "step beyond the limit", settled)
        elif self.halted:
            self._publish(c.seq, c.servo, "halted", "halted by the servo", settled)
        else:
            self._last_seq = c.seq
            delta = np.asarray(c.delta_mm, dtype=float)
            force = math.nan
            if c.kind == "guarded":
                lateral = float(np.linalg.norm((self.position - self.hole)[:2]))
                floor = self.hole[2] + (self.hole_depth_mm if lateral <= self.clearance_mm else 0.0)
                delta = np.array([0.0, 0.0, min(delta[2], floor - self.position[2])])
                force = c.force_n + 1.0 if delta[2] < c.delta_mm[2] else 0.0
            self.position = self.position + delta
            self._publish(c.seq, c.servo, "ready", "", time.time_ns(), force)
            if self.alarm_after is not None and len(self.commands) == self.alarm_after:
                self.alarm("an operator pressed halt")

    def _check(self, c: Command) -> None:
        """Answer a check as the robot node does: "ready", `feasible` from `cannot`."""
        self.checks.append(c)
        if not self.answering:
            return
        settled = self._state.settled_ns
        if not verify(c, self.key) or c.seq <= self._last_seq:
            self._publish(c.seq, c.servo, "refused", "bad signature or seq", settled)
            return
        self._last_seq = c.seq
        no = self.cannot is not None and self.cannot(self.position, np.asarray(c.delta_mm))
        reason = "out of reach" if no else ""
        self._publish(c.seq, c.servo, "ready", reason, settled, feasible=not no)


class FakeCamera:
    """A triggered pinhole camera node on `bus`.

    Args:
        bus: the rig's bus.
        name: the camera's name.
        camera: the true pinhole camera (task frame, mm).
        target_mm: (3,) the target point, mm.
        rng: pixel noise.
        noise_px: σ of the pixel noise, px.

    Attributes:
        answering: False: triggers are ignored (a camera that stopped).
        stop_after: answer only this many triggers, then stop (None: all).
        script: None, or a function (trigger, the right answer) -> the messages to send
            instead (tests of late, duplicate and out-of-order messages).
        answered: triggers answered.
    """

    def __init__(
        self,
        bus: Bus,
        key: bytes,
        name: str,
        camera: PinholeCamera,
        target_mm: tuple[float, float, float],
        rng: np.random.Generator,
        noise_px: float = 0.3,
    ) -> None:
        self.bus, self.key, self.name, self.camera = bus, key, name, camera
        self.target = np.asarray(target_mm, dtype=float)
        self.rng, self.noise_px = rng, noise_px
        self.answering = True
        self.stop_after: int | None = None
        self.script: Callable[[Trigger, Points], list[Points]] | None = None
        self.answered = 0
        self._seq = 0
        self._state: RobotState | None = None
        self._heard = threading.Condition()
        self._worker = _Worker(f"fake-{name}")
        bus.subscribe("robot/state", self._on_state)
        bus.subscribe("servo/trigger", self._on_trigger)

    def close(self) -> None:
        self._worker.stop()

    def _on_state(self, key: str, message: Message) -> None:
        if isinstance(message, RobotState):
            with self._heard:
                if self._state is None or message.seq > self._state.seq:
                    self._state = message
                self._heard.notify_all()

    def _on_trigger(self, key: str, message: Message) -> None:
        if isinstance(message, Trigger):
            self._worker.jobs.put(lambda: self._answer(message))

    def points(self, trigger: int, position: np.ndarray) -> Points:
        """This camera's next frame: the tool at `position` and the target, with noise."""
        px, seen = self.camera.project(np.stack([position, self.target]))
        px = px + self.noise_px * self.rng.standard_normal(px.shape)
        self._seq += 1
        return Points(
            camera=self.name,
            seq=self._seq,
            capture_ns=time.time_ns(),
            trigger=trigger,
            points=tuple(
                TrackedPoint(n, float(p[0]), float(p[1]), bool(s), 0.99)
                for n, p, s in zip(("tool", "target"), px, seen, strict=True)
            ),
            width=640,
            height=480,
        )

    def _answer(self, trigger: Trigger) -> None:
        if self.stop_after is not None and self.answered >= self.stop_after:
            self.answering = False
        if not self.answering:
            return
        with self._heard:  # capture a frame that shows the state the trigger names
            self._heard.wait_for(
                lambda: self._state is not None and self._state.seq >= trigger.state_seq, 2.0
            )
            state = self._state
        if state is None:
            return
        right = self.points(trigger.seq, np.asarray(state.position_mm))
        for message in self.script(trigger, right) if self.script else [right]:
            self.bus.publish(f"camera/{self.name}/points", sign(message, self.key))
        self.answered += 1


@contextmanager
def fake_rig(
    bus: Bus, key: bytes, scene: SceneConfig | None = None, seed: int = 0, noise_px: float = 0.3
) -> Iterator[tuple[FakeRobot, list[FakeCamera]]]:
    """The scene's geometry on `bus`: a robot at its start and cameras cam0..camJ-1."""
    scene = scene or SceneConfig()
    robot = FakeRobot(
        bus, key, scene.start_mm, scene.hole_mm, scene.hole_depth_mm,
        scene.hole_radius_mm - scene.peg_radius_mm,
    )  # fmt: skip
    rngs = np.random.default_rng(seed).spawn(scene.n_cameras)
    cams = [
        FakeCamera(bus, key, f"cam{j}", cam, scene.hole_mm, rngs[j], noise_px)
        for j, cam in enumerate(scene_cameras(scene))
    ]
    try:
        yield robot, cams
    finally:
        for c in cams:
            c.close()
        robot.close()


@contextmanager
def scene_rig(
    key: bytes, scene: SceneConfig | None = None, seed: int = 0, noise_px: float = 0.3
) -> Iterator[tuple[Bus, FakeRobot, list[FakeCamera]]]:
    """`fake_rig` on a loopback rig of its own: (the servo's bus, robot, cameras)."""
    with (
        loopback_rig() as (servo_bus, rig_bus),
        fake_rig(rig_bus, key, scene, seed, noise_px) as (
            robot,
            cams,
        ),
    ):
        yield servo_bus, robot, cams


@contextmanager
def servo_node_rig(
    tmp_path: Path, scene: SceneConfig | None = None, seed: int = 0
) -> Iterator[tuple[list[str], FakeRobot, list[FakeCamera]]]:
    """A fake rig connected to where a servo node will listen: (the node's network and key
    arguments, robot, cameras). The node is the hub: run it with the arguments given."""
    key = new_key()
    key_file = tmp_path / "rig.key"
    key_file.write_text(key.hex())
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rig = f"n{next(_RIGS)}-{os.getpid()}"
    args = ["--rig", rig, "--listen", endpoint, "--key-file", str(key_file)]
    with Bus(Network(rig, (), (endpoint,))) as bus, fake_rig(bus, key, scene, seed) as (r, c):
        yield args, r, c
