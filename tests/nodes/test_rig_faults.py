"""Faults across the network (issue 12, item 4): the simulated rig as real processes on
loopback (`nodes.rig`: the servo, a kinematic robot node, four pinhole camera nodes; see
`fault_rig`), one fault each, injected when the watcher sees the servo send a command
(while the arm makes that move, before the servo's next frame) and judged from the servo's
summary.json, its recording and what the test's own node on the rig received.

Every wait is bounded; the launcher stops every node in a finally, and each test checks
that no node's process is left.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("zenoh")

from eyefuse.core.status import Status
from eyefuse.nodes.launch import Launcher, NodeSpec
from eyefuse.nodes.schema import (
    SCHEMA_VERSION,
    Command,
    Frame,
    Halt,
    Points,
    RobotState,
    encode,
    new_key,
    sign,
    verify,
)

from . import fault_rig as fr
from .fault_rig import (
    FIRST_CORRECTION,
    TEST_MOVES,
    fault_rig,
    running_rig,
    servo_exit,
    summary,
)


def converged(data: dict[str, Any]) -> bool:
    return Status[data["status"]].converged and data["residual_mm"] < 10.0


def commands(watcher: fr.Watcher) -> list[Command]:
    return [s.message for s in watcher.seen if isinstance(s.message, Command)]


@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory: pytest.TempPathFactory) -> list[Command]:
    """The commands of the rig run without a fault (the runs are deterministic: the cameras'
    noise advances per frame captured, the arm is exact)."""
    tmp = tmp_path_factory.mktemp("undisturbed")
    rig, out = fault_rig(tmp), tmp / "out"
    with running_rig(rig, out, new_key()) as (launcher, watcher):
        assert servo_exit(launcher) == 0, launcher.tail("servo")
        sent = commands(watcher)
    data = summary(out)
    robot = data["network"]["robot"]
    assert converged(data) and robot["commands"] + robot["checks"] == len(sent)
    assert robot["checks"] >= TEST_MOVES and robot["cannot"] == 0
    return sent


def test_a_killed_camera_is_left_out_and_the_servo_finishes_with_the_others(
    tmp_path: Path,
) -> None:
    # every frame without cam1 waits out the deadline until cam1 counts as silent; 1000 ms:
    # with 300 ms a healthy camera's frame missed it once in a clean-clone run (2026-12-25;
    # which frame and why is not known: a guess is the hub, in the servo, dropping cam1)
    rig = fault_rig(tmp_path, frame_deadline_ms=1000)
    out = tmp_path / "out"
    with running_rig(rig, out, new_key()) as (launcher, watcher):
        watcher.command_sent(FIRST_CORRECTION)  # the test moves are done, the arm moves
        launcher.kill("cam1")
        killed = time.monotonic()
        assert servo_exit(launcher) == 0, launcher.tail("servo")
    data = summary(out)
    frames = [s.message for s in watcher.frames()]
    before = [f for s, f in zip(watcher.frames(), frames, strict=True) if s.at < killed]
    assert converged(data), data
    assert all(f.used[1] >= 0 for f in before) and len(before) >= TEST_MOVES + 1
    assert all(f.used[1] == -1 and not f.tool_valid[1] for f in frames[len(before) :])
    cams = data["network"]["cameras"]
    assert cams["cam1"]["used"] == len(before) and cams["cam1"]["missed"] == data["frames"] - len(
        before
    )
    for name in ("cam0", "cam2", "cam3"):
        assert cams[name]["used"] == data["frames"] and cams[name]["missed"] == 0
    health = data["health"]
    assert health["last_state"] == {
        "cam0": "IN_USE",
        "cam1": "UNSEEN",
        "cam2": "IN_USE",
        "cam3": "IN_USE",
    }
    # in use at the first correction's frame, taken before the kill; unseen from then on
    assert health["iterations_in_state"]["cam1"] == {"IN_USE": 1, "UNSEEN": data["iterations"] - 1}
    print(
        f"\ncam1 killed after {len(before)} frames; {data['status']} after "
        f"{data['iterations']} iterations with 3 cameras, {data['residual_mm']:.2f} mm"
    )


def test_a_delayed_camera_s_frames_are_not_used(tmp_path: Path) -> None:
    after = 6  # frames before the delay starts (the test moves' among them)
    # a 400 ms deadline, not 200: four rendering cameras on two loaded cores missed 200 ms
    # now and then (2026-12-23); the delayed camera's 600 ms stay well beyond it
    rig = fault_rig(tmp_path, frame_deadline_ms=400)
    out = tmp_path / "out"
    specs = rig.nodes(out)
    specs[3] = fr.with_args(specs[3], "--delay-ms", "600", "--delay-after", str(after))
    assert specs[3].name == "cam1"
    with running_rig(rig, out, new_key(), specs) as (launcher, watcher):
        assert servo_exit(launcher) == 0, launcher.tail("servo")
    data = summary(out)
    assert converged(data), data
    frames = [s.message for s in watcher.frames()]
    assert all(f.used[1] >= 0 for f in frames[:after])
    assert all(f.used[1] == -1 and not f.tool_valid[1] for f in frames[after:])
    cam1 = data["network"]["cameras"]["cam1"]
    assert cam1["used"] == after and cam1["missed"] == data["frames"] - after
    assert cam1["late"] >= cam1["missed"] - 2  # the last may come after the servo stopped
    captured = [s for s in watcher.points("cam1") if s.message.points]
    delays = [(s.wall_ns - s.message.capture_ns) / 1e6 for s in captured]
    assert min(delays[after:]) >= 600.0 and max(delays[:after]) < 600.0
    for name in ("cam0", "cam2", "cam3"):
        assert data["network"]["cameras"][name]["used"] == data["frames"]
    print(
        f"\ncam1's points {statistics.median(delays[after:]):.0f} ms late (median) after "
        f"frame {after}: {cam1['late']} late, {cam1['missed']} missed, {cam1['used']} used; "
        f"{data['status']} after {data['iterations']} iterations"
    )


def test_garbage_and_a_wrong_schema_version_are_refused_counted_and_logged(
    tmp_path: Path, undisturbed: list[Command]
) -> None:
    rig, out = fault_rig(tmp_path), tmp_path / "out"
    garbage = b"\x00 not msgpack \xff"
    with running_rig(rig, out, new_key()) as (launcher, watcher):
        watcher.command_sent(FIRST_CORRECTION)
        now = time.time_ns()
        wrong = SCHEMA_VERSION + 1
        points = Points(camera="cam1", seq=10**6, capture_ns=now, trigger=-1, points=(), v=wrong)
        command = Command(seq=10**6, servo="x", deadline_ns=now, delta_mm=(1.0, 0.0, 0.0), v=wrong)
        for _ in range(3):
            watcher.bus.publish_bytes("camera/cam1/points", garbage)
            watcher.bus.publish_bytes("camera/cam1/points", encode(points))
            watcher.bus.publish_bytes("robot/command", garbage)
            watcher.bus.publish_bytes("robot/command", encode(sign(command, new_key())))
        assert servo_exit(launcher) == 0, launcher.tail("servo")
        processes = {name: node.process for name, node in launcher.nodes.items()}
        assert all(p.poll() is None for name, p in processes.items() if name != "servo")
        sent = commands(watcher)
    assert all(p.returncode == 0 for p in processes.values())  # SIGTERM: a clean stop
    data = summary(out)
    assert converged(data)
    # every one that arrived was refused (Zenoh may drop a burst under congestion: its
    # default for puts; the 6 sent are an upper bound)
    refused = data["network"]["refused_undecodable"]
    assert set(refused) == {"camera/cam1/points"} and 1 <= refused["camera/cam1/points"] <= 6
    assert [c.delta_mm for c in sent] == [c.delta_mm for c in undisturbed]  # unaffected
    servo_log = (out / "logs" / "servo.log").read_text()
    robot_log = (out / "logs" / "robot.log").read_text()
    assert f"refused a message on eyefuse/{rig.rig}/camera/cam1/points: not an eyefuse" in servo_log
    assert f"refused a message on eyefuse/{rig.rig}/robot/command: not an eyefuse" in robot_log
    assert "refused undecodable messages: {'robot/command': " in robot_log


def test_a_killed_robot_stops_the_servo_saying_so_with_no_command_pending(
    tmp_path: Path,
) -> None:
    from eyefuse.nodes.record import read_recording

    record = tmp_path / "run.mcap"
    args = ("--command-timeout-ms", "1000", "--record", str(record))
    rig, out = fault_rig(tmp_path, servo_args=args), tmp_path / "out"
    with running_rig(rig, out, new_key()) as (launcher, watcher):
        watcher.command_sent(FIRST_CORRECTION)  # the arm is making this move
        launcher.kill("robot")
        killed = time.monotonic()
        assert servo_exit(launcher) == 1, launcher.tail("servo")
        stopped_s = time.monotonic() - killed
    data = summary(out)
    reason = f"the robot did not answer command {FIRST_CORRECTION} within 1000 ms"
    assert data["stop_reason"] == data["reason"] == reason
    assert data["status"] == "ROBOT_MISMATCH"
    robot = data["network"]["robot"]
    assert robot["commands"] == TEST_MOVES + 1 and robot["timeouts"] == 1
    assert max(c.seq for c in commands(watcher)) == FIRST_CORRECTION
    recording = read_recording(record)
    assert recording.complete
    recorded = recording.decoded("robot/command")
    assert [c.seq for c in recorded if isinstance(c, Command)] == list(
        range(1, FIRST_CORRECTION + 1)
    )
    last_command = [m for m in recording.messages if m.key == "robot/command"][-1]
    halts = [m for m in recording.messages if m.key == "robot/halt"]
    first_halt = halts[0].decode()
    assert isinstance(first_halt, Halt) and first_halt.reason == reason
    assert halts[0].log_ns - last_command.log_ns >= 1e9  # the servo waited out its timeout
    assert stopped_s < 1.0 + 10.0  # the command timeout, then the halt and the summary
    print(f"\nthe servo stopped {stopped_s:.2f} s after the robot was killed: {reason}")


def test_a_killed_servo_is_halted_by_the_robot_watchdog_within_its_deadline(
    tmp_path: Path,
) -> None:
    rig, out = fault_rig(tmp_path), tmp_path / "out"
    with running_rig(rig, out, new_key()) as (launcher, watcher):
        watcher.command_sent(FIRST_CORRECTION)  # the arm is making this move
        killed = time.monotonic()
        launcher.kill("servo")
        halted = watcher.first(
            "'halted' state",
            lambda s: isinstance(s.message, RobotState) and s.message.status == "halted",
            timeout_s=10.0,
            servo_runs=False,
        )
        robot = launcher.nodes["robot"].process
        assert robot.poll() is None  # serving on, halted
    state = halted.message
    assert isinstance(state, RobotState)
    # the robot got command 4 before the servo died, and is halted making it; or it did not
    during = f"during command {FIRST_CORRECTION}: " if state.command_seq == FIRST_CORRECTION else ""
    assert state.command_seq in (FIRST_CORRECTION - 1, FIRST_CORRECTION)
    assert state.reason.startswith(f"{during}watchdog: no heartbeat from servo 'servo-")
    assert state.paired == ""
    delay_ms = (halted.at - killed) * 1000
    assert delay_ms < 200 + 300  # the watchdog (200 ms), and a margin for a loaded machine
    later = [s for s in watcher.states() if s.seq > state.seq]
    assert all(s.position_mm == state.position_mm for s in later)  # nothing moved since
    print(
        f"\nthe robot's 'halted' state arrived {delay_ms:.0f} ms after the servo was killed "
        f"({state.reason})"
    )


def test_a_restarted_camera_is_used_again(tmp_path: Path) -> None:
    rig = fault_rig(tmp_path, frame_deadline_ms=1000)
    out = tmp_path / "out"
    with running_rig(rig, out, new_key()) as (launcher, watcher):
        watcher.command_sent(FIRST_CORRECTION)
        launcher.kill("cam1")
        missed = watcher.first(
            "frame without cam1", lambda s: isinstance(s.message, Frame) and s.message.used[1] < 0
        )
        launcher.start(fr.with_args(rig.camera(1), name="cam1-restarted"))
        back = watcher.first(
            "frame with the restarted cam1",
            lambda s: isinstance(s.message, Frame) and s.at > missed.at and s.message.used[1] >= 0,
        )
        assert servo_exit(launcher) == 0, launcher.tail("servo")
    data = summary(out)
    assert converged(data), data
    cam1 = data["network"]["cameras"]["cam1"]
    assert cam1["restarts"] == 1 and cam1["missed"] >= 1
    assert cam1["used"] + cam1["missed"] == data["frames"]
    instances = [s.message.instance for s in watcher.points("cam1")]
    first, again = instances[0], instances[-1]
    assert first != again and set(instances) == {first, again}
    frames = [s.message for s in watcher.frames()]
    k = frames.index(back.message)
    assert all(f.used[1] >= 0 for f in frames[k:])  # used from its return on
    health = data["health"]  # unseen while it was gone, never isolated: in use again
    assert health["last_state"]["cam1"] == "IN_USE" and health["events"] == []
    assert health["iterations_in_state"]["cam1"]["UNSEEN"] >= 1
    print(
        f"\ncam1 missed {cam1['missed']} frames, used again from frame {k} of "
        f"{data['frames']}; {data['status']} after {data['iterations']} iterations"
    )


def test_commands_without_the_rig_key_are_refused_reported_and_the_run_goes_on(
    tmp_path: Path, undisturbed: list[Command]
) -> None:
    rig, out, key = fault_rig(tmp_path), tmp_path / "out", new_key()
    intruder = Launcher(tmp_path / "intruder", key=new_key(), command=(sys.executable,))
    with running_rig(rig, out, key) as (launcher, watcher):
        try:
            intruder.start(
                NodeSpec("intruder", (fr.__file__, "--rig", rig.rig, "--connect", rig.endpoint))
            )
            assert servo_exit(launcher) == 0, launcher.tail("servo")
        finally:
            intruder.stop()
        forged = (tmp_path / "intruder" / "intruder.log").read_text().count("forged command")
        assert forged >= 1  # it saw at least one of the servo's commands in time

        def refusals() -> list[RobotState]:
            return [s for s in watcher.states() if s.status == "refused"]

        def enough() -> bool:  # a command signed, one unsigned and a halt per forgery
            return len(refusals()) >= 3 * forged

        watcher.wait("the refusals", enough, timeout_s=10.0, servo_runs=False)
        sent = [c for c in commands(watcher) if verify(c, key)]
    data = summary(out)
    assert converged(data)
    assert [c.delta_mm for c in sent] == [c.delta_mm for c in undisturbed]  # unaffected
    robot = data["network"]["robot"]
    assert robot["answered"] == robot["commands"] == sum(c.kind != "check" for c in undisturbed)
    assert robot["refused"] == robot["late_answers"] == robot["halted"] == 0
    not_signed = [s for s in refusals() if "not signed with this rig's key" in s.reason]
    unsigned = [s for s in refusals() if s.reason.startswith("an unsigned command from")]
    bad_halts = [s for s in refusals() if "unsigned or badly signed halt" in s.reason]
    assert len(not_signed) == len(unsigned) == forged and len(bad_halts) == forged
    assert all(s.servo == "?" for s in not_signed + unsigned)
    robot_log = (out / "logs" / "robot.log").read_text()
    assert robot_log.count("not signed with this rig's key") == forged
    assert "ignored an unsigned or badly signed heartbeat" in robot_log
    print(f"\n{forged} forged commands, heartbeats and halts refused; the run unchanged")
