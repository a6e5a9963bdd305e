"""Replay: a recorded servo node run re-run offline reproduces every command bit for bit;
a tampered recording is caught at the first command it changes; another estimator runs
open loop on the same frames."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import msgspec
import numpy as np
import pytest

pytest.importorskip("zenoh")
pytest.importorskip("mcap")

from mcap.writer import Writer

from eyefuse.cli import main
from eyefuse.nodes.record import Recorded, read_recording
from eyefuse.nodes.replay import replay
from eyefuse.nodes.schema import Command, Frame, encode

from .fake_rig import servo_node_rig


def _record(tmp: Path, *options: str, prepare: Callable[..., None] | None = None) -> Path:
    path = tmp / "run.mcap"
    with servo_node_rig(tmp) as (rig, robot, _cams):
        if prepare is not None:
            prepare(robot)
        main(["node", "servo", *rig, "--out", str(tmp), "--record", str(path), "--wait-s", "20",
              *options])  # fmt: skip
    return path


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _record(tmp_path_factory.mktemp("replay"))


def _rewrite(src: Path, dst: Path, change: Callable[[Recorded], bytes]) -> Path:
    """`src` with every wire message's bytes replaced by `change(message)`."""
    rec = read_recording(src)
    with dst.open("wb") as f:
        writer = Writer(f)
        writer.start()
        writer.add_metadata("eyefuse", rec.metadata)
        for name, data in rec.notes:
            writer.add_metadata(name, data)
        schema = writer.register_schema("eyefuse.Message", "jsonschema", b"{}")
        channels: dict[str, int] = {}
        for m in rec.messages:
            if m.key not in channels:
                channels[m.key] = writer.register_channel("/wire/" + m.key, "msgpack", schema)
            writer.add_message(channels[m.key], m.log_ns, change(m), m.log_ns)
        writer.finish()
    return dst


def test_replay_reproduces_every_command_bit_for_bit(recording: Path, tmp_path: Path) -> None:
    report = replay(recording)
    run = read_recording(recording)
    commands = [m for m in run.decoded("robot/command") if isinstance(m, Command)]
    assert report.equal, report.mismatch
    assert report.replayed_commands == report.recorded_commands == len(commands) > 10
    assert commands[-1].kind == "guarded"  # the insertion is replayed too
    assert report.status == report.recorded["status"] == "IMAGE_STEP"
    assert main(["replay", str(recording), "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "replay.json").read_text())["equal"] is True


def test_a_tampered_frame_is_caught_at_the_first_command_it_changes(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    def nudge(m: Recorded) -> bytes:
        frame = m.decode() if m.key == "servo/frame" else None
        if not isinstance(frame, Frame) or frame.seq != 8:
            return m.data
        (u, v), *rest = frame.tool_px
        return encode(msgspec.structs.replace(frame, tool_px=((u + 0.25, v), *rest)))

    tampered = _rewrite(recording, tmp_path / "tampered.mcap", nudge)
    report = replay(tampered)
    assert not report.equal
    assert "differs from the recorded one: delta_mm along" in report.mismatch
    assert "frames replayed so far: 9" in report.mismatch  # the command after frame 8
    assert main(["replay", str(tampered)]) == 1
    assert "DIFFERS" in capsys.readouterr().out


def test_a_tampered_command_is_reported_to_the_last_bit(recording: Path, tmp_path: Path) -> None:
    def shift(m: Recorded) -> bytes:
        command = m.decode() if m.key == "robot/command" else None
        if not isinstance(command, Command) or command.seq != 5:
            return m.data
        x, y, z = command.delta_mm
        return encode(
            msgspec.structs.replace(command, delta_mm=(x, float(np.nextafter(y, 1e9)), z))
        )

    report = replay(_rewrite(recording, tmp_path / "tampered.mcap", shift))
    assert report.mismatch.startswith("command 5 differs from the recorded one: delta_mm along y")
    assert "0x" in report.mismatch


def test_the_untouched_rewrite_still_replays(recording: Path, tmp_path: Path) -> None:
    assert replay(_rewrite(recording, tmp_path / "same.mcap", lambda m: m.data)).equal


def test_another_method_runs_open_loop_on_the_same_frames(recording: Path) -> None:
    report = replay(recording, "km-rls")
    assert report.mode == "open-loop" and not report.equal
    moves = [c for c in read_recording(recording).decoded("robot/command")
             if isinstance(c, Command) and c.kind == "move"]  # fmt: skip
    assert len(report.differences) == min(len(moves), report.replayed_commands)
    assert report.first_different is not None and report.first_different > 3
    assert report.differences[:3] == [0.0, 0.0, 0.0]  # the test moves do not depend on it
    assert "not how it would do on the rig" in report.text()
    assert main(["replay", str(recording), "--method", "km-rls"]) == 0


def test_a_run_whose_robot_stopped_answering_replays_exactly(tmp_path: Path) -> None:
    def dies(robot: object) -> None:
        robot.stop_after = 6  # type: ignore[attr-defined]

    path = _record(tmp_path, "--command-timeout-ms", "1000", prepare=dies)
    report = replay(path)
    assert report.equal, report.mismatch
    assert report.status == report.recorded["status"] == "ROBOT_MISMATCH"
    assert report.recorded["stop_reason"] == "the robot did not answer command 10 within 1000 ms"


def test_a_run_stopped_by_a_halt_the_robot_published_unasked_replays_exactly(
    tmp_path: Path,
) -> None:
    def halts(robot: object) -> None:
        robot.alarm_after = 8  # type: ignore[attr-defined]

    report = replay(_record(tmp_path, prepare=halts))
    assert report.equal, report.mismatch
    # the halt normally arrives before the next move is sent (8 moves and the 3 checks
    # before the test moves); on a loaded machine the ninth move may go out first and be
    # answered "halted": replayed as exactly
    reasons = {
        11: "the robot reported 'halted': an operator pressed halt",
        12: "the robot answered command 12 'halted': halted by the servo",
    }
    assert report.recorded["stop_reason"] == reasons[report.recorded_commands]
    assert report.replayed_commands == report.recorded_commands


def test_not_a_servo_recording_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"\x89MCAP0\r\n")
    assert main(["replay", str(bad)]) == 2
    assert "not an MCAP recording" in capsys.readouterr().err
