"""Every simulation experiment gives the same numbers whatever its chunk size and
wherever its chunks run."""

import pytest

from eyefuse.experiments import Options, get, load_all
from eyefuse.experiments.beyond.compare import blocks
from eyefuse.experiments.beyond.fault_runs import fault_blocks
from eyefuse.experiments.chunks import COUPLED_CHUNK

load_all()


def _json(name, runs, tmp_path, chunk_runs, workers=None):
    out = tmp_path / f"{name}-{chunk_runs}-{workers}"
    options = Options(
        runs=runs, seed=3, out=out, progress=False, chunk_runs=chunk_runs, workers=workers
    )
    get(name).run(options)
    return (out / f"{name}.json").read_text()


@pytest.mark.parametrize(
    ("name", "runs", "small"),
    [("table1", 40, 7), ("table1", 9, 1), ("table2", 30, 11), ("fig2", 25, 4), ("table3", 8, 3)],
)
def test_the_json_is_bit_identical_for_two_chunk_sizes(tmp_path, name, runs, small):
    """One chunk of every run against chunks of `small` runs (the last one shorter)."""
    assert _json(name, runs, tmp_path, None) == _json(name, runs, tmp_path, small)


@pytest.mark.parametrize(
    ("name", "runs", "small"), [("table1", 40, 7), ("table2", 12, 12), ("fig2", 25, 4)]
)
def test_the_json_is_bit_identical_on_one_or_two_workers(tmp_path, name, runs, small):
    """Chunks (and a chunk's groups) on two forked workers, folded in run order, against
    every run in this process."""
    here = _json(name, runs, tmp_path, None, workers=1)
    assert here == _json(name, runs, tmp_path, small, workers=2)
    assert here == _json(name, runs, tmp_path, None, workers=2)


@pytest.mark.cli
def test_coupled_experiments_cut_their_runs_by_the_run_count_alone(tmp_path):
    """faults, fig4 and compare servo at most COUPLED_CHUNK runs at once, cut the same way
    whatever --chunk-runs says (a run there can depend on the runs beside it)."""
    assert _json("faults", 6, tmp_path, None) == _json("faults", 6, tmp_path, 1)
    for runs in (1, 999, 1000, 2500, 10**6):
        parts = fault_blocks(runs)
        assert [r for _, b in parts for r in b] == list(range(runs))
        assert max(len(b) for _, b in parts) <= COUPLED_CHUNK
        for placement in ("paper", "random"):
            parts = blocks(placement, runs)
            assert [r for _, b in parts for r in b] == list(range(runs))
            assert max(len(b) for _, b in parts) <= COUPLED_CHUNK
