"""NetworkWorld against in-process camera and robot stand-ins on a loopback bus.

Every wait in NetworkWorld is bounded (frame deadline, command timeout, wait_ready), and
the servo loop by I_max, so each test ends within seconds; the buses close in `finally`.
"""

from __future__ import annotations

import math
import threading
import time

import msgspec
import numpy as np
import pytest

pytest.importorskip("zenoh")

from eyefuse.core.health import CameraState
from eyefuse.core.status import Status
from eyefuse.nodes.schema import Points, Trigger, new_key
from eyefuse.nodes.transport import Bus
from eyefuse.nodes.world import NetworkSettings, NetworkWorld, RigError
from eyefuse.scene.config import SceneConfig
from eyefuse.scene.procedure import ProcedureConfig, approach
from eyefuse.servo import ServoResult

from .fake_rig import eventually, scene_rig

CAMERAS = ["cam0", "cam1", "cam2"]
SCENE = SceneConfig()
GOAL = np.asarray(SCENE.hole_mm) + np.asarray(ProcedureConfig().goal_offset_mm)


def _residual(world: NetworkWorld) -> float:
    return float(np.linalg.norm(world.position_mm()[0] - GOAL))


def test_a_servo_run_converges_through_network_world() -> None:
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        settings = NetworkSettings(frame_deadline_s=2.0)  # no frame missed on a loaded machine
        with NetworkWorld(bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            result = approach(world, ProcedureConfig())
            residual = _residual(world)
        assert Status(int(result.status[0])).converged, result.reasons
        assert residual < 3.0  # the procedure's in-process residuals are 1-2 mm
        s = world.stats
        assert all(c.used == len(world.frames) and c.missed == 0 for c in s.cameras.values())
        assert all(c.dropped == 0 for c in s.cameras.values())
        assert s.robot.commands == s.robot.answered == len(robot.commands) > 3
        assert robot.heartbeats > 0
        assert eventually(lambda: bool(robot.halts))
        assert robot.halts[-1].reason == "the servo finished"
        # the Frames record what the loop was fed, the robot's reported positions included
        assert world.frames[0].position_mm == SCENE.start_mm
        assert [f.seq for f in world.frames] == list(range(len(world.frames)))


def test_a_camera_that_stops_answering_is_invalid_and_the_run_finishes_with_the_others() -> None:
    key = new_key()
    with scene_rig(key) as (bus, _robot, cams):
        cams[2].stop_after = 6  # past the first test moves
        settings = NetworkSettings(frame_deadline_s=0.3)
        with NetworkWorld(bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            result = approach(world, ProcedureConfig())
            residual = _residual(world)
    assert Status(int(result.status[0])).converged, result.reasons
    assert residual < 3.0
    stats = world.stats.cameras
    assert stats["cam2"].missed == len(world.frames) - stats["cam2"].used > 5
    assert stats["cam0"].missed + stats["cam1"].missed <= 1  # (a loaded machine may miss one)
    assert not any(f.tool_valid[2] for f in world.frames[stats["cam2"].used :])
    # waited for silent_after frames (one more where its last answer came after the frame
    # before), then no longer: a dead camera costs 3-4 frame deadlines, not one a frame
    assert 0 <= stats["cam2"].missed - stats["cam2"].silent - settings.silent_after <= 1
    assert stats["cam0"].silent == stats["cam1"].silent == 0
    # the monitor gave it weight 0 from then on; the others carried the run
    assert result.log.weights[-1, 0, 2] == 0 and result.log.weights[-1, 0, :2].min() > 0
    assert result.camera_state[0, 2] != CameraState.IN_USE


def test_late_stale_duplicate_out_of_order_and_stray_points_are_dropped_and_counted() -> None:
    key = new_key()
    with scene_rig(key) as (bus, _robot, cams):
        first: list[int] = []

        def noisy(trigger: Trigger, right: Points) -> list[Points]:
            t, s0 = trigger.seq, 100 * trigger.seq

            def again(seq: int, **fields: int) -> Points:
                return msgspec.structs.replace(right, seq=seq, **fields)

            late = [] if not first else [again(s0 + 1, trigger=first[0])]
            first.append(t)
            return [
                *late,  # answers an older trigger
                again(s0 + 2, capture_ns=1),  # captured before the arm settled
                again(s0 + 3),  # the one to use
                again(s0 + 3),  # a duplicate
                again(s0 + 2),  # out of order
                again(s0 + 4, trigger=t + 1000),  # a trigger never sent
            ]

        with NetworkWorld(bus, CAMERAS, key) as world:
            world.wait_ready(20)
            time.sleep(0.3)  # wait_ready's probe triggers all answered
            cams[0].script = noisy
            for _ in range(3):
                obs = world.observe()
                assert obs.valid.all()
    f = world.frames
    assert [fr.used[0] for fr in f] == [100 * t + 3 for t in first]
    c = world.stats.cameras["cam0"]
    assert (c.used, c.missed, c.late, c.stale, c.duplicate, c.out_of_order, c.unexpected) == (
        3, 0, 2, 3, 3, 3, 3,
    )  # fmt: skip
    assert world.stats.cameras["cam1"].dropped == 0


def test_a_free_running_camera_gives_the_first_frame_captured_after_the_arm_settled() -> None:
    key = new_key()
    with scene_rig(key) as (bus, _robot, cams):

        def free(trigger: Trigger, right: Points) -> list[Points]:
            s0 = 100 * trigger.seq
            early = right.capture_ns - 10**12  # long before the arm settled
            return [
                msgspec.structs.replace(right, seq=s0 + 1, trigger=-1, capture_ns=early),
                msgspec.structs.replace(right, seq=s0 + 2, trigger=-1),
                msgspec.structs.replace(right, seq=s0 + 3, trigger=-1),
            ]

        cams[1].script = free
        with NetworkWorld(bus, CAMERAS, key) as world:
            world.wait_ready(20)
            world.move(np.array([[0.0, 0.0, 5.0]]), np.array([True]))
            obs = world.observe()
    assert obs.valid.all()
    c = world.stats.cameras["cam1"]
    assert c.stale >= 1 and c.used == 1
    used = world.frames[-1].used[1]
    assert used % 100 == 2  # the first one captured after the settle, not a later one


def test_a_silent_camera_is_waited_for_again_as_soon_as_it_sends_anything() -> None:
    key = new_key()
    with scene_rig(key) as (bus, _robot, cams):
        settings = NetworkSettings(frame_deadline_s=0.3, silent_after=2)
        with NetworkWorld(bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            cams[1].answering = False  # cam1 dies
            for _ in range(4):
                assert not world.observe().valid[0, 1]
            assert world.observe().valid[0, 0]
            cams[1].answering = True  # back
            for _ in range(20):  # its first answer (to a trigger) says it is there
                if world.observe().valid[0, 1]:
                    break
            else:
                pytest.fail("cam1 was not taken again")
    c = world.stats.cameras["cam1"]
    assert 0 <= c.missed - c.silent - settings.silent_after <= 1  # the frames waited for it
    assert c.silent >= 2 and c.used == 1  # then not waited for, then taken again


def test_a_restarted_camera_numbering_its_frames_anew_is_taken_again() -> None:
    key = new_key()
    with scene_rig(key) as (bus, _robot, cams):
        mode = {"instance": 1, "seq": 0}
        cams[0].script = lambda t, right: [
            msgspec.structs.replace(
                right, seq=mode["seq"] or 100 * t.seq, instance=mode["instance"]
            )
        ]
        with NetworkWorld(bus, CAMERAS, key) as world:
            world.wait_ready(20)
            assert world.observe().valid[0, 0]
            mode["seq"] = 5  # numbers below the last: refused as out of order
            assert not world.observe().valid[0, 0]
            mode["instance"] = 2  # a new camera node process, numbering from the start
            assert world.observe().valid[0, 0]
    c = world.stats.cameras["cam0"]
    assert (c.restarts, c.out_of_order, c.used, c.missed) == (1, 1, 2, 1)


def test_a_robot_that_stops_answering_stops_the_servo_with_a_reason_and_no_pending_command() -> (
    None
):
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        robot.stop_after = 5
        settings = NetworkSettings(command_timeout_s=1.0)
        with NetworkWorld(bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            result = approach(world, ProcedureConfig())
            assert np.isnan(world.position_mm()).all()
            world.move(np.ones((1, 3)), np.array([True]))  # stopped: nothing is sent
    assert Status(int(result.status[0])) == Status.ROBOT_MISMATCH
    reason = "the robot did not answer command 9 within 1000 ms"  # checks 1, 3, 5
    assert result.reasons[0] == world.stop_reason == reason
    # one command in flight at most: the sixth was the last the servo sent, then a halt
    assert [c.seq for c in robot.commands] == [2, 4, 6, 7, 8, 9]
    assert [c.seq for c in robot.checks] == [1, 3, 5] and world.stats.robot.checks == 3
    assert world.stats.robot.timeouts == 1 and world.stats.robot.commands == 6
    assert eventually(lambda: bool(robot.halts)) and robot.halts[0].reason == reason


def test_a_refused_command_stops_the_servo_saying_why() -> None:
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        robot.refuse = {4}
        with NetworkWorld(bus, CAMERAS, key) as world:
            world.wait_ready(20)
            result = approach(world, ProcedureConfig())
    assert Status(int(result.status[0])) == Status.ROBOT_MISMATCH
    assert result.reasons[0] == "the robot answered command 4 'refused': step beyond the limit"
    assert [c.seq for c in robot.commands] == [2, 4]  # the test moves, each asked first


def test_a_test_move_the_robot_says_it_cannot_make_is_made_the_other_way() -> None:
    """The servo asks before every test move (a "check" command, `World.can_move`); the
    robot cannot move up, so the z test move goes down, and the run converges."""
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        robot.cannot = lambda position, delta: bool(delta[2] > 0)
        with NetworkWorld(
            bus, CAMERAS, key, settings=NetworkSettings(frame_deadline_s=2.0)
        ) as world:
            world.wait_ready(20)
            result = approach(world, ProcedureConfig())
            residual = _residual(world)
    assert Status(int(result.status[0])).converged, result.reasons
    assert residual < 3.0
    first_z = next(c for c in robot.checks if c.delta_mm[2] != 0)
    assert first_z.delta_mm[2] > 0  # asked up first, answered "cannot" ...
    made = next(c for c in robot.commands if c.seq == first_z.seq + 2)  # ... asked down, made
    assert made.kind == "move" and made.delta_mm == (0.0, 0.0, -first_z.delta_mm[2])
    s = world.stats.robot
    assert s.cannot >= 1 and s.checks == len(robot.checks) and s.refused == 0
    assert s.commands == s.answered == len(robot.commands)


def test_a_robot_that_does_not_answer_a_check_stops_the_servo_before_anything_moves() -> None:
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        settings = NetworkSettings(command_timeout_s=1.0)
        with NetworkWorld(bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            robot.answering = False
            result = approach(world, ProcedureConfig())
    reason = "the robot did not answer command 1 within 1000 ms"
    assert Status(int(result.status[0])) == Status.ROBOT_MISMATCH
    assert result.reasons[0] == world.stop_reason == reason
    assert len(robot.checks) == 1 and robot.commands == []


def test_a_halt_published_unasked_stops_the_servo_before_its_next_move() -> None:
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        with NetworkWorld(bus, CAMERAS, key) as world:
            world.wait_ready(20)
            world.move(np.array([[0.0, 0.0, 5.0]]), np.array([True]))
            robot.alarm("operator halt")
            for _ in range(100):  # until the state has arrived (bounded: 5 s)
                world.observe()
                if world.stats.robot.halted:
                    break
            world.move(np.array([[0.0, 0.0, 5.0]]), np.array([True]))
    assert world.stop_reason == "the robot reported 'halted': operator halt"
    assert len(robot.commands) == 1 and math.isnan(world.position_mm()[0, 0])


def test_the_robot_acknowledging_the_servos_closing_halt_is_no_alarm() -> None:
    """The servo's own last `Halt` is answered by a "halted" state; one that arrives after
    `close` (while the servo writes its files) is not counted as the robot halting."""
    key = new_key()
    with scene_rig(key) as (bus, robot, _cams):
        with NetworkWorld(bus, CAMERAS, key) as world:
            world.wait_ready(20)
            world.move(np.array([[0.0, 0.0, 5.0]]), np.array([True]))
        assert eventually(lambda: bool(robot.halts))  # the closing halt reached the robot
        robot.alarm("halt from the servo: the servo finished")
        assert eventually(lambda: world._state is not None and world._state.status == "halted")
    assert world.stats.robot.halted == 0 and world.stop_reason == ""


def test_waiting_for_an_incomplete_rig_names_what_is_missing() -> None:
    key = new_key()
    with scene_rig(key) as (bus, _robot, _cams):
        with NetworkWorld(bus, ["cam0", "cam1", "cam9"], key) as world:
            with pytest.raises(RigError, match="no points from camera cam9"):
                world.wait_ready(2.0)


def test_a_rig_whose_nodes_hold_another_key_is_not_listened_to() -> None:
    """The robot pairs only with a servo whose heartbeats verify, and this servo takes
    only states and points that verify under its key: a rig of another key is refused,
    and the wait says why."""
    with scene_rig(new_key()) as (bus, robot, _cams):  # robot and cameras: another key
        with NetworkWorld(bus, CAMERAS, new_key()) as world:
            with pytest.raises(RigError, match="not signed with this servo's rig key"):
                world.wait_ready(1.5)
            assert world.stats.forged["robot/state"] > 0
            assert all(world.stats.forged[c] > 0 for c in CAMERAS)
    assert robot.paired == "" and robot.commands == []


def test_bad_camera_names_and_settings_are_refused() -> None:
    from eyefuse.errors import ConfigError

    with pytest.raises(ConfigError, match="frame_deadline_s"):
        NetworkSettings(frame_deadline_s=0)
    with scene_rig(new_key()) as (bus, _robot, _cams):
        with pytest.raises(ConfigError, match="cameras"):
            NetworkWorld(bus, ["cam0", "cam0"], new_key())
        with pytest.raises(ConfigError, match="cameras"):
            NetworkWorld(bus, ["cam/0", "cam1"], new_key())


def test_network_world_drives_the_camera_node_of_this_package() -> None:
    """The same loop through `eyefuse.nodes.camera` (pinhole sources) instead of the fakes."""
    from eyefuse.experiments.paper.settings import REPRODUCED
    from eyefuse.methods import make_estimator
    from eyefuse.nodes.camera import CameraNode, CameraSettings
    from eyefuse.nodes.sources import PinholeSource
    from eyefuse.servo import servo

    from .fake_rig import FakeRobot, loopback_rig

    key = new_key()
    with loopback_rig() as (servo_bus, rig_bus):
        robot = FakeRobot(rig_bus, key, (120.0, -90.0, 60.0))
        stop = threading.Event()
        nodes = [
            CameraNode(
                rig_bus, PinholeSource(j, seed=1, noise_px=0.5), CameraSettings(f"cam{j}"), key=key
            )
            for j in range(3)
        ]
        threads = [threading.Thread(target=n.run, args=(stop,), daemon=True) for n in nodes]
        for t in threads:
            t.start()
        try:
            settings = NetworkSettings(frame_deadline_s=2.0)
            with NetworkWorld(servo_bus, CAMERAS, key, settings=settings) as world:
                world.wait_ready(20)
                result = servo(world, make_estimator("paper-kf"), REPRODUCED.servo_config("5p|5mm"))
        finally:
            stop.set()
            for t in threads:
                t.join(5.0)
            robot.close()
    assert Status(int(result.status[0])).converged
    assert float(np.linalg.norm(world.position_mm())) < 15.0  # the target is the origin
    assert all(c.missed == 0 and c.dropped == 0 for c in world.stats.cameras.values())


def _approach_with_robot_node(
    servo_bus: Bus, rig_bus: Bus, key: bytes, end_after: int | None
) -> tuple[ServoResult, NetworkWorld]:
    """The approach with `eyefuse.nodes.robot` (kinematic driver) serving on `rig_bus`; the
    robot node ends once `end_after` commands were sent (None: it serves to the end)."""
    from eyefuse.nodes.drivers.kinematic import KinematicDriver
    from eyefuse.nodes.robot import RobotNode

    node = RobotNode(KinematicDriver(SCENE.start_mm), rig_bus, key)
    stop = threading.Event()
    thread = threading.Thread(target=node.run, args=(stop,), daemon=True)
    thread.start()
    try:
        settings = NetworkSettings(frame_deadline_s=2.0, command_timeout_s=2.0)
        with NetworkWorld(servo_bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            move = world.move

            def move_or_end(delta: np.ndarray, active: np.ndarray) -> None:
                if world.stats.robot.commands == end_after:
                    stop.set()
                    thread.join(5.0)
                move(delta, active)

            world.move = move_or_end  # type: ignore[method-assign]
            return approach(world, ProcedureConfig()), world
    finally:
        stop.set()
        thread.join(5.0)


def test_network_world_drives_the_robot_node_of_this_package() -> None:
    """The approach through `eyefuse.nodes.robot` instead of the fake robot; a robot node
    that ends mid-run stops the servo with its reason."""
    from .fake_rig import FakeCamera, loopback_rig, scene_cameras

    key = new_key()
    rngs = np.random.default_rng(0).spawn(3)
    with loopback_rig() as (servo_bus, rig_bus):
        cams = [
            FakeCamera(rig_bus, key, f"cam{j}", cam, SCENE.hole_mm, rngs[j])
            for j, cam in enumerate(scene_cameras(SCENE))
        ]
        try:
            done, world = _approach_with_robot_node(servo_bus, rig_bus, key, None)
            stopped, dead = _approach_with_robot_node(servo_bus, rig_bus, key, 5)
        finally:
            for c in cams:
                c.close()
    assert Status(int(done.status[0])).converged
    assert _residual(world) < 3.0 and world.repeatability_mm == 0.0  # the driver's own
    assert Status(int(stopped.status[0])) == Status.ROBOT_MISMATCH
    # its last "halted" state normally arrives before the next move, which is then not
    # sent; if the move went out first, nobody answers it
    sent = dead.stats.robot.commands + dead.stats.robot.checks  # the last seq: moves and checks
    reasons = {
        5: "the robot reported 'halted': the robot node is shutting down",
        6: f"the robot did not answer command {sent} within 2000 ms",
    }
    assert stopped.reasons[0] == reasons[dead.stats.robot.commands]
