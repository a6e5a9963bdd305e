"""The robot node in-process (its loop in a thread) against a bus on loopback.

The test plays the servo: it is the rig's hub, sends signed heartbeats from a thread,
commands and halts, and reads the node's `RobotState`s. Every wait is bounded. The
watchdog and halt delays are measured from the last heartbeat (or the halt) sent to the
"halted" state received, and printed (`pytest -s`).
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import msgspec
import numpy as np
import pytest

pytest.importorskip("zenoh")

from eyefuse.errors import ConfigError
from eyefuse.nodes.drivers import Driver, DriverError
from eyefuse.nodes.drivers.kinematic import KinematicDriver
from eyefuse.nodes.robot import RobotLimits, RobotNode, _limits
from eyefuse.nodes.schema import Command, Halt, Heartbeat, RobotState, encode, new_key, sign
from eyefuse.nodes.transport import Bus, Network
from eyefuse.sim.robot_faults import Scaled, Stalled

from . import fake_rtde
from .test_transport import free_port

KEY = new_key()
WATCHDOG_S = 0.2
TIMEOUT_S = 10.0


class Servo:
    """The test's side of the rig: signed heartbeats, commands and halts; the states seen."""

    def __init__(self, bus: Bus, name: str = "servo-a", key: bytes = KEY) -> None:
        self.bus, self.name, self.key = bus, name, key
        self.states: list[tuple[int, RobotState]] = []  # (arrival time_ns, state)
        self._changed = threading.Condition()
        self.seq = 0
        self.last_beat_ns = 0
        self._beating = threading.Event()
        self._thread: threading.Thread | None = None

    def on_state(self, key: str, message: object) -> None:
        if isinstance(message, RobotState):
            with self._changed:
                self.states.append((time.time_ns(), message))
                self._changed.notify_all()

    def wait(
        self, accept: Callable[[RobotState], bool], after: int = -1, timeout: float = TIMEOUT_S
    ) -> tuple[int, RobotState]:
        """The first (arrival, state) with seq above `after` that `accept`s."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for arrival, state in self.states:
                    if state.seq > after and accept(state):
                        return arrival, state
                left = deadline - time.monotonic()
                if left <= 0:
                    last = self.states[-1][1] if self.states else None
                    raise AssertionError(f"no such state within {timeout} s; the last: {last}")
                self._changed.wait(left)

    def last_seq(self) -> int:
        with self._changed:
            return max((s.seq for _, s in self.states), default=-1)

    def beat(self, period_s: float = 0.02) -> None:
        """Send signed heartbeats every `period_s` until `still`."""
        self._beating.set()

        def loop() -> None:
            seq = 0
            while self._beating.is_set():
                message = Heartbeat(servo=self.name, seq=seq, stamp_ns=time.time_ns())
                self.bus.publish("robot/heartbeat", sign(message, self.key))
                self.last_beat_ns = message.stamp_ns  # taken before it was sent
                seq += 1
                time.sleep(period_s)

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def still(self) -> int:
        """Stop the heartbeats; the time the last one was sent, time_ns."""
        self._beating.clear()
        if self._thread is not None:
            self._thread.join(timeout=TIMEOUT_S)
        return self.last_beat_ns

    def pair(self) -> RobotState:
        after = self.last_seq()
        self.beat()
        return self.wait(lambda s: s.paired == self.name, after)[1]

    def command(
        self,
        delta: tuple[float, float, float],
        kind: str = "move",
        force_n: float = 0.0,
        seq: int | None = None,
        deadline_s: float = 5.0,
        key: bytes | None = None,
        servo: str | None = None,
        signed: bool = True,
    ) -> RobotState:
        """Send a command and return the state that answers it."""
        if seq is None:
            self.seq += 1
            seq = self.seq
        after = self.last_seq()
        message = Command(
            seq=seq,
            servo=servo or self.name,
            deadline_ns=time.time_ns() + int(deadline_s * 1e9),
            delta_mm=delta,
            kind=kind,  # type: ignore[arg-type]
            force_n=force_n,
        )
        if signed:
            message = sign(message, key or self.key)  # type: ignore[assignment]
        self.bus.publish("robot/command", message)
        return self.wait(lambda s: s.command_seq == seq, after)[1]

    def halt(self, reason: str = "test", sender: str = "operator") -> int:
        message = sign(Halt(servo=sender, seq=0, stamp_ns=time.time_ns(), reason=reason), self.key)
        self.bus.publish("robot/halt", message)
        return time.time_ns()


@contextmanager
def robot_node(
    driver: Driver, limits: RobotLimits | None = None, watchdog_s: float = WATCHDOG_S
) -> Iterator[tuple[RobotNode, Servo]]:
    """The node serving `driver` in a thread, and the test's servo as the hub; all closed after."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rig = f"robot-{uuid.uuid4().hex[:8]}"
    hub_network = Network(rig, (endpoint,), ())
    with Bus(hub_network) as hub:
        servo = Servo(hub)
        hub.subscribe("robot/state", servo.on_state)
        with Bus(Network(rig, (), (endpoint,))) as node_bus:
            node = RobotNode(driver, node_bus, KEY, limits, watchdog_s, state_period_s=0.1)
            stop = threading.Event()
            thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
            thread.start()
            try:
                servo.wait(lambda s: True)  # the link is up
                yield node, servo
            finally:
                servo.still()
                stop.set()
                thread.join(timeout=TIMEOUT_S)
                assert not thread.is_alive(), "the node did not stop"


def test_executes_a_signed_move_and_reports_it() -> None:
    with robot_node(KinematicDriver((10.0, 20.0, 30.0))) as (_, servo):
        first = servo.wait(lambda s: True)[1]
        assert first.status == "ready" and first.paired == "" and first.command_seq == -1
        assert servo.pair().status == "ready"
        state = servo.command((1.0, 2.0, 3.0))
        assert state.status == "ready", state.reason
        assert state.position_mm == (11.0, 22.0, 33.0) and state.repeatability_mm == 0.0
        assert state.settled_ns <= state.stamp_ns and state.paired == "servo-a"
        guarded = servo.command((0.0, 0.0, 5.0), kind="guarded", force_n=5.0)
        assert guarded.status == "ready" and guarded.force_n == 0.0
        assert guarded.position_mm == (11.0, 22.0, 38.0)
        # the latest state again and again, unchanged, for late joiners
        arrival = servo.wait(lambda s: s.seq == guarded.seq)[0]
        again = [
            a for a, s in servo.states if s.seq == guarded.seq and encode(s) == encode(guarded)
        ]
        deadline = time.monotonic() + TIMEOUT_S
        while len(again) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
            again = [a for a, s in servo.states if s.seq == guarded.seq]
        assert len(again) >= 3 and again[0] == arrival


def test_refuses_what_it_must_and_says_why() -> None:
    limits = RobotLimits(20.0, (-100.0, -100.0, -100.0), (100.0, 100.0, 100.0), 150.0)
    with robot_node(KinematicDriver((90.0, 0.0, 0.0)), limits) as (node, servo):
        servo.pair()
        assert servo.command((1.0, 0.0, 0.0), seq=5).status == "ready"
        cases = [
            ({"signed": False}, r"unsigned command from 'servo-a'"),
            ({"key": new_key()}, r"not signed with this rig's key"),
            ({"seq": 5}, r"seq 5 is not above 5, the last executed from 'servo-a'"),
            ({"seq": 3}, r"seq 3 is not above 5"),
            ({"deadline_s": -0.05}, r"past its deadline by \d+\.\d ms"),
            ({"deadline_s": 60.0}, r"a deadline 60\.0 s ahead, beyond 10 s"),
            ({"servo": "intruder"}, r"from servo 'intruder': the robot is paired with 'servo-a'"),
            ({"delta": (30.0, 0.0, 0.0)}, r"the step of 30\.00 mm exceeds the limit 20 mm"),
            ({"delta": (15.0, 0.0, 0.0)}, r"x = 106\.00 is outside \[-100, 100\]"),
            ({"delta": (math.nan, 0.0, 0.0)}, r"the move \(nan, 0\.00, 0\.00\) mm is not finite"),
            ({"kind": "guarded", "force_n": 0.0}, r"a guarded move needs a contact force > 0 N"),
            ({"kind": "guarded", "delta": (0.0, 0.0, 0.0), "force_n": 3.0}, r"needs a direction"),
        ]
        for i, (change, reason) in enumerate(cases):
            kwargs: dict = {"delta": (1.0, 0.0, 0.0), "seq": 100 + i} | change
            state = servo.command(**kwargs)
            assert state.status == "refused" and re.search(reason, state.reason), (change, state)
            assert state.position_mm == (91.0, 0.0, 0.0)  # nothing moved
        # not a command on robot/command, garbage and a wrong schema version: no crash
        servo.bus.publish("robot/command", Heartbeat(servo="x", seq=0, stamp_ns=1))
        servo.wait(lambda s: "is not a command" in s.reason)
        servo.bus.publish_bytes("robot/command", b"\x00garbage")
        wrong = msgspec.msgpack.encode({"type": "command", "v": 99, "seq": 1})
        servo.bus.publish_bytes("robot/command", wrong)
        unsigned_halt = Halt(servo="operator", seq=0, stamp_ns=time.time_ns())
        servo.bus.publish("robot/halt", unsigned_halt)
        servo.wait(lambda s: "unsigned or badly signed halt" in s.reason)
        state = servo.command((-1.0, 0.0, 0.0), seq=200)  # still serving, not halted
        assert state.status == "ready" and state.position_mm == (90.0, 0.0, 0.0)
        assert sum(node.bus.stats.refused.values()) >= 2


class _Reach(KinematicDriver):
    """Cannot move up; its arm cannot be asked once (a lost link)."""

    def __init__(self, start_mm: tuple[float, float, float]) -> None:
        super().__init__(start_mm)
        self.lost_once = True

    def reach_problem(self, delta_mm: np.ndarray) -> str | None:
        if delta_mm[2] < 0 and self.lost_once:
            self.lost_once = False
            raise DriverError("the link to the arm is lost")
        return "above the arm's reach" if delta_mm[2] > 0 else None


def test_answers_a_check_without_moving_and_says_why_it_could_not() -> None:
    """A "check" moves nothing and says whether the move would be made: the box from where
    the driver says it is, and the driver's reach; a check longer than a step is not
    refused (the servo makes a long move in pieces); it is authorized as a move is."""
    limits = RobotLimits(20.0, (-100.0, -100.0, -100.0), (100.0, 100.0, 100.0), 150.0)
    with robot_node(_Reach((90.0, 0.0, 0.0)), limits) as (_, servo):
        servo.pair()
        can = servo.command((-50.0, 0.0, 0.0), kind="check")
        assert can.status == "ready" and can.feasible and can.reason == ""
        cases = [
            ((15.0, 0.0, 0.0), r"x = 105\.00 is outside \[-100, 100\]"),
            ((0.0, 0.0, 5.0), r"^above the arm's reach$"),
            ((math.nan, 0.0, 0.0), r"the move \(nan, 0\.00, 0\.00\) mm is not finite"),
        ]
        for delta, reason in cases:
            state = servo.command(delta, kind="check")
            assert state.status == "ready" and not state.feasible, (delta, state)
            assert re.search(reason, state.reason), (delta, state.reason)
        lost = servo.command((0.0, 0.0, -5.0), kind="check")
        assert lost.status == "fault" and "the link to the arm is lost" in lost.reason
        assert servo.command((0.0, 0.0, -5.0), kind="check").feasible
        forged = servo.command((1.0, 0.0, 0.0), kind="check", key=new_key())
        assert forged.status == "refused" and forged.servo == "?"
        stale = servo.command((1.0, 0.0, 0.0), kind="check", seq=1)
        assert stale.status == "refused" and "is not above" in stale.reason
        assert all(s.position_mm == (90.0, 0.0, 0.0) for _, s in servo.states)  # none moved
        moved = servo.command((1.0, 0.0, 0.0))
        assert moved.status == "ready" and moved.feasible and moved.position_mm == (91.0, 0.0, 0.0)


def test_random_commands_never_move_it_wrongly_and_each_is_answered() -> None:
    """200 commands drawn at random (seeded): every kind, finite and not, long and short,
    good and bad forces, seqs, deadlines, keys and senders. Each is answered; a check or
    a refused command moves nothing; an executed move moves by exactly its delta to a
    target inside the box, no longer than the step limit; the node serves on."""
    rng = np.random.default_rng(12)
    lo, hi = (-100.0, -100.0, -100.0), (100.0, 100.0, 100.0)
    limits = RobotLimits(40.0, lo, hi, 150.0)
    counts = {"ready": 0, "refused": 0, "checks": 0, "cannot": 0}
    with robot_node(KinematicDriver((0.0, 0.0, 0.0)), limits) as (_, servo):
        position = np.asarray(servo.pair().position_mm)
        for i in range(200):
            delta = rng.normal(0.0, 30.0, 3)
            if rng.random() < 0.1:
                delta[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf, 1e9])
            kind = str(rng.choice(["move", "move", "guarded", "check", "check"]))
            change: dict = {}
            draw = rng.random()
            if draw < 0.05:
                change = {"key": new_key()}
            elif draw < 0.08:
                change = {"signed": False}
            elif draw < 0.11:
                change = {"servo": "intruder"}
            elif draw < 0.14:
                change = {"seq": max(servo.seq, 1)}  # a replay of the last seq
            elif draw < 0.17:
                change = {"deadline_s": float(rng.choice([-1.0, 60.0]))}
            force = float(rng.choice([5.0, 5.0, 0.0, -1.0, np.nan]))
            sent = (float(delta[0]), float(delta[1]), float(delta[2]))
            state = servo.command(sent, kind=kind, force_n=force, **change)
            moved = np.asarray(state.position_mm) - position
            if kind == "check" and state.status == "ready":
                counts["checks"] += 1
                counts["cannot"] += not state.feasible
                inside = np.all(np.isfinite(delta)) and np.all(np.abs(position + delta) <= 100.0)
                assert state.feasible == inside, (i, delta, state)
            if state.status == "ready" and kind != "check":
                counts["ready"] += 1
                # a guarded move too: the point arm travels its whole delta, touching nothing
                np.testing.assert_allclose(moved, delta, atol=1e-9, err_msg=str(i))
                assert np.linalg.norm(delta) <= 40.0 and np.all(np.abs(state.position_mm) <= 100.0)
            else:
                counts["refused"] += state.status == "refused"
                assert np.all(moved == 0.0), (i, kind, change, state)
            position = np.asarray(state.position_mm)
        final = servo.command((0.0, 0.0, 0.0), kind="check")
        assert final.status == "ready" and final.feasible  # still serving
    # the draw exercised every branch (a seed that did not would say so here)
    assert counts["ready"] >= 10 and counts["refused"] >= 20
    assert counts["checks"] >= 20 and counts["cannot"] >= 3, counts
    print(f"\nrandom commands: {counts}")


def test_a_state_names_the_servo_whose_command_it_answers() -> None:
    """So that no servo takes the answer to another sender's command with its seq for its
    own; a command whose signature does not verify has no known sender: "?"."""
    with robot_node(KinematicDriver()) as (_, servo):
        servo.pair()
        assert servo.command((1.0, 0.0, 0.0), seq=1).servo == "servo-a"
        other = servo.command((1.0, 0.0, 0.0), seq=2, servo="servo-b")  # signed, not paired
        assert other.status == "refused" and other.servo == "servo-b"
        for forged in ({"key": new_key()}, {"signed": False}):
            state = servo.command((1.0, 0.0, 0.0), seq=2, **forged)  # claims servo-a's id
            assert state.status == "refused" and state.servo == "?", forged
        assert servo.command((1.0, 0.0, 0.0), seq=2).servo == "servo-a"


def test_refuses_a_driver_too_fast_for_the_limit() -> None:
    limits = RobotLimits(max_speed_mm_s=50.0)
    with robot_node(KinematicDriver(speed_mm_s=100.0), limits) as (_, servo):
        servo.pair()
        state = servo.command((1.0, 0.0, 0.0))
        assert state.status == "refused"
        assert "the driver would move at 100.0 mm/s, above the limit 50 mm/s" in state.reason


def test_watchdog_halts_within_the_deadline_and_the_servo_pairs_anew() -> None:
    with robot_node(KinematicDriver()) as (_, servo):
        servo.pair()
        assert servo.command((1.0, 0.0, 0.0)).status == "ready"
        after = servo.last_seq()
        last_beat = servo.still()
        arrival, halted = servo.wait(lambda s: s.status == "halted", after)
        delay_s = (arrival - last_beat) / 1e9
        print(f"\nwatchdog {WATCHDOG_S * 1000:.0f} ms: halted {delay_s * 1000:.1f} ms after the")
        print(" last heartbeat was sent")
        assert 0.9 * WATCHDOG_S <= delay_s < 3 * WATCHDOG_S  # 0.9: the clocks' jitter
        assert halted.reason.startswith("watchdog: no heartbeat from servo 'servo-a' for")
        assert halted.paired == ""
        refused = servo.command((1.0, 0.0, 0.0))
        assert refused.status == "refused"
        assert refused.reason.startswith("no servo is paired (halted: watchdog")
        servo.pair()  # its heartbeats stopped for a watchdog period: it may pair anew
        state = servo.command((1.0, 0.0, 0.0))
        assert state.status == "ready" and state.position_mm == (2.0, 0.0, 0.0)


def test_a_halt_interrupts_a_move_and_only_a_quiet_servo_lets_another_pair() -> None:
    arm = KinematicDriver(speed_mm_s=20.0, time_scale=1.0)  # 20 mm take a second
    with robot_node(arm) as (node, servo):
        servo.pair()
        seq = servo.seq + 1
        result: list[RobotState] = []
        mover = threading.Thread(target=lambda: result.append(servo.command((20.0, 0.0, 0.0))))
        mover.start()
        time.sleep(0.3)
        sent = servo.halt("operator pressed stop")
        mover.join(timeout=TIMEOUT_S)
        arrival = next(a for a, s in servo.states if s.command_seq == seq)
        state = result[0]
        print(f"\nhalt: the arm stopped and reported {(arrival - sent) / 1e6:.1f} ms after the")
        print(f" Halt was sent, at x = {state.position_mm[0]:.2f} mm of 20")
        assert state.status == "halted" and 2.0 < state.position_mm[0] < 18.0
        assert "halt from 'operator': operator pressed stop" in state.reason
        assert (arrival - sent) / 1e9 < 3 * WATCHDOG_S
        # the servo still beats: nothing executes, and no other servo can pair
        assert servo.command((1.0, 0.0, 0.0)).reason.startswith("no servo is paired (halted")
        other = Servo(servo.bus, "servo-b")
        servo.bus.subscribe("robot/state", other.on_state)
        other.beat()
        time.sleep(3 * WATCHDOG_S)
        assert node.latest is not None and node.latest.paired == ""
        servo.still()  # the old servo goes quiet: the new one pairs
        other.wait(lambda s: s.paired == "servo-b")
        moved = other.command((1.0, 0.0, 0.0))
        assert moved.status == "ready", moved.reason
        assert moved.position_mm[0] == pytest.approx(state.position_mm[0] + 1.0)
        other.still()


def test_the_watchdog_interrupts_a_move() -> None:
    arm = KinematicDriver(speed_mm_s=20.0, time_scale=1.0)
    with robot_node(arm) as (_, servo):
        servo.pair()
        seq = servo.seq + 1
        result: list[RobotState] = []
        mover = threading.Thread(target=lambda: result.append(servo.command((20.0, 0.0, 0.0))))
        mover.start()
        time.sleep(0.2)
        last_beat = servo.still()
        mover.join(timeout=TIMEOUT_S)
        state = result[0]
        arrival = next(a for a, s in servo.states if s.command_seq == seq)
        print(f"\nwatchdog mid-move: halted {(arrival - last_beat) / 1e6:.1f} ms after the last")
        print(f" heartbeat, at x = {state.position_mm[0]:.2f} mm of 20")
        assert state.status == "halted" and state.reason.startswith("during command")
        assert "watchdog" in state.reason and 2.0 < state.position_mm[0] < 18.0
        assert (arrival - last_beat) / 1e9 < 3 * WATCHDOG_S


@pytest.mark.parametrize(("fault", "x"), [(Scaled(2.0), 2.0), (Stalled(), 0.0)])
def test_a_robot_fault_is_reported_as_the_arm_did_it(fault: object, x: float) -> None:
    with robot_node(KinematicDriver(fault=fault)) as (_, servo):  # type: ignore[arg-type]
        servo.pair()
        state = servo.command((1.0, 0.0, 0.0))
        assert state.status == "ready" and state.position_mm == (x, 0.0, 0.0)


class _Flaky(KinematicDriver):
    """Fails its first two moves (a driver error, then a bug)."""

    def __init__(self) -> None:
        super().__init__()
        self.errors: list[Exception] = [DriverError("the arm is out of reach"), ZeroDivisionError()]

    def move(self, delta_mm: np.ndarray) -> None:
        if self.errors:
            raise self.errors.pop(0)
        super().move(delta_mm)


def test_a_driver_exception_is_a_fault_and_the_node_goes_on() -> None:
    with robot_node(_Flaky()) as (_, servo):
        servo.pair()
        first = servo.command((1.0, 0.0, 0.0))
        assert first.status == "fault" and first.reason == "DriverError: the arm is out of reach"
        assert servo.command((1.0, 0.0, 0.0)).status == "fault"
        state = servo.command((1.0, 0.0, 0.0))
        assert state.status == "ready" and state.position_mm == (1.0, 0.0, 0.0)


@pytest.mark.scene
def test_the_scene_driver_behind_the_node() -> None:
    from eyefuse.nodes.drivers.scene import SceneDriver
    from eyefuse.scene.config import SceneConfig

    config = SceneConfig()
    with robot_node(SceneDriver(config)) as (_, servo):
        servo.pair()
        far = servo.command((0.0, 0.0, 2000.0), kind="check")  # 2 m up: beyond the PUMA
        assert far.status == "ready" and not far.feasible and "cannot reach" in far.reason
        assert servo.command((5.0, 0.0, -3.0), kind="check").feasible
        state = servo.command((5.0, 0.0, -3.0))
        assert state.status == "ready" and len(state.joints) == 6
        np.testing.assert_allclose(
            state.position_mm, np.add(config.start_mm, (5, 0, -3)), atol=0.05
        )
        down = servo.command((0.0, 0.0, 2.0), kind="guarded", force_n=config.contact_force_n)
        assert down.status == "ready" and down.force_n < config.contact_force_n
        assert down.position_mm[2] == pytest.approx(state.position_mm[2] + 2.0, abs=0.1)


def test_the_ur_driver_behind_the_node_faults_and_recovers() -> None:
    from eyefuse.nodes.drivers.ur import URDriver

    host = f"ur-{uuid.uuid4().hex[:8]}"
    controller = fake_rtde.Controller(host)
    arm = URDriver(
        host,
        speed_mm_s=100.0,
        acceleration_mm_s2=1000.0,
        reconnect_wait_s=0.01,
        control_factory=fake_rtde.RTDEControlInterface,
        receive_factory=fake_rtde.RTDEReceiveInterface,
    )
    try:
        with robot_node(arm) as (_, servo):
            servo.pair()
            state = servo.command((5.0, 0.0, 0.0))
            assert state.status == "ready" and state.repeatability_mm == 0.1
            np.testing.assert_allclose(state.position_mm, (405.0, -100.0, 300.0), atol=0.2)
            # the controller's safety limits answer a check (the stand-in's: |z| < 1.5 m)
            moves = sum(call[1] == "moveL" for call in fake_rtde.CALLS)
            assert servo.command((0.0, 0.0, 100.0), kind="check").feasible
            far = servo.command((0.0, 0.0, 1300.0), kind="check")
            assert far.status == "ready" and not far.feasible
            assert "outside its safety limits" in far.reason
            assert sum(call[1] == "moveL" for call in fake_rtde.CALLS) == moves  # none moved
            controller.protective_stop(after_s=0.1)
            stopped = servo.command((0.0, 50.0, 0.0))
            assert stopped.status == "fault" and "protective stop" in stopped.reason
            assert "protective stop" in servo.command((0.0, 1.0, 0.0)).reason
            controller.clear_protective_stop()
            assert servo.command((0.0, 1.0, 0.0)).status == "ready"
            threading.Timer(0.1, controller.drop_link, kwargs={"reachable": True}).start()
            lost = servo.command((0.0, 50.0, 0.0))
            assert lost.status == "fault" and "lost the connection" in lost.reason
            back = servo.command((1.0, 0.0, 0.0))
            assert back.status == "ready", back.reason
    finally:
        fake_rtde.CONTROLLERS.pop(host, None)


def test_a_ur_arm_needs_a_workspace_box() -> None:
    class Args:
        workspace_min_mm = workspace_max_mm = None
        driver, max_step_mm, max_speed_mm_s, max_deadline_ms = "ur", 10.0, 100.0, 1000.0

    with pytest.raises(ConfigError, match="a box for a real arm"):
        _limits(Args())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="min < max"):
        RobotLimits(workspace_min_mm=(0.0, 0.0, 0.0), workspace_max_mm=(1.0, -1.0, 1.0))


def test_the_command_line_node_serves_and_stops_cleanly_on_sigterm() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rig = f"cli-{uuid.uuid4().hex[:8]}"
    src = Path(__file__).resolve().parents[2] / "src"
    env = os.environ | {"EYEFUSE_RIG_KEY": KEY.hex(), "PYTHONPATH": str(src)}
    command = [sys.executable, "-m", "eyefuse.cli", "node", "robot", "--driver", "kinematic"]
    command += ["--start-mm", "1,2,3", "--rig", rig, "--connect", endpoint]
    command += ["--state-period-ms", "100", "--log-level", "WARNING"]
    with Bus(Network(rig, (endpoint,), ())) as hub:
        servo = Servo(hub)
        hub.subscribe("robot/state", servo.on_state)
        process = subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True)
        try:
            servo.wait(lambda s: True, timeout=30.0)
            servo.pair()
            assert servo.command((1.0, 0.0, 0.0)).position_mm == (2.0, 2.0, 3.0)
            after = servo.last_seq()
            process.send_signal(signal.SIGTERM)
            last = servo.wait(lambda s: s.status == "halted", after)[1]
            assert last.reason == "the robot node is shutting down"
            assert process.wait(timeout=TIMEOUT_S) == 0
        finally:
            servo.still()
            if process.poll() is None:
                process.kill()
                process.wait(timeout=TIMEOUT_S)
            stderr = process.stderr.read() if process.stderr else ""
        assert "Traceback" not in stderr, stderr


def test_the_robot_node_has_a_help(capsys: pytest.CaptureFixture[str]) -> None:
    from eyefuse.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(["node", "robot", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--watchdog-ms" in out and "--workspace-min-mm" in out and "not yet run" in out
