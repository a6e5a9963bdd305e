"""`eyefuse demo` on the command line: --method chooses the procedure, --sim honours
--method and refuses --config (the file describes the MuJoCo scene), bad files exit 2."""

import json

import pytest

from eyefuse.cli import main
from eyefuse.core.estimators import KalmanFilter, KnownMotionRLS
from eyefuse.core.status import Status
from eyefuse.experiments.paper.settings import REPRODUCED

pytestmark = pytest.mark.scene


@pytest.mark.cli
@pytest.mark.parametrize(
    ("method", "estimator"),
    [(None, KalmanFilter), ("paper", KalmanFilter), ("km-rls", KnownMotionRLS)],
)
def test_sim_demo_runs_the_estimator_of_the_method(
    tmp_path, capsys, monkeypatch, method, estimator
):
    used = []
    monkeypatch.setattr(estimator, "reset", _recording(estimator.reset, used))
    argv = ["demo", "--sim", "--out", str(tmp_path)] + (["--method", method] if method else [])
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert used == [estimator]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary.get("method", "paper") == (method or "paper")
    assert Status[summary["status"]].converged
    assert f"gain s = {REPRODUCED.gain}" in text  # the simulation's servo settings


def _recording(reset, used):
    def wrapped(self, *args, **kwargs):
        used.append(type(self))
        return reset(self, *args, **kwargs)

    return wrapped


@pytest.mark.parametrize("config", ["examples/scene.toml", "nope.toml"])
def test_sim_demo_refuses_a_config_file(tmp_path, capsys, config):
    assert main(["demo", "--sim", "--config", config, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eyefuse: error: --config") and "--sim" in err
    assert not (tmp_path / "summary.json").exists()


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (None, "an existing TOML file"),
        (b"\xff\xfe\x00binary", "TOML"),
        (b"[procedure]\ngain = 2\n", "procedure.gain"),
    ],
)
def test_demo_refuses_a_bad_config_file_with_exit_2(tmp_path, capsys, content, message):
    path = tmp_path / "scene.toml"
    if content is not None:
        path.write_bytes(content)
    assert main(["demo", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("eyefuse: error: ") and message in err
    assert "Traceback" not in err


def test_the_keyed_task_refuses_the_modes_it_has_not(tmp_path, capsys):
    for flags in (["--sim"], ["--nodes"], ["--target", "one-view"]):
        assert main(["demo", "--task", "keyed", "--out", str(tmp_path), *flags]) == 2
        err = capsys.readouterr().err
        assert flags[0] in err and "--task keyed" in err


def test_the_perspective_option_is_the_keyed_tasks_only(tmp_path, capsys):
    for argv in (
        ["demo", "--perspective", "secant", "--out", str(tmp_path)],
        ["reproduce", "table4", "--perspective", "secant", "--out", str(tmp_path)],
    ):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "--perspective" in err and "keyed" in err and "Traceback" not in err
    with pytest.raises(SystemExit):  # not a choice: argparse says so
        main(["reproduce", "keyed", "--perspective", "oracle", "--out", str(tmp_path)])
