"""`eyefuse reproduce` refuses bad input before it computes anything."""

import pytest

import eyefuse.experiments.common as common
from eyefuse.cli import main
from eyefuse.experiments.common import ResourceError, check_memory, estimated_memory


@pytest.mark.parametrize("seed", ["-1", "abc", "1.5"])
def test_a_bad_seed_is_an_argparse_error(seed, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", "fig1", "--seed", seed])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err and "integer >= 0" in err
    assert "Traceback" not in err


@pytest.mark.cli
def test_seed_zero_is_allowed(tmp_path):
    assert main(["reproduce", "fig1", "--seed", "0", "--out", str(tmp_path), "--no-progress"]) == 0


def test_runs_beyond_the_memory_are_refused_with_both_numbers(tmp_path, monkeypatch, capsys):
    # 10^9 runs: one chunk fits, but what every cell keeps per run (128 bytes) does not
    monkeypatch.setattr(common, "available_memory", lambda: 1_000_000_000)
    runs = 10**9
    code = main(["reproduce", "table1", "--runs", str(runs), "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert str(estimated_memory(runs, 1_000_000_000)) in err
    assert "1000000000 bytes" in err
    assert list(tmp_path.iterdir()) == []  # refused before the output folder was touched


def test_the_memory_estimate_is_one_chunk_and_a_little_per_run():
    big = 10**12
    assert estimated_memory(2000, big) == 2 * estimated_memory(1000, big)
    # 1000 runs of 201 iterations: well under a GB, so the default runs always pass
    assert 10**7 < estimated_memory(1000, big) < 10**9
    # 10^7 runs: one chunk (at most 1 GiB) and 128 bytes a run
    assert estimated_memory(10**7, big) <= (1 << 30) + 128 * 10**7


def test_check_memory_passes_when_it_fits_or_is_unknown(monkeypatch):
    check_memory(1000, available=10**12)
    check_memory(10**7, available=8 * 10**9)  # chunked: 10^7 runs fit in 8 GB
    with pytest.raises(ResourceError):
        check_memory(1000, available=10**5)  # not even one run of the servo fits
    monkeypatch.setattr(common, "available_memory", lambda: None)
    check_memory(10**12)  # unknown memory: no check


def test_a_chunk_beyond_the_memory_is_refused(monkeypatch):
    from eyefuse.experiments import chunks

    monkeypatch.setattr(chunks, "available_memory", lambda: 10**9)
    with pytest.raises(ResourceError, match="--chunk-runs 100000"):
        chunks.chunk_size(100_000, chunk_runs=100_000)
    assert chunks.chunk_size(100_000, chunk_runs=100) == 100


def test_available_memory_reads_proc_meminfo():
    memory = common.available_memory()
    assert memory is None or memory > 0


def test_the_command_line_starts_without_the_heavy_libraries():
    """Building the parser (every command pays it) imports no scipy, MuJoCo, OpenCV,
    matplotlib, Zenoh or Ray: each is imported where it is used. scipy.spatial alone
    costs 0.3-0.5 s, a third of `eyefuse reproduce table1`."""
    import subprocess
    import sys

    script = (
        "import sys, eyefuse.cli as c; c._parser(); "
        "heavy = ('scipy', 'mujoco', 'cv2', 'matplotlib', 'zenoh', 'ray', 'starlette'); "
        "print(sorted({m.split('.')[0] for m in sys.modules} & set(heavy)))"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True
    )
    assert out.stdout.strip() == "[]", out.stdout
