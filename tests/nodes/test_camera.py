"""The camera node in-process against a bus on loopback: triggers, free-running, faults."""

from __future__ import annotations

import argparse
import importlib.util
import logging
import os
import queue
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("cv2")

import cv2

from eyefuse.cli import main
from eyefuse.nodes.camera import CameraNode, CameraSettings
from eyefuse.nodes.cli import KEY_ENV
from eyefuse.nodes.schema import Image, Points, RobotState, Trigger, new_key, sign, verify
from eyefuse.nodes.sources import Capture, FolderSource, PinholeSource, SourceError, VideoSource
from eyefuse.nodes.transport import Bus, Network
from eyefuse.sim.placements import paper6_cameras
from eyefuse.vision.marks import ManualMarks, MarkTracker

from .test_sources import frame, write_video
from .test_transport import free_port

BOUND_S = 10.0  # no test waits longer than this for anything
KEY = new_key()  # the rig key of every camera node here


def robot_state(seq: int, position=(10.0, -20.0, 30.0), joints=()) -> RobotState:
    now = time.time_ns()
    state = RobotState(
        seq=seq, stamp_ns=now, settled_ns=now, position_mm=position, joints=tuple(joints)
    )
    return sign(state, KEY)


def trigger(seq: int, state_seq: int) -> Trigger:
    return sign(Trigger(seq=seq, state_seq=state_seq, stamp_ns=time.time_ns()), KEY)


class Inbox:
    """What the harness receives from the camera."""

    def __init__(self, bus: Bus, name: str = "cam0") -> None:
        self.points: queue.Queue[Points] = queue.Queue()
        self.images: queue.Queue[Image] = queue.Queue()
        bus.subscribe(f"camera/{name}/points", lambda _k, m: self.points.put(m))  # type: ignore[arg-type]
        bus.subscribe(f"camera/{name}/image", lambda _k, m: self.images.put(m))  # type: ignore[arg-type]

    def next(self, timeout: float = BOUND_S) -> Points:
        return self.points.get(timeout=timeout)

    def answer(self, trigger_seq: int) -> Points:
        """The first Points answering `trigger_seq` (earlier answers are skipped)."""
        deadline = time.monotonic() + BOUND_S
        while True:
            p = self.next(max(deadline - time.monotonic(), 0.01))
            if p.trigger == trigger_seq:
                return p


@contextmanager
def rig() -> Iterator[tuple[Network, Bus, Bus]]:
    """A hub bus for the test (servo and robot) and a bus for the camera, linked."""
    net = Network(f"cam-{uuid.uuid4().hex[:8]}", (), (f"tcp/127.0.0.1:{free_port()}",))
    with Bus(net.hub()) as harness, Bus(net) as camera:
        probe: queue.Queue[object] = queue.Queue()
        harness.subscribe("probe", lambda _k, m: probe.put(m))
        deadline = time.monotonic() + BOUND_S
        while probe.empty():  # until the link is up both ways
            assert time.monotonic() < deadline, "the buses did not link"
            camera.publish("probe", trigger(0, 0))
            time.sleep(0.05)
        yield net, harness, camera


@contextmanager
def running(node: CameraNode) -> Iterator[dict[str, int]]:
    """The node's loop in a thread, stopped and joined on exit (also on failure)."""
    stop = threading.Event()
    result: dict[str, int] = {}
    thread = threading.Thread(target=lambda: result.update(rc=node.run(stop)), daemon=True)
    thread.start()
    try:
        yield result
    finally:
        stop.set()
        thread.join(BOUND_S)
        assert not thread.is_alive(), "the camera loop did not stop"


def pinhole_node(bus: Bus, **settings) -> CameraNode:
    source = PinholeSource(0, seed=3, noise_px=0.0)
    return CameraNode(bus, source, CameraSettings("cam0", duration_s=30.0, **settings), key=KEY)


def wait_for_state(node: CameraNode, harness: Bus, state: RobotState) -> None:
    deadline = time.monotonic() + BOUND_S
    while node.inbox.state is None or node.inbox.state.seq < state.seq:
        assert time.monotonic() < deadline, "the camera never got the robot state"
        harness.publish("robot/state", state)
        time.sleep(0.02)


def test_a_pinhole_camera_answers_each_trigger_with_the_state_it_asks_for():
    camera = paper6_cameras(6)[0]
    with rig() as (_, harness, bus):
        inbox = Inbox(harness)
        node = pinhole_node(bus, state_timeout_s=0.3)
        with running(node) as result:
            s0 = robot_state(0, (10.0, -20.0, 30.0))
            wait_for_state(node, harness, s0)
            harness.publish("servo/trigger", trigger(0, 0))
            p = inbox.answer(0)
            assert p.camera == "cam0" and p.seq == 0 and p.capture_ns >= s0.settled_ns
            tool, target = p.points
            assert (tool.name, target.name) == ("tool", "target")
            assert tool.valid and target.valid
            expected, _ = camera.project(np.array([s0.position_mm, (0.0, 0.0, 0.0)]))
            np.testing.assert_allclose([tool.u, tool.v], expected[0])
            np.testing.assert_allclose([target.u, target.v], expected[1])

            # state 1 never comes: after the state timeout, invalid points answer trigger 1
            t0 = time.monotonic()
            harness.publish("servo/trigger", trigger(1, 1))
            late = inbox.answer(1)
            assert time.monotonic() - t0 >= 0.25
            assert not late.points[0].valid and np.isnan(late.points[0].u)

            # state 1 comes while the camera waits for it: the frame shows it
            harness.publish("servo/trigger", trigger(2, 1))
            time.sleep(0.05)
            s1 = robot_state(1, (-40.0, 5.0, 12.0))
            harness.publish("robot/state", s1)
            p2 = inbox.answer(2)
            expected, _ = camera.project(np.array([s1.position_mm]))
            np.testing.assert_allclose([p2.points[0].u, p2.points[0].v], expected[0])
            assert p2.seq == 2
        assert result["rc"] == 0


def test_max_frames_counts_captured_frames_and_a_delay_holds_points_back():
    with rig() as (_, harness, bus):
        inbox = Inbox(harness)
        node = pinhole_node(bus, max_frames=2, delay_s=0.2, delay_after=1)
        with running(node) as result:
            wait_for_state(node, harness, robot_state(0))
            probe = sign(Trigger(seq=1, state_seq=0, stamp_ns=time.time_ns(), probe=True), KEY)
            harness.publish("servo/trigger", probe)
            assert inbox.answer(1).points == ()  # captures nothing, counts for nothing
            harness.publish("servo/trigger", trigger(2, 0))
            first = inbox.answer(2)
            harness.publish("servo/trigger", trigger(3, 0))
            delayed = inbox.answer(3)
            arrived = time.time_ns()
        assert result["rc"] == 0 and node.frames == 2 and node.seq == 3
    assert first.points[0].valid and delayed.points[0].valid
    assert arrived - delayed.capture_ns >= 0.2e9  # held back, stamped when captured


def test_garbage_and_wrong_messages_on_its_subscriptions_do_not_stop_it():
    with rig() as (_, harness, bus):
        inbox = Inbox(harness)
        node = pinhole_node(bus)
        with running(node):
            wait_for_state(node, harness, robot_state(0))
            for key in ("servo/trigger", "robot/state"):
                harness.publish_bytes(key, b"\x00garbage\xff")
                harness.publish_bytes(key, b"")
                harness.publish(key, Points(camera="x", seq=0, capture_ns=0, trigger=0, points=()))
            future = Trigger(seq=7, state_seq=0, stamp_ns=time.time_ns() + 3600 * 10**9)
            harness.publish("servo/trigger", sign(future, KEY))
            forged = Trigger(seq=8, state_seq=0, stamp_ns=time.time_ns())
            harness.publish("servo/trigger", forged)  # unsigned
            harness.publish("servo/trigger", sign(forged, new_key()))  # another rig's key
            harness.publish(
                "robot/state", sign(robot_state(99, position=(0.0, 0.0, 0.0)), new_key())
            )
            t = trigger(1, 0)
            harness.publish("servo/trigger", t)
            answer = inbox.answer(1)  # the forged trigger 8 was not answered: 1 is the first
            assert answer.points[0].valid and verify(answer, KEY)  # signed with the rig key
            harness.publish("servo/trigger", t)  # the same trigger again: not answered
            harness.publish("servo/trigger", trigger(2, 0))
            assert inbox.answer(2).seq == 1  # one frame per trigger, 1 was not answered twice
            deadline = time.monotonic() + BOUND_S
            while sum(bus.stats.refused.values()) < 4 and time.monotonic() < deadline:
                time.sleep(0.02)
        assert bus.stats.refused["servo/trigger"] == 2 and bus.stats.refused["robot/state"] == 2
        dropped = node.inbox.dropped
        assert dropped["stale trigger"] == 1 and dropped["trigger from the future"] == 1
        assert dropped["a Points on servo/trigger"] == 1 and dropped["a Points on robot/state"] == 1
        assert dropped["a Trigger not signed with the rig key"] == 2
        assert dropped["a RobotState not signed with the rig key"] == 1
        assert node.inbox.state is not None and node.inbox.state.seq == 0  # not the forged 99


def test_a_free_running_folder_camera_publishes_every_frame_and_survives_bad_images(tmp_path):
    images = {
        "000.png": frame(0),
        "001.png": frame(1),
        "003.png": np.zeros((240, 320, 3), np.uint8),  # black
        "004.png": frame(2, size=(160, 120)),  # another size
        "005.png": frame(3),
    }
    for name, image in images.items():
        cv2.imwrite(str(tmp_path / name), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    (tmp_path / "002.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")
    with rig() as (_, harness, bus):
        inbox = Inbox(harness)
        node = CameraNode(
            bus, FolderSource(tmp_path), CameraSettings("cam0", image_rate_hz=1e6), key=KEY
        )
        assert node.run() == 0  # the folder ends: the node stops by itself
        got = [inbox.next() for _ in range(6)]
        image = inbox.images.get(timeout=BOUND_S)
    assert [p.seq for p in got] == list(range(6)) and {p.trigger for p in got} == {-1}
    assert [p.points[0].valid for p in got] == [False, True, False, False, False, True]
    assert [p.points[1].valid for p in got] == [False, True, False, False, False, True]
    assert [p.width for p in got] == [320, 320, 0, 320, 160, 320]
    stamps = [p.capture_ns for p in got]
    assert stamps == sorted(stamps)
    assert got[1].points[0].score > 0.9
    np.testing.assert_allclose(got[5].points[0].u - got[1].points[0].u, 4.0, atol=0.2)
    jpeg = cv2.imdecode(np.frombuffer(image.jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert image.camera == "cam0" and jpeg.shape == (240, 320, 3)
    assert verify(image, KEY) and not verify(image, new_key())  # signed like its points


def test_a_video_camera_with_given_marks_stops_at_max_frames(tmp_path):
    path = tmp_path / "clip.avi"
    write_video(path, 12)
    tracker = MarkTracker(manual=ManualMarks((80.0, 90.0), (220.0, 150.0), 15))
    with rig() as (_, harness, bus):
        inbox = Inbox(harness)
        source = VideoSource(str(path))
        try:
            node = CameraNode(bus, source, CameraSettings("cam0", max_frames=4), tracker, key=KEY)
            assert node.run() == 0
        finally:
            source.close()
        got = [inbox.next() for _ in range(4)]
        time.sleep(0.1)
        assert inbox.points.empty()
    tool_u = [p.points[0].u for p in got]
    assert np.isnan(tool_u[0]) and all(p.points[0].valid for p in got[1:])
    np.testing.assert_allclose(np.diff(tool_u[1:]), 2.0, atol=0.2)


class Failing:
    """A free-running source that delivers two frames, a broken one, then fails."""

    name = "video 'flaky'"
    triggered = False
    mark_first = False

    def __init__(self) -> None:
        self.n = 0

    def capture(self, state: RobotState | None) -> Capture | None:
        self.n += 1
        if self.n == 3:
            return Capture(time.time_ns(), problem="frame 2 did not decode")
        if self.n > 3:
            raise SourceError("video 'flaky' stopped delivering frames after 3")
        return Capture(time.time_ns(), frame(self.n))

    def close(self) -> None:
        pass


def test_a_source_that_fails_gives_invalid_points_then_a_clear_error(caplog):
    with rig() as (_, harness, bus):
        inbox = Inbox(harness)
        node = CameraNode(bus, Failing(), CameraSettings("cam0"), key=KEY)
        with caplog.at_level(logging.WARNING, logger="eyefuse.nodes.camera"):
            assert node.run() == 1
        got = [inbox.next() for _ in range(3)]
    assert [p.points[0].valid for p in got] == [False, True, False]
    messages = [r.getMessage() for r in caplog.records]
    assert any("frame 2 did not decode" in m for m in messages)
    assert any("video 'flaky' stopped delivering frames after 3" in m for m in messages)


@pytest.mark.parametrize(
    ("extra", "says"),
    [
        (["--source", "video:/nonexistent/clip.mp4"], "video '/nonexistent/clip.mp4' cannot be"),
        (["--source", "webcam"], "--source = 'webcam' is not allowed"),
        (["--source", "pinhole", "--jpeg-quality", "0"], "--jpeg-quality = 0"),
        (["--source", "pinhole", "--mark-tool", "1,2"], "--mark-tool/--mark-target"),
        (["--source", "pinhole", "--index", "9"], "--index = 9"),
        (["--source", "pinhole", "--name", "a/b"], "--name = 'a/b'"),
    ],
)
def test_the_command_refuses_bad_options_naming_them(capsys, monkeypatch, extra, says):
    monkeypatch.setenv(KEY_ENV, KEY.hex())
    args = ["node", "camera", "--name", "c", "--connect", "tcp/127.0.0.1:1", *extra]
    assert main(args) == 2
    assert says in capsys.readouterr().err


def test_a_camera_without_the_rig_key_is_refused_before_its_source_opens(capsys, monkeypatch):
    """Its points would be refused by the servo: it must hold the key to sign them."""
    monkeypatch.delenv(KEY_ENV, raising=False)
    args = ["node", "camera", "--name", "c", "--connect", "tcp/127.0.0.1:1", "--source", "pinhole"]
    assert main(args) == 2
    assert "the rig key" in capsys.readouterr().err


def test_sigterm_stops_a_camera_process_cleanly():
    """A real process: it answers over the bus, then SIGTERM ends it with exit code 0."""
    net = Network(f"cam-{uuid.uuid4().hex[:8]}", (), (f"tcp/127.0.0.1:{free_port()}",))
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2] / "src"), KEY_ENV: KEY.hex()}
    command = [sys.executable, "-m", "eyefuse.cli", "node", "camera", "--name", "cam0",
               "--source", "pinhole", "--rig", net.rig, "--connect", net.connect[0],
               "--duration", "60"]  # fmt: skip
    with Bus(net.hub()) as harness:
        inbox = Inbox(harness)
        process = subprocess.Popen(command, env=env, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 2 * BOUND_S
            answered = None
            while answered is None and time.monotonic() < deadline:
                harness.publish("robot/state", robot_state(0))
                harness.publish("servo/trigger", trigger(0, 0))
                try:
                    answered = inbox.next(timeout=0.3)
                except queue.Empty:
                    assert process.poll() is None, process.stderr.read()  # type: ignore[union-attr]
            assert answered is not None and answered.points[0].valid
            process.terminate()
            _, err = process.communicate(timeout=BOUND_S)
        finally:
            if process.poll() is None:
                process.kill()
                process.communicate()
    assert process.returncode == 0, err
    assert "stopped after" in err


@pytest.mark.scene
def test_a_scene_camera_node_tracks_what_the_scene_world_tracks(monkeypatch):
    """Camera j of a node rig, triggered at the arm's start, reports SceneWorld's pixels."""
    monkeypatch.setenv(KEY_ENV, KEY.hex())
    if importlib.util.find_spec("mujoco") is None:  # not importorskip: MUJOCO_GL first
        pytest.skip("needs mujoco (the scene extra)")
    from eyefuse.nodes import camera as camera_node
    from eyefuse.nodes.cli import add_parser
    from eyefuse.scene.config import DemoConfig
    from eyefuse.scene.world import SceneWorld

    config = DemoConfig()
    with SceneWorld(config.scene, np.random.default_rng(5), config.tracking) as world:
        joints = tuple(float(q) for q in world.data.qpos)
        expected = world.observe()
    j = 1
    with rig() as (net, harness, _):
        parser = argparse.ArgumentParser()
        add_parser(parser.add_subparsers(dest="command"))
        options = f"--name cam0 --source scene --index {j} --seed 5 --rig {net.rig} "
        options += f"--connect {net.connect[0]} --duration 60 --state-timeout 5"
        args = parser.parse_args(["node", "camera", *options.split()])
        inbox = Inbox(harness)
        stop = threading.Event()
        result: dict[str, int] = {}
        thread = threading.Thread(target=lambda: result.update(rc=camera_node.run(args, stop)))
        thread.start()
        try:
            state = robot_state(0, joints=joints)
            deadline = time.monotonic() + 3 * BOUND_S
            answer = None
            while answer is None and time.monotonic() < deadline:
                harness.publish("robot/state", state)  # as the robot node re-publishes
                harness.publish("servo/trigger", trigger(0, 0))
                try:
                    answer = inbox.next(timeout=1.0)
                except queue.Empty:
                    assert thread.is_alive()
        finally:
            stop.set()
            thread.join(BOUND_S)
        assert not thread.is_alive() and result["rc"] == 0
    assert answer is not None and answer.seq == 0 and answer.width == 640
    tool, target = answer.points
    assert tool.valid and target.valid
    assert (tool.u, tool.v) == tuple(expected.tool_px[0, j])  # bit for bit
    assert (target.u, target.v) == tuple(expected.target_px[0, j])
