"""Experiments and the command line: determinism, output files, clear errors."""

import json

import pytest

from eyefuse.cli import main
from eyefuse.experiments import Options, get, load_all

load_all()


def test_same_seed_gives_identical_tables(tmp_path):
    a = get("table1").run(Options(runs=40, seed=3, out=tmp_path / "a", progress=False))
    b = get("table1").run(Options(runs=40, seed=3, out=tmp_path / "b", progress=False))
    c = get("table1").run(Options(runs=40, seed=4, out=tmp_path / "c", progress=False))
    text = [(tmp_path / d / "table1.json").read_text() for d in "abc"]
    assert text[0] == text[1]
    assert text[0] != text[2]
    assert a.data["cells"] == b.data["cells"] != c.data["cells"]


def test_table1_json_has_the_promised_shape(tmp_path):
    get("table1").run(Options(runs=20, seed=1, out=tmp_path, progress=False))
    data = json.loads((tmp_path / "table1.json").read_text())
    assert len(data["cells"]) == 10
    for cell in data["cells"]:
        assert cell["method"] in ("LS", "KF")
        assert cell["criterion"] in ("2p", "5p", "3mm", "5mm", "5p|5mm")
        assert isinstance(cell["n_r"], int)
        assert cell["d_m"] is None or isinstance(cell["d_m"], float)
    assert data["settings"]["runs"] == 20
    assert (tmp_path / "table1.csv").exists()


def test_table2_reports_both_camera_counts(tmp_path):
    get("table2").run(Options(runs=20, seed=1, out=tmp_path, progress=False))
    data = json.loads((tmp_path / "table2.json").read_text())
    assert sorted({c["cameras"] for c in data["cells"]}) == [2, 3]


@pytest.mark.cli
@pytest.mark.parametrize("name", ["fig1", "fig2", "fig3"])
def test_figures_are_written(tmp_path, name):
    report = get(name).run(Options(runs=30, seed=1, out=tmp_path, progress=False))
    png = tmp_path / f"{name}.png"
    assert png in report.files
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_cli_refuses_unknown_experiment_and_bad_runs(capsys):
    with pytest.raises(SystemExit):
        main(["reproduce", "table99"])
    assert "invalid choice" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["reproduce", "table1", "--runs", "0"])
    assert "integer >= 1" in capsys.readouterr().err


@pytest.mark.cli
def test_cli_reproduce_writes_files(tmp_path, capsys):
    assert main(["reproduce", "fig1", "--out", str(tmp_path), "--no-progress"]) == 0
    assert "fig1.png" in capsys.readouterr().out
