"""The networked survey (`nodes.survey.run_survey`) against the fake rig on loopback: it
asks the robot about every corner before it moves (a `check`, `NetworkWorld.can_move`)."""

from __future__ import annotations

import pytest

pytest.importorskip("zenoh")

from eyefuse.nodes.schema import new_key
from eyefuse.nodes.survey import SurveyResult, run_survey
from eyefuse.nodes.world import NetworkSettings, NetworkWorld
from eyefuse.scene.procedure import ProcedureConfig

from .fake_rig import FakeRobot, scene_rig

CAMERAS = ["cam0", "cam1", "cam2"]
SIDE_MM = 40.0


def _survey(cannot: object = None) -> tuple[SurveyResult, FakeRobot, list[str], NetworkWorld]:
    key = new_key()
    stages: list[str] = []
    with scene_rig(key) as (bus, robot, _cams):
        robot.cannot = cannot  # type: ignore[assignment]
        settings = NetworkSettings(frame_deadline_s=2.0)
        with NetworkWorld(bus, CAMERAS, key, settings=settings) as world:
            world.wait_ready(20)
            result = run_survey(
                world, SIDE_MM, ProcedureConfig().safety(), None,
                lambda stage, **fields: stages.append(stage),
            )  # fmt: skip
    return result, robot, stages, world


def test_the_survey_asks_about_every_corner_then_visits_them() -> None:
    result, robot, stages, world = _survey()
    assert result.reason == "" and stages[0] == "moving" and stages[-1] == "done"
    assert len(robot.checks) == 9  # the corners the ten moves reach before coming back
    assert robot.checks[-1].seq < robot.commands[0].seq  # all asked before the first move
    assert result.commands == len(robot.checks) + len(robot.commands)
    assert world.stop_reason == ""


def test_a_corner_the_robot_cannot_reach_fails_the_survey_before_anything_moves() -> None:
    result, robot, stages, world = _survey(lambda position, delta: bool(delta[2] > 20.0))
    assert stages == ["failed"] and robot.commands == []
    assert result.reason.startswith("the robot cannot reach the survey's corner")
    assert "out of reach (a smaller survey box, or another start)" in result.reason
    assert result.commands == len(robot.checks) >= 1
    assert world.stop_reason == ""  # the robot was not stopped: the run can go on
