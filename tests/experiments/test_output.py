"""Output is written atomically, and the output folder is checked before any work."""

import json
import os

import pytest

from eyefuse.cli import main
from eyefuse.experiments import Options, get
from eyefuse.experiments.common import OutputError, atomic_write, write_csv, write_json


def _fail(*args, **kwargs):
    raise AssertionError("the experiment ran although its output folder is unusable")


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = write_json(tmp_path, "r", {"a": 1})
    before = path.read_bytes()

    def half_then_fail(p):
        p.write_text('{"a": ')
        raise RuntimeError("disk full")

    with pytest.raises(RuntimeError):
        atomic_write(path, half_then_fail)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_written_files_are_complete_and_readable_by_others(tmp_path):
    write_json(tmp_path, "r", {"x": [1.5, float("nan")]})
    write_csv(tmp_path, "r", [{"a": 1, "b": 2.5}])
    assert json.loads((tmp_path / "r.json").read_text()) == {"x": [1.5, None]}
    assert (tmp_path / "r.csv").read_bytes() == b"a,b\r\n1,2.5\r\n"
    umask = os.umask(0)
    os.umask(umask)
    assert (tmp_path / "r.json").stat().st_mode & 0o777 == 0o666 & ~umask


def test_out_that_is_a_file_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    import eyefuse.experiments.paper.tables12 as tables12

    monkeypatch.setattr(tables12, "stops_of_criteria", _fail)
    out = tmp_path / "file"
    out.write_text("keep me")
    assert main(["reproduce", "table1", "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "existing file" in err and str(out) in err
    assert out.read_text() == "keep me"


def test_out_under_a_file_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    import eyefuse.experiments.paper.tables12 as tables12

    monkeypatch.setattr(tables12, "stops_of_criteria", _fail)
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "sub"
    assert main(["reproduce", "table1", "--out", str(out), "--no-progress"]) == 2
    assert "cannot be written" in capsys.readouterr().err


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    import eyefuse.experiments.paper.tables12 as tables12

    monkeypatch.setattr(tables12, "stops_of_criteria", _fail)
    out = tmp_path / "ro"
    out.mkdir()
    out.chmod(0o555)
    try:
        assert main(["reproduce", "table1", "--out", str(out), "--no-progress"]) == 2
    finally:
        out.chmod(0o755)
    assert "cannot be written" in capsys.readouterr().err


@pytest.mark.cli
def test_a_failed_run_keeps_the_previous_result(tmp_path, monkeypatch):
    get("fig2").run(Options(runs=20, seed=1, out=tmp_path, progress=False))
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert set(before) == {"fig2.json", "fig2.csv", "fig2.png"}

    from pathlib import Path

    from matplotlib.figure import Figure

    def half_written(self, fname, **kwargs):
        Path(fname).write_bytes(b"\x89PN")  # a PNG cut short
        raise RuntimeError("the figure failed")

    monkeypatch.setattr(Figure, "savefig", half_written)
    with pytest.raises(RuntimeError):
        get("fig2").run(Options(runs=30, seed=2, out=tmp_path, progress=False))
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_check_out_creates_a_missing_folder(tmp_path):
    from eyefuse.experiments.common import check_out

    check_out(tmp_path / "a" / "b")
    assert (tmp_path / "a" / "b").is_dir()
    assert list((tmp_path / "a" / "b").iterdir()) == []
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError):
        check_out(tmp_path / "f")
