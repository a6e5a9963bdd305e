"""The servo's side of the page: its status changes nothing, its actions are checked, the
operator's click becomes the camera's target."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

import eyefuse
from eyefuse.methods import make_estimator
from eyefuse.nodes.operator import (
    LiveEstimator,
    LiveStatus,
    OperatorChannel,
    OperatorWorld,
    StartRefused,
)
from eyefuse.nodes.operator_target import OperatorTarget
from eyefuse.nodes.schema import (
    Operator,
    OperatorMark,
    RobotState,
    ServoStatus,
    TargetMark,
    new_key,
    sign,
    verify,
)
from eyefuse.servo import ServoConfig, servo
from eyefuse.vision.marks import MarkTracker

from .fake_bus import FakeBus

CAMERAS = ("cam0", "cam1", "cam2")


def _world(seed: int) -> eyefuse.SimWorld:
    rng = np.random.default_rng(seed)
    return eyefuse.SimWorld(eyefuse.paper_cameras(3), eyefuse.sample_scenario(1, rng), 1.0, rng)


@pytest.mark.parametrize("estimator", ["kalman", "km-rls"])
def test_the_status_wrappers_change_no_command(estimator: str) -> None:
    config = ServoConfig(retest_after=5)
    plain = servo(_world(4), make_estimator(estimator), config)
    bus = FakeBus()
    live = LiveStatus(bus, "s", CAMERAS, (0.0, 0.0, 0.0))
    watched = servo(
        OperatorWorld(_world(4), live), LiveEstimator(make_estimator(estimator), live), config
    )
    np.testing.assert_array_equal(plain.trajectory_mm, watched.trajectory_mm)
    np.testing.assert_array_equal(plain.status, watched.status)
    statuses = [m for _, m in bus.sent if isinstance(m, ServoStatus)]
    phases = [s.phase for s in statuses]
    iterations = int(plain.iterations[0])
    assert phases.count("test_moves") == 6  # three, and three more after retest_after
    corrections = [s for s in statuses if s.phase in ("coarse", "fine")]
    assert len(corrections) == iterations and corrections[-1].iteration == iterations
    assert {s.phase for s in corrections} == {"coarse", "fine"}
    assert [s.seq for s in statuses] == list(range(1, len(statuses) + 1))
    # each correction's status holds the estimate whose move it announces
    log = plain.log
    first = corrections[0]
    assert np.isfinite(first.error_mm).all() and len(first.weights) == 3
    np.testing.assert_allclose(first.command_mm, log.move_mm[0, 0])


def test_the_status_is_signed_in_the_sending_thread() -> None:
    key = new_key()
    bus = FakeBus()
    live = LiveStatus(bus, "s", CAMERAS, sign=lambda m: sign(m, key)).start()
    live.publish("waiting")
    queued = live._outbox[0] if live._outbox else None  # not yet sent: queued unsigned
    live.close()
    sent = [m for _, m in bus.sent if isinstance(m, ServoStatus)]
    assert len(sent) == 1 and verify(sent[0], key) and not verify(sent[0], new_key())
    assert queued is None or queued.signature == b""
    unsigned = LiveStatus(bus, "s", CAMERAS)  # no key: sent as it is
    unsigned.publish("waiting")
    assert bus.sent[-1][1].signature == b""


def test_operator_actions_are_checked_before_they_count() -> None:
    key = new_key()
    bus = FakeBus()
    channel = OperatorChannel(bus, key, CAMERAS)
    now = time.time_ns()

    def action(seq: int, what: str = "pause", stamp: int | None = None, marks=()) -> Operator:
        stamp = now if stamp is None else stamp
        return Operator(action=what, seq=seq, stamp_ns=stamp, marks=marks)

    bus.deliver("operator/command", action(1))  # unsigned
    bus.deliver("operator/command", sign(action(2), new_key()))  # another key
    bus.deliver("operator/command", sign(action(3, stamp=now - 60 * 10**9), key))  # old
    bad_mark = (OperatorMark("cam9", 1.0, 1.0),)
    bus.deliver("operator/command", sign(action(4, "start", marks=bad_mark), key))
    assert not channel.paused and channel.started is None and len(channel.refused) == 4
    assert "cam9" in channel.refused[-1]
    bus.deliver("operator/command", sign(action(10), key))
    assert channel.paused
    bus.deliver("operator/command", sign(action(10, "resume"), key))  # a replay of seq 10
    assert channel.paused and "replay" in channel.refused[-1]
    bus.deliver("operator/command", sign(action(11, "resume"), key))
    assert not channel.paused


class _Probed:
    def __init__(self) -> None:
        self.probes = 0

    def probe(self) -> None:
        self.probes += 1

    def position_mm(self) -> np.ndarray:
        return np.zeros((1, 3))


def test_the_start_sends_each_camera_its_clicked_target() -> None:
    key = new_key()
    bus = FakeBus()
    channel = OperatorChannel(bus, key, CAMERAS)
    live = LiveStatus(bus, "s", CAMERAS)
    marks = (OperatorMark("cam0", 10.0, 20.0), OperatorMark("cam2", 30.5, 40.0))
    start = Operator(action="start", seq=1, stamp_ns=time.time_ns(), marks=marks)
    bus.deliver("operator/command", sign(start, key))
    world = _Probed()
    assert channel.wait_start(world, live, 5.0) == marks
    sent = {k: m for k, m in bus.sent if isinstance(m, TargetMark)}
    assert set(sent) == {f"camera/{c}/mark" for c in CAMERAS}
    assert sent["camera/cam2/mark"].px == (30.5, 40.0)
    assert all(map(math.isnan, sent["camera/cam1/mark"].px))  # not clicked: automatic
    assert all(verify(m, key) for m in sent.values())  # signed: the cameras take no other
    automatic = OperatorTarget("cam1", key)
    assert not automatic.decided
    automatic.on_message("camera/cam1/mark", sent["camera/cam1/mark"])
    assert automatic.decided and automatic.target_px is None
    tracker = MarkTracker()
    assert automatic.tracker(tracker) is tracker


def test_waiting_for_the_start_probes_the_cameras_and_ends_when_the_robot_halts() -> None:
    bus = FakeBus()
    key = new_key()
    channel = OperatorChannel(bus, key, CAMERAS)
    live = LiveStatus(bus, "s", CAMERAS)
    world = _Probed()
    with pytest.raises(StartRefused, match=r"within 0\.6 s"):
        channel.wait_start(world, live, 0.6)
    assert world.probes >= 2
    assert {m.phase for _, m in bus.sent if isinstance(m, ServoStatus)} == {"waiting"}
    halted = RobotState(
        seq=3, stamp_ns=1, settled_ns=0, position_mm=(0.0, 0.0, 0.0), status="halted",
        reason="halt from 'operator': STOP",
    )  # fmt: skip
    bus.deliver("robot/state", halted)  # unsigned: not the robot's
    bus.deliver("robot/state", sign(halted, new_key()))  # another rig's
    assert not channel.halted
    bus.deliver("robot/state", sign(halted, key))
    with pytest.raises(StartRefused, match="STOP"):
        channel.wait_start(world, live, 5.0)


def _scene_image() -> np.ndarray:
    """A grey image with an orange tool disc and a green target annulus."""
    cv2 = pytest.importorskip("cv2")
    image = np.full((240, 320, 3), 90, np.uint8)
    cv2.circle(image, (100, 80), 8, (255, 120, 0), -1)  # orange (RGB)
    cv2.circle(image, (220, 160), 12, (0, 200, 0), -1)
    cv2.circle(image, (220, 160), 4, (20, 20, 20), -1)
    return image


def test_the_clicked_target_is_where_the_camera_tracks_the_target() -> None:
    image = _scene_image()
    auto = MarkTracker()
    assert auto.mark(image) is None, auto.problem
    key = new_key()
    operator = OperatorTarget("cam0", key)
    operator.on_message(
        "camera/cam0/mark", sign(TargetMark(camera="cam1", px=(1.0, 1.0), stamp_ns=0), key)
    )
    assert operator.tracker(auto) is auto  # a mark for another camera is not taken
    clicked = (224.0, 157.0)  # beside the annulus' centre: the click, not the detection, counts
    forged = TargetMark(camera="cam0", px=(10.0, 10.0), stamp_ns=0)
    operator.on_message("camera/cam0/mark", forged)  # unsigned: refused
    operator.on_message("camera/cam0/mark", sign(forged, new_key()))  # another key: refused
    assert not operator.decided
    operator.on_message(
        "camera/cam0/mark", sign(TargetMark(camera="cam0", px=clicked, stamp_ns=0), key)
    )
    assert operator.tracker(auto) is auto  # it marked already: too late
    fresh = operator.tracker(MarkTracker())
    assert fresh.mark(image) is None, fresh.problem
    assert fresh.target is not None and auto.target is not None
    np.testing.assert_allclose(fresh.target.position_px, clicked)
    assert np.linalg.norm(auto.target.position_px - clicked) > 3
    np.testing.assert_allclose(fresh.tool.position_px, auto.tool.position_px)
    marks = fresh.track(image)
    assert marks.target_valid
    np.testing.assert_allclose(marks.target_px, clicked, atol=0.5)


def test_a_click_outside_the_image_is_refused_not_tracked() -> None:
    image = _scene_image()
    key = new_key()
    operator = OperatorTarget("cam0", key)
    operator.on_message(
        "camera/cam0/mark", sign(TargetMark(camera="cam0", px=(900.0, 5.0), stamp_ns=0), key)
    )
    tracker = operator.tracker(MarkTracker())
    assert "outside" in (tracker.mark(image) or "")
    assert not tracker.marked
    operator.on_message(
        "camera/cam0/mark", sign(TargetMark(camera="cam0", px=(-1.0, 5.0), stamp_ns=0), key)
    )
    assert operator.target_px == (900.0, 5.0)  # the negative one was refused


class _Arm:
    """A world that records its moves."""

    n_runs, n_cameras = 1, 3

    def __init__(self) -> None:
        self.moves: list[np.ndarray] = []

    def move(self, delta_mm: np.ndarray, active: np.ndarray) -> None:
        self.moves.append(np.asarray(delta_mm))

    def position_mm(self) -> np.ndarray:
        return np.zeros((1, 3))


def test_pause_holds_the_next_move_until_resume_or_the_robot_halts() -> None:
    import threading

    key = new_key()
    bus = FakeBus()
    channel = OperatorChannel(bus, key, CAMERAS)
    live = LiveStatus(bus, "s", CAMERAS)
    arm = _Arm()
    world = OperatorWorld(arm, live, channel)
    stamp = time.time_ns()
    bus.deliver("operator/command", sign(Operator(action="pause", seq=1, stamp_ns=stamp), key))
    mover = threading.Thread(target=world.move, args=(np.ones((1, 3)), np.ones(1, bool)))
    mover.start()
    mover.join(timeout=1.2)
    assert mover.is_alive() and arm.moves == []  # held
    assert any(isinstance(m, ServoStatus) and m.phase == "paused" for _, m in bus.sent)
    bus.deliver("operator/command", sign(Operator(action="resume", seq=2, stamp_ns=stamp), key))
    mover.join(timeout=5)
    assert not mover.is_alive() and len(arm.moves) == 1
    # paused again, then the robot halts (the operator's STOP): the hold ends, the move is
    # handed to the rig, which refuses to send it (`NetworkWorld` after a halted state)
    bus.deliver("operator/command", sign(Operator(action="pause", seq=3, stamp_ns=stamp), key))
    mover = threading.Thread(target=world.move, args=(np.ones((1, 3)), np.ones(1, bool)))
    mover.start()
    mover.join(timeout=0.6)
    assert mover.is_alive()
    halted = RobotState(
        seq=9, stamp_ns=1, settled_ns=0, position_mm=(0.0, 0.0, 0.0), status="halted"
    )
    bus.deliver("robot/state", sign(halted, key))
    mover.join(timeout=5)
    assert not mover.is_alive() and channel.halted


class _Survey:
    """A survey that records when it was made (and which start had come by then)."""

    def __init__(self, channel: OperatorChannel, bus: FakeBus, key: bytes) -> None:
        self.channel, self.bus, self.key = channel, bus, key
        self.made: list[bool] = []
        self.republished = 0

    def __call__(self) -> None:
        self.made.append(self.channel.started is not None)
        start = Operator(action="start", seq=time.time_ns(), stamp_ns=time.time_ns())
        self.bus.deliver("operator/command", sign(start, self.key))  # the page's next step

    def republish(self) -> None:
        self.republished += 1


def test_a_survey_is_made_on_the_operators_request_before_the_start() -> None:
    key = new_key()
    bus = FakeBus()
    channel = OperatorChannel(bus, key, CAMERAS)
    live = LiveStatus(bus, "s", CAMERAS)
    survey = _Survey(channel, bus, key)
    asked = Operator(action="survey", seq=1, stamp_ns=time.time_ns())
    bus.deliver("operator/command", sign(asked, key))
    bus.deliver("operator/command", Operator(action="survey", seq=2, stamp_ns=time.time_ns()))
    assert channel.surveys == 1 and "unsigned" in channel.refused[-1]
    assert channel.wait_start(_Probed(), live, 5.0, survey) == ()
    assert survey.made == [False]  # once, before the start
    # a survey asked for after the start is not made
    bus.deliver(
        "operator/command",
        sign(Operator(action="survey", seq=2**62, stamp_ns=time.time_ns()), key),
    )
    assert channel.surveys == 1


def test_without_a_survey_a_request_for_one_is_ignored_and_waiting_goes_on() -> None:
    key = new_key()
    bus = FakeBus()
    channel = OperatorChannel(bus, key, CAMERAS)
    live = LiveStatus(bus, "s", CAMERAS)
    bus.deliver(
        "operator/command", sign(Operator(action="survey", seq=1, stamp_ns=time.time_ns()), key)
    )
    with pytest.raises(StartRefused, match=r"within 0\.6 s"):
        channel.wait_start(_Probed(), live, 0.6, None)


def test_before_it_marks_a_camera_reports_the_tool_of_a_survey_frame_alone() -> None:
    from eyefuse.nodes.operator_target import survey_marks
    from eyefuse.nodes.sources import Capture
    from eyefuse.vision.marks import Marks

    pytest.importorskip("cv2")
    import cv2

    image = np.full((120, 160, 3), 120, np.uint8)
    cv2.circle(image, (60, 50), 8, (255, 120, 0), -1)  # the orange tool ball
    cv2.circle(image, (110, 80), 10, (30, 200, 40), -1)  # and a green target
    marks = survey_marks(Capture(0, image))
    assert marks.tool_valid and not marks.target_valid and np.isnan(marks.target_px).all()
    assert np.hypot(*(marks.tool_px - (60, 50))) < 1.0
    assert not survey_marks(Capture(0, np.full((120, 160, 3), 120, np.uint8))).tool_valid
    given = Marks(np.array([1.0, 2.0]), np.array([3.0, 4.0]), True, True)
    from_source = survey_marks(Capture(0, None, marks=given))
    assert from_source.tool_valid and not from_source.target_valid
    assert not survey_marks(Capture(0, None)).tool_valid
