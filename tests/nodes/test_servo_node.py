"""The servo node in this process (`eyefuse node servo`) against the fake rig on loopback."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path

import pytest

pytest.importorskip("zenoh")

from eyefuse.cli import main

from .fake_rig import eventually, servo_node_rig


def test_the_node_runs_the_peg_in_hole_procedure_and_writes_a_summary(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        rc = main(["node", "servo", *rig, "--out", str(out), "--wait-s", "20",
                   "--frame-deadline-ms", "2000"])  # fmt: skip
        assert eventually(lambda: bool(robot.halts))
    assert rc == 0, capsys.readouterr()
    data = json.loads((out / "summary.json").read_text())
    assert data["status"] in ("IMAGE_STEP", "CARTESIAN_STEP") and data["inserted"] is True
    assert data["residual_mm"] < 3.0 and data["depth_mm"] == 40.0
    assert data["stop_reason"] == "" and data["cameras"] == 3 and data["task"] == "peg-in-hole"
    net = data["network"]
    assert net["robot"]["commands"] == net["robot"]["answered"] == len(robot.commands)
    assert robot.commands[-1].kind == "guarded" and robot.commands[-1].force_n == 10.0
    assert all(c["missed"] == 0 and c["dropped"] == 0 for c in net["cameras"].values())
    assert robot.halts[-1].reason == "the servo finished"
    assert "inserted" in capsys.readouterr().out


def test_the_servo_task_stops_at_the_goal_without_inserting(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        rc = main(["node", "servo", *rig, "--out", str(out), "--task", "servo", "--method",
                   "km-rls", "--wait-s", "20"])  # fmt: skip
    data = json.loads((out / "summary.json").read_text())
    assert data["inserted"] is None and all(c.kind == "move" for c in robot.commands)
    assert data["method"] == "km-rls" and data["status"] == "COVARIANCE" and rc == 0


def test_a_robot_that_stops_answering_exits_non_zero_saying_why(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        robot.stop_after = 4
        rc = main(["node", "servo", *rig, "--out", str(out), "--command-timeout-ms", "1000",
                   "--wait-s", "20"])  # fmt: skip
    data = json.loads((out / "summary.json").read_text())
    assert rc == 1 and data["status"] == "ROBOT_MISMATCH" and data["inserted"] is None
    assert (
        data["stop_reason"] == data["reason"] == "the robot did not answer command 8 within 1000 ms"
    )
    assert len(robot.commands) == 5 and len(robot.checks) == 3  # no insertion was sent


def test_an_incomplete_rig_exits_2_naming_the_missing_camera(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        rc = main(["node", "servo", *rig, "--out", str(tmp_path), "--cameras", "cam0,cam1,cam7",
                   "--wait-s", "1.5"])  # fmt: skip
        assert eventually(lambda: bool(robot.halts))
    assert rc == 2
    err = capsys.readouterr().err
    assert "incomplete" in err and "no points from camera cam7 " in err
    assert robot.commands == [] and not (tmp_path / "summary.json").exists()


def test_sigterm_halts_the_robot_completes_the_recording_and_exits_143(tmp_path: Path) -> None:
    record = tmp_path / "run.mcap"
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        timer = threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGTERM))
        timer.start()
        try:  # waiting for a camera that never comes: the signal ends it
            rc = main(["node", "servo", *rig, "--out", str(tmp_path), "--cameras",
                       "cam0,cam1,cam7", "--wait-s", "30", "--record", str(record)])  # fmt: skip
        finally:
            timer.cancel()
        assert eventually(lambda: bool(robot.halts))
    assert rc == 143
    assert robot.halts[-1].reason == "the servo was stopped (SIGTERM)"
    from eyefuse.nodes.record import read_recording

    assert read_recording(record).complete


def test_bad_options_are_refused_before_the_rig(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    with pytest.raises(SystemExit):
        main(["node", "servo", "--frame-deadline-ms", "-5"])
    assert "milliseconds" in capsys.readouterr().err
    monkeypatch.delenv("EYEFUSE_RIG_KEY", raising=False)
    assert main(["node", "servo", "--out", str(tmp_path)]) == 2
    assert "rig key" in capsys.readouterr().err


def test_the_check_task_asks_the_rig_moves_nothing_and_says_it_is_ready(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        # the robot cannot make the +z test move (the goal, up and aside, it can reach)
        robot.cannot = lambda position, delta: bool(delta[2] > 0 and not delta[0] and not delta[1])
        rc = main(["node", "servo", *rig, "--task", "check", "--out", str(out),
                   "--wait-s", "20", "--frame-deadline-ms", "2000"])  # fmt: skip
        assert eventually(lambda: bool(robot.halts))
    printed = capsys.readouterr().out
    assert rc == 0, printed
    data = json.loads((out / "preflight.json").read_text())
    assert data["ready"] and data["problems"] == [] and data["inside_box"]
    assert all(c["tool"] and c["target"] for c in data["cameras"].values())
    assert len(data["cameras"]) == 3
    ways = {tuple(m["move_mm"]): m for m in data["test_moves"]}
    z = next(m for d, m in ways.items() if d[2] != 0)
    assert z["ways"] == "−" and z["why_not_plus"] == "out of reach" and z["why_not_minus"] == ""
    assert [m["ways"] for m in data["test_moves"]].count("±") == 2
    assert data["goal_reachable"] and data["why_not_goal"] == ""
    assert robot.commands == [] and len(robot.checks) == 7  # asked, nothing moved
    assert robot.halts[-1].reason == "the check finished (nothing was moved)"
    assert "ready: the run can start as configured" in printed


def test_the_check_task_says_what_keeps_the_run_from_starting(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    with servo_node_rig(tmp_path) as (rig, robot, _cams):
        robot.cannot = lambda position, delta: bool(delta[2] != 0)  # no vertical move at all
        rc = main(["node", "servo", *rig, "--task", "check", "--out", str(out),
                   "--wait-s", "20", "--frame-deadline-ms", "2000"])  # fmt: skip
    printed = capsys.readouterr().out
    assert rc == 1, printed
    data = json.loads((out / "preflight.json").read_text())
    assert not data["ready"] and robot.commands == []
    first, second = data["problems"]
    assert "the test move [0.0, 0.0, 35.0] mm can be made neither way" in first
    assert second.startswith("the robot cannot reach the goal [-30.0, 340.0, 113.0] mm: out of")
    assert not data["goal_reachable"]
    assert "NOT ready: the test move" in printed
