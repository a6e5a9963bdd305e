"""The fig4, table3 and faults experiments: files, shapes, determinism (few runs)."""

import json

import pytest

from eyefuse.experiments import Options, get, load_all
from eyefuse.sim.faults import FAULTS

load_all()

FAULT_KEYS = {
    "mode",
    "detection",
    "runs",
    "success_rate",
    "d_mean",
    "d_p95",
    "n_i",
    "diverged",
    "max_step_mm",
    "isolated_after",
}


def _run(name, tmp_path, runs):
    return get(name).run(Options(runs=runs, seed=3, out=tmp_path, progress=False))


@pytest.mark.cli
def test_faults_json_has_every_mode_with_detection_on_and_off(tmp_path):
    report = _run("faults", tmp_path, 30)
    data = json.loads((tmp_path / "faults.json").read_text())
    rows = data["rows"]
    assert all(FAULT_KEYS <= set(r) for r in rows)
    pairs = {(r["mode"], r["detection"]) for r in rows}
    for mode in FAULTS:
        assert {(mode, False), (mode, True)} <= pairs
    assert all(r["runs"] == 30 for r in rows)
    assert all(r["max_step_mm"] <= 250.0 + 1e-9 for r in rows)
    assert (tmp_path / "faults.csv").exists() and (tmp_path / "faults.png").exists()
    assert "wrong_matches" in report.text


@pytest.mark.cli
def test_fig4_writes_its_figure_and_the_papers_statements(tmp_path):
    report = _run("fig4", tmp_path, 12)
    data = json.loads((tmp_path / "fig4.json").read_text())
    assert len(data["rows"]) == 2 + 4 * 2 and len(data["examples"]) == 4
    assert (tmp_path / "fig4.png").stat().st_size > 10_000
    assert "16 iterations" in report.text


@pytest.mark.cli
def test_table3_has_every_criterion_with_and_without_new_tests(tmp_path):
    report = _run("table3", tmp_path, 5)
    data = json.loads((tmp_path / "table3.json").read_text())
    cells = {(c["noise"], c["criterion"], c["new_tests"]) for c in data["cells"]}
    assert len(cells) == 3 * 5 * 2
    assert "paper" in report.text


def test_same_seed_same_numbers():
    from eyefuse.experiments.paper.table3 import _cell

    a, b, c = (_cell("5p|5mm", True, 2.0, 20, seed) for seed in (7, 7, 8))
    assert a == b and a != c
