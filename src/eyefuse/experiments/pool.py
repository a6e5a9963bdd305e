"""Independent tasks on worker processes or a Ray cluster, the results in task order.

`Pool(workers, ray).map(fn, tasks)` computes `fn(task)` for every task and returns the
results in the order of `tasks`, whichever order they finish in. An experiment whose
tasks each carry their own random seed (a `numpy.random.SeedSequence`) therefore gives the
same output in this process, on N worker processes or on a Ray cluster.
`Pool.imap(fn, tasks)` yields the same results one by one in task order, with at most a
few tasks per worker handed out or finished and not yet taken (`IMAP_AHEAD`): a Monte
Carlo experiment folds its chunks' statistics in run order in bounded memory.

- one worker: the tasks run here, one after another, with `env` set here as in a worker
  (so that one worker uses one core: `RENDERING` asks for one llvmpipe render thread);
- N workers: N processes started with "spawn" (a fresh interpreter each: a process that
  renders owns its own EGL context, none is inherited from a fork), or with "fork"
  (`start="fork"`: a copy of this process, its modules already imported, which saves each
  worker the ~0.3 s of importing eyefuse; for tasks that only compute, such as the
  simulation's chunks, never for a process that renders or holds a connection);
- `ray="auto"`: a local Ray with N CPUs (started here, on loopback, without dashboard or
  usage statistics, and shut down afterwards; or the Ray this process is connected to);
  `ray=ADDRESS`: the Ray cluster there. A task whose worker process dies is run again, up
  to `max_retries` times, so a killed worker costs no result.

`fn` and the tasks must pickle (a module-level function; Ray also takes closures). `env`
is set in each worker before its first task (where the process's own environment does not
set it already): `RENDERING` is what a worker that renders with MuJoCo needs.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import re
import signal
from collections.abc import Callable, Generator, Mapping, Sequence
from contextlib import closing
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any, TypeVar

from ..errors import ConfigError, EyefuseError, NotInstalledError
from .common import progress

__all__ = ["IMAP_AHEAD", "RENDERING", "START_METHODS", "Pool", "WorkerLost", "available_cores"]

T = TypeVar("T")
R = TypeVar("R")
_Finished = Generator[tuple[int, R], None, None]
"""(task index, result) pairs in the order the tasks finish."""

RENDERING: Mapping[str, str] = {"MUJOCO_GL": "egl", "LP_NUM_THREADS": "1"}
"""The environment of a worker that renders the MuJoCo scene: EGL offscreen rendering
(set before mujoco is imported) and one llvmpipe thread, so that N workers on N cores do
not each start a render thread per core (docs/benchmarks.md, "Table 4 on all cores")."""

START_METHODS = ("spawn", "fork")
"""How local worker processes start (`Pool.start`)."""

IMAP_AHEAD = 2
"""Tasks per worker that `Pool.imap` hands out ahead of the one it yields next: enough to
keep every worker busy while one result waits for an earlier one, few enough that the
results waiting to be taken stay a handful."""

_ADDRESS = re.compile(r"^(ray://)?[A-Za-z0-9._\-\[\]:]+:\d+$")


def available_cores() -> int:
    """The CPU cores this process may run on (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


class WorkerLost(EyefuseError):
    """A worker process died while it ran a task (killed, out of memory, a crash)."""


@dataclass(frozen=True)
class Pool:
    """Where the tasks of a sweep run.

    Attributes:
        workers: worker processes (None: `available_cores()`); with `ray="auto"`, the CPUs
            of the local Ray; ignored with a Ray address (the cluster has its own).
        ray: None (local processes), "auto" (a local Ray) or a Ray cluster's address
            ("HOST:PORT" or "ray://HOST:PORT").
        max_retries: times Ray runs a task again whose worker process died.
        env: environment variables set in every worker before its first task.
        start: how local worker processes start, one of `START_METHODS` ("spawn": a
            fresh interpreter; "fork": a copy of this process, for tasks that neither
            render nor hold connections).
    """

    workers: int | None = None
    ray: str | None = None
    max_retries: int = 3
    env: Mapping[str, str] = field(default_factory=dict)
    start: str = "spawn"

    def __post_init__(self) -> None:
        if self.workers is not None and (
            isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1
        ):
            raise ConfigError("workers", self.workers, "an integer >= 1, or None for every core")
        if self.ray is not None and not (
            self.ray == "auto" or (isinstance(self.ray, str) and _ADDRESS.match(self.ray))
        ):
            raise ConfigError(
                "ray", self.ray, '"auto" or a cluster address HOST:PORT or ray://HOST:PORT'
            )
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int):
            raise ConfigError("max_retries", self.max_retries, "an integer >= 0")
        if self.max_retries < 0:
            raise ConfigError("max_retries", self.max_retries, "an integer >= 0")
        if self.start not in START_METHODS:
            raise ConfigError("start", self.start, "one of " + ", ".join(START_METHODS))

    @property
    def n_workers(self) -> int:
        """The worker count: `workers`, or every core there is."""
        return self.workers if self.workers is not None else available_cores()

    def map(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        desc: str = "tasks",
        show_progress: bool = False,
        done: Callable[[int, R], None] | None = None,
    ) -> list[R]:
        """`[fn(t) for t in tasks]`, computed where this pool says.

        Args:
            fn: the task function; it must pickle (a module-level function).
            tasks: the tasks, each picklable.
            desc: the progress bar's label.
            show_progress: show a progress bar that advances as each task finishes.
            done: called here as `done(i, result)` as soon as task i has finished (in the
                order they finish), e.g. to save what is complete.

        Returns:
            The results, in the order of `tasks`.

        Raises:
            WorkerLost: a worker process died (locally; on Ray after `max_retries`).
            Exception: whatever `fn` raised, for the first task that raised.
        """
        results: list[Any] = [None] * len(tasks)
        with closing(self._finished(fn, tasks, ordered=False)) as finished:
            # closing: stops the workers at once if `done` or a task raises
            for i, result in progress(finished, len(tasks), desc, show_progress):
                results[i] = result
                if done is not None:
                    done(i, result)
        return results

    def imap(
        self,
        fn: Callable[[T], R],
        tasks: Sequence[T],
        desc: str = "tasks",
        show_progress: bool = False,
    ) -> Generator[R, None, None]:
        """`fn(t) for t in tasks`, computed where this pool says, yielded in task order.

        At most `IMAP_AHEAD` tasks per worker are out (running, or finished and waiting
        for an earlier one) beyond the one yielded next, so the results held here stay
        few however many tasks there are. Closing the generator stops the workers.

        Raises:
            WorkerLost, Exception: as `map`.
        """
        with closing(self._finished(fn, tasks, ordered=True)) as finished:
            for _, result in progress(finished, len(tasks), desc, show_progress):
                yield result

    def _finished(self, fn: Callable[[T], R], tasks: Sequence[T], ordered: bool) -> _Finished[R]:
        """(index, result) of every task: in task order if `ordered` (a bounded window of
        tasks out), else as they finish (every task handed out at once)."""
        if self.ray is None and min(self.n_workers, len(tasks)) <= 1:
            _set_env(self.env)
            return ((i, fn(task)) for i, task in enumerate(tasks))
        ahead = IMAP_AHEAD * self.n_workers if ordered else len(tasks)
        runner = self._on_ray if self.ray is not None else self._on_processes
        return _in_window(runner(fn, tasks), len(tasks), ahead, ordered)

    def _on_processes(self, fn: Callable[[T], R], tasks: Sequence[T]) -> _Runner[R]:
        executor = cf.ProcessPoolExecutor(
            max_workers=min(self.n_workers, len(tasks)),
            mp_context=multiprocessing.get_context(self.start),
            initializer=_start_worker,
            initargs=(dict(self.env),),
        )
        futures: dict[cf.Future[R], int] = {}
        finished = 0
        try:
            wanted = yield []
            while True:
                for i in wanted:
                    futures[executor.submit(fn, tasks[i])] = i
                done, _ = cf.wait(futures, return_when=cf.FIRST_COMPLETED)
                out = []
                for future in done:
                    i = futures.pop(future)
                    try:
                        out.append((i, future.result()))
                    except cf.process.BrokenProcessPool as error:
                        raise WorkerLost(
                            f"a worker process died after {finished} of {len(tasks)} tasks "
                            f"had finished ({error}); to survive lost workers, run on Ray "
                            "(--ray)"
                        ) from None
                    finished += 1
                wanted = yield out
        finally:
            executor.shutdown(wait=True, cancel_futures=True)

    def _on_ray(self, fn: Callable[[T], R], tasks: Sequence[T]) -> _Runner[R]:
        ray = _import_ray(local=self.ray == "auto")
        started = False
        if not ray.is_initialized():
            if self.ray == "auto":
                ray.init(
                    address="local",
                    num_cpus=self.n_workers,
                    include_dashboard=False,
                    log_to_driver=False,
                )
            else:
                ray.init(address=self.ray, log_to_driver=False)
            started = True
        index: dict[Any, int] = {}
        try:
            remote = ray.remote(_call).options(num_cpus=1, max_retries=self.max_retries)
            env = dict(self.env)
            wanted = yield []
            while True:
                for i in wanted:
                    index[remote.remote(fn, tasks[i], env)] = i
                # what finished within half a second: Ctrl-C stays responsive
                ready, _ = ray.wait(list(index), num_returns=len(index), timeout=0.5)
                # out of `index` before any result is read: a task that raised must not
                # leave finished ones to be cancelled (cancelling a task that has just
                # finished aborts Ray's driver: "Tried to complete task that was not
                # pending", seen here with Ray 2.61)
                done = [(ref, index.pop(ref)) for ref in ready]
                out = []
                for ref, i in done:
                    try:
                        out.append((i, ray.get(ref)))
                    except _lost_errors(ray) as error:
                        raise WorkerLost(
                            f"task {i} of {len(tasks)} lost its worker "
                            f"{self.max_retries + 1} times ({error})"
                        ) from None
                wanted = yield out
        finally:
            for ref in index:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()


_Runner = Generator[list[tuple[int, R]], list[int], None]
"""A running pool: sent the indices of tasks to start, it yields the (index, result) pairs
that have finished since (at least one while any task is out)."""


def _in_window(runner: _Runner[R], n: int, ahead: int, ordered: bool) -> _Finished[R]:
    """Drive `runner` through `n` tasks with at most `ahead` tasks out beyond the next one
    to yield; yield (index, result) in task order if `ordered`, else as they finish."""
    with closing(runner):
        next(runner)
        started = taken = 0
        waiting: dict[int, R] = {}
        while taken < n:
            limit = min(n, taken + ahead + 1)
            finished = runner.send(list(range(started, limit)))
            started = limit  # taken only grows: so does limit
            if not ordered:
                for pair in finished:
                    taken += 1
                    yield pair
                continue
            waiting.update(finished)
            while taken in waiting:
                yield taken, waiting.pop(taken)
                taken += 1


def _lost_errors(ray: ModuleType) -> tuple[type[BaseException], ...]:
    """The Ray errors that mean a task's worker (or its machine) is gone, not that it raised."""
    e = ray.exceptions
    return (e.WorkerCrashedError, e.NodeDiedError, e.OutOfMemoryError)


def _set_env(env: Mapping[str, str]) -> None:
    """Set `env` in this worker where its environment does not already say otherwise."""
    for key, value in env.items():
        os.environ.setdefault(key, value)


def _start_worker(env: Mapping[str, str]) -> None:
    """A local worker: its environment; Ctrl-C is the parent's to handle (it stops handing
    out tasks and waits for the running ones), not a traceback from every worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _set_env(env)


def _call(fn: Callable[[T], R], task: T, env: Mapping[str, str]) -> R:
    """One Ray task: the worker's environment, then `fn(task)`."""
    _set_env(env)
    return fn(task)


def _import_ray(local: bool) -> ModuleType:
    """`ray`, imported with usage statistics off; for a local Ray, bound to loopback.

    Raises:
        NotInstalledError: ray is missing (the `cluster` extra).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if local:  # Ray's switch for a one-machine Ray: every server on 127.0.0.1
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    try:
        import ray
    except ImportError as exc:
        raise NotInstalledError("ray", "cluster") from exc
    return ray
