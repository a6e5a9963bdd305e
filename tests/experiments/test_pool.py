"""experiments.pool: tasks on worker processes, results in task order, errors surfaced."""

import os
import subprocess
import sys
import time

import pytest

from eyefuse.errors import ConfigError
from eyefuse.experiments.pool import IMAP_AHEAD, Pool, WorkerLost, available_cores


def square_late(x: int) -> tuple[int, int, str | None]:
    """x², this process, an environment variable; the first tasks take longest."""
    time.sleep(0.05 * (5 - x) if x < 5 else 0)
    return x * x, os.getpid(), os.environ.get("EYEFUSE_POOL_TEST")


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError(f"task {x} refused")
    return x


def die_on_two(x: int) -> int:
    if x == 2:
        os._exit(9)  # the worker process dies, as if killed
    time.sleep(0.5)
    return x


def killed_always(x: int) -> int:
    os.kill(os.getpid(), 9)
    return x


def test_results_come_back_in_task_order_from_worker_processes():
    done = []
    pool = Pool(workers=2, env={"EYEFUSE_POOL_TEST": "set in the worker"})
    results = pool.map(square_late, range(8), done=lambda i, r: done.append((i, r[0])))
    assert [r[0] for r in results] == [x * x for x in range(8)]
    assert {r[1] for r in results} != {os.getpid()}  # ran elsewhere
    assert len({r[1] for r in results}) <= 2
    assert {r[2] for r in results} == {"set in the worker"}
    assert sorted(done) == [(x, x * x) for x in range(8)]  # every task reported once


def started_at(x: int) -> tuple[int, float]:
    """x and when this task started (the first tasks take longest)."""
    begun = time.monotonic()
    time.sleep(0.05 * (4 - x) if x < 4 else 0)
    return x, begun


@pytest.mark.parametrize("start", ["spawn", "fork"])
def test_imap_yields_in_task_order_with_a_bounded_window(start):
    """imap hands out at most IMAP_AHEAD tasks per worker beyond the next to yield, and
    yields in task order although the first tasks finish last."""
    pool = Pool(workers=2, start=start)
    seen = []
    for x, begun in pool.imap(started_at, range(12)):
        seen.append((x, begun, time.monotonic()))
    assert [x for x, _, _ in seen] == list(range(12))
    window = IMAP_AHEAD * 2
    for x, begun, _ in seen:
        if x > window:  # task x started only after task x - window - 1 was yielded
            assert begun >= seen[x - window - 1][2]


def test_imap_of_one_worker_runs_here_and_closing_it_stops_early():
    calls = []
    gen = Pool(workers=1).imap(lambda x: calls.append(x) or x, range(10))
    assert [next(gen), next(gen)] == [0, 1]
    gen.close()
    assert calls == [0, 1]


def test_fork_workers_inherit_this_process_s_modules():
    """A forked worker starts as a copy of this process (no import of its own)."""
    results = Pool(workers=2, start="fork").map(square_late, range(4))
    assert [r[0] for r in results] == [0, 1, 4, 9]
    assert {r[1] for r in results} != {os.getpid()}


def test_one_worker_runs_here_in_order():
    done = []
    results = Pool(workers=1).map(square_late, range(4), done=lambda i, r: done.append(i))
    assert [r[0] for r in results] == [0, 1, 4, 9]
    assert {r[1] for r in results} == {os.getpid()}
    assert done == [0, 1, 2, 3]
    assert Pool(workers=4).map(square_late, [2]) == [(4, os.getpid(), None)]  # one task: here


def test_one_worker_has_the_workers_environment(monkeypatch):
    """One worker is one core: the tasks that run here see `env` as a worker would (where
    this process's environment does not already say otherwise)."""
    monkeypatch.setenv("EYEFUSE_POOL_TEST", "")  # recorded, so the test leaves it as it was
    monkeypatch.delenv("EYEFUSE_POOL_TEST")
    results = Pool(workers=1, env={"EYEFUSE_POOL_TEST": "here"}).map(square_late, [1, 2])
    assert {r[2] for r in results} == {"here"}
    monkeypatch.setenv("EYEFUSE_POOL_TEST", "the caller's")
    results = Pool(workers=1, env={"EYEFUSE_POOL_TEST": "here"}).map(square_late, [1, 2])
    assert {r[2] for r in results} == {"the caller's"}


def test_a_task_that_raises_raises_its_error():
    with pytest.raises(ValueError, match="task 3 refused"):
        Pool(workers=2).map(fail_on_three, range(6))
    with pytest.raises(ValueError, match="task 3 refused"):
        Pool(workers=1).map(fail_on_three, range(6))


def test_a_dead_worker_process_is_a_clear_error():
    with pytest.raises(WorkerLost, match="worker process died after"):
        Pool(workers=2).map(die_on_two, range(4))


def test_the_default_is_every_core_this_process_may_use():
    assert available_cores() == len(os.sched_getaffinity(0))
    assert Pool().n_workers == available_cores()
    assert Pool(workers=3).n_workers == 3


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("workers", 0),
        ("workers", 2.0),
        ("workers", True),
        ("start", "forkserver"),
        ("ray", "localhost"),
        ("ray", ""),
        ("ray", "host:port"),
        ("max_retries", -1),
    ],
)
def test_bad_settings_are_refused_by_name(field, value):
    with pytest.raises(ConfigError, match=field):
        Pool(**{field: value})


@pytest.mark.parametrize("address", ["auto", "127.0.0.1:6379", "ray://head.example:10001"])
def test_ray_addresses_are_accepted(address):
    assert Pool(ray=address).ray == address


# --- on Ray -------------------------------------------------------------------------------


def _carrying(tag: str) -> list[int]:
    """The processes whose environment holds EYEFUSE_POOL_TAG=tag."""
    found = []
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/environ", "rb") as fh:
                if f"EYEFUSE_POOL_TAG={tag}".encode() in fh.read().split(b"\0"):
                    found.append(int(pid))
        except OSError:  # gone, or not ours
            pass
    return found


@pytest.mark.usefixtures("time_limit")
def test_ray_auto_starts_a_local_ray_and_leaves_no_process_behind(tmp_path):
    pytest.importorskip("ray", reason="ray is not installed: pip install 'eyefuse[cluster]'")
    tag = f"{os.getpid()}-{time.time_ns()}"
    script = (
        "import math, ray\n"
        "from eyefuse.experiments.pool import Pool\n"
        "print(Pool(workers=2, ray='auto').map(math.factorial, range(6)))\n"
        "print(ray.is_initialized())\n"
    )
    env = {**os.environ, "EYEFUSE_POOL_TAG": tag}
    env.pop("RAY_ADDRESS", None)
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=180
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["[1, 1, 2, 6, 24, 120]", "False"]
    deadline = time.monotonic() + 30
    while _carrying(tag) and time.monotonic() < deadline:  # Ray's processes end soon after
        time.sleep(0.5)
    assert _carrying(tag) == []


@pytest.fixture
def ray_here(ray_local):
    """The session's Ray, sending this module's functions by value (workers cannot import
    a test module)."""
    ray_local.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield ray_local
    ray_local.cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@pytest.mark.usefixtures("time_limit")
def test_on_ray_the_results_and_errors_are_the_local_ones(ray_here):
    done = []
    pool = Pool(ray="auto", env={"EYEFUSE_POOL_TEST": "set in the worker"})
    results = pool.map(square_late, range(8), done=lambda i, r: done.append(i))
    assert [r[0] for r in results] == [x * x for x in range(8)]
    assert {r[2] for r in results} == {"set in the worker"}
    assert os.getpid() not in {r[1] for r in results}
    assert sorted(done) == list(range(8))
    assert ray_here.is_initialized()  # attached to the running Ray: left running
    with pytest.raises(ValueError, match="task 3 refused"):
        pool.map(fail_on_three, range(6))


@pytest.mark.usefixtures("time_limit")
def test_on_ray_a_killed_worker_costs_no_task(ray_here, tmp_path):
    attempts = tmp_path / "attempts"
    attempts.mkdir()

    def killed_once(x: int) -> int:  # a closure: Ray sends it by value
        import os
        import signal
        import time
        from pathlib import Path

        tries = Path(attempts) / str(x)
        tries.write_text(tries.read_text() + "." if tries.exists() else ".")
        if x == 3 and tries.read_text() == ".":
            os.kill(os.getpid(), signal.SIGKILL)  # the worker process dies mid-sweep
        time.sleep(0.2)
        return x * x

    assert Pool(ray="auto").map(killed_once, range(8)) == [x * x for x in range(8)]
    tries = {int(p.name): len(p.read_text()) for p in attempts.iterdir()}
    assert tries == {x: 2 if x == 3 else 1 for x in range(8)}  # the killed task ran again

    with pytest.raises(WorkerLost, match="lost its worker"):
        Pool(ray="auto", max_retries=0).map(killed_always, [1])
