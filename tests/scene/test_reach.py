"""The workspace box, the start and the goal are checked against the arm's reach, and a
goal outside the box or out of reach is refused before the arm moves."""

import msgspec
import numpy as np
import pytest

import eyefuse.scene.world as scene_world
from eyefuse.cli import main
from eyefuse.errors import ConfigError
from eyefuse.scene.config import DemoConfig
from eyefuse.scene.procedure import run_peg_in_hole
from eyefuse.scene.reach import box_points, check_reach, reach_errors

pytestmark = pytest.mark.scene

OLD_BOX = ((-250.0, 100.0, -200.0), (400.0, 550.0, 150.0))


def _config(**procedure) -> DemoConfig:
    base = DemoConfig()
    return msgspec.structs.replace(
        base, procedure=msgspec.structs.replace(base.procedure, **procedure)
    )


def test_the_default_box_is_within_reach_on_a_fine_grid():
    config = DemoConfig()
    check_reach(config)
    lo = np.asarray(config.procedure.workspace_min_mm)
    hi = np.asarray(config.procedure.workspace_max_mm)
    assert np.all(reach_errors(config.scene, box_points(lo, hi, 9)) == 0)


def test_a_box_beyond_the_arm_is_refused_naming_its_corners():
    config = _config(workspace_min_mm=OLD_BOX[0], workspace_max_mm=OLD_BOX[1])
    with pytest.raises(ConfigError, match="workspace_min_mm/workspace_max_mm") as caught:
        check_reach(config)
    message = str(caught.value)
    assert "5 of the 8 corners" in message
    for corner in ([-250.0, 100.0, -200.0], [400.0, 550.0, 150.0]):
        assert f"{corner} (" in message and "mm short" in message
    assert "[-250.0, 550.0, -200.0]" not in message  # a corner the arm reaches


@pytest.fixture
def no_scene(monkeypatch):
    """Make building the scene (which moves the arm to the start) an error."""

    def refuse(*args, **kwargs):
        raise AssertionError("the scene was built: the arm moved before the refusal")

    monkeypatch.setattr(scene_world, "SceneWorld", refuse)


def test_a_goal_outside_the_box_is_refused_before_the_arm_moves(no_scene):
    config = _config(goal_offset_mm=(0.0, 150.0, -50.0))  # y = 490 mm, the box ends at 450
    with pytest.raises(ConfigError, match=r"goal_offset_mm.*\[-30\.0, 490\.0, 113\.0\] mm inside"):
        run_peg_in_hole(config, np.random.default_rng(0))


def test_a_start_outside_the_box_is_refused_before_the_arm_moves(no_scene):
    base = DemoConfig()
    config = msgspec.structs.replace(
        base, scene=msgspec.structs.replace(base.scene, start_mm=(150.0, 250.0, 160.0))
    )
    with pytest.raises(ConfigError, match=r"scene\.start_mm"):
        run_peg_in_hole(config, np.random.default_rng(0))


def test_a_goal_out_of_reach_is_refused_before_the_arm_moves(no_scene):
    # inside the old box, near its corner the arm is 141 mm short of
    config = _config(
        workspace_min_mm=OLD_BOX[0],
        workspace_max_mm=OLD_BOX[1],
        goal_offset_mm=(-200.0, -200.0, -50.0),
    )
    with pytest.raises(ConfigError, match=r"goal_offset_mm.*reaches.*mm short"):
        run_peg_in_hole(config, np.random.default_rng(0))


def test_the_demo_refuses_an_unreachable_box_with_exit_2(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(
        "[procedure]\nworkspace_min_mm = [-250.0, 100.0, -200.0]\n"
        "workspace_max_mm = [400.0, 550.0, 150.0]\n"
    )
    out = tmp_path / "out"
    assert main(["demo", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eyefuse: error: ") and "corners" in err
    assert not list(out.glob("*.png")) and not (out / "summary.json").exists()
