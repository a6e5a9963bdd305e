"""Independent tasks on worker processes or a Ray cluster, the results in task order.

`Pool(workers, ray).map(fn, tasks)` computes `fn(task)` for every task and returns the
results in the order of `tasks`, whichever order they finish in. An experiment whose
tasks each carry their own random seed (a `numpy.random.SeedSequence`) therefore gives the
same output in this process, on N worker processes or on a Ray cluster.

- one worker: the tasks run here, one after another, with `env` set here as in a worker
  (so that one worker uses one core: `RENDERING` asks for one llvmpipe render thread);
- N workers: N processes started with "spawn" (a fresh interpreter each: a process that
  renders owns its own EGL context, none is inherited from a fork);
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

__all__ = ["RENDERING", "Pool", "WorkerLost", "available_cores"]

T = TypeVar("T")
R = TypeVar("R")
_Finished = Generator[tuple[int, R], None, None]
"""(task index, result) pairs in the order the tasks finish."""

RENDERING: Mapping[str, str] = {"MUJOCO_GL": "egl", "LP_NUM_THREADS": "1"}
"""The environment of a worker that renders the MuJoCo scene: EGL offscreen rendering
(set before mujoco is imported) and one llvmpipe thread, so that N workers on N cores do
not each start a render thread per core (docs/benchmarks.md, "Table 4 on all cores")."""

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
    """

    workers: int | None = None
    ray: str | None = None
    max_retries: int = 3
    env: Mapping[str, str] = field(default_factory=dict)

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
        finished: _Finished[R]
        if self.ray is not None:
            finished = self._on_ray(fn, tasks)
        elif min(self.n_workers, len(tasks)) <= 1:
            _set_env(self.env)
            finished = ((i, fn(task)) for i, task in enumerate(tasks))
        else:
            finished = self._on_processes(fn, tasks)
        with closing(finished):  # stops the workers at once if `done` or a task raises
            for i, result in progress(finished, len(tasks), desc, show_progress):
                results[i] = result
                if done is not None:
                    done(i, result)
        return results

    def _on_processes(self, fn: Callable[[T], R], tasks: Sequence[T]) -> _Finished[R]:
        executor = cf.ProcessPoolExecutor(
            max_workers=min(self.n_workers, len(tasks)),
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_start_worker,
            initargs=(dict(self.env),),
        )
        try:
            futures = {executor.submit(fn, task): i for i, task in enumerate(tasks)}
            for count, future in enumerate(cf.as_completed(futures)):
                try:
                    result = future.result()
                except cf.process.BrokenProcessPool as error:
                    raise WorkerLost(
                        f"a worker process died after {count} of {len(tasks)} tasks had "
                        f"finished ({error}); to survive lost workers, run on Ray (--ray)"
                    ) from None
                yield futures[future], result
        finally:
            executor.shutdown(wait=True, cancel_futures=True)

    def _on_ray(self, fn: Callable[[T], R], tasks: Sequence[T]) -> _Finished[R]:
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
        pending: list[Any] = []
        try:
            remote = ray.remote(_call).options(num_cpus=1, max_retries=self.max_retries)
            env = dict(self.env)
            refs = [remote.remote(fn, task, env) for task in tasks]
            index = {ref: i for i, ref in enumerate(refs)}
            pending = list(refs)
            while pending:  # what finished within half a second: Ctrl-C stays responsive
                ready, pending = ray.wait(pending, num_returns=len(pending), timeout=0.5)
                for ref in ready:
                    try:
                        result = ray.get(ref)
                    except _lost_errors(ray) as error:
                        raise WorkerLost(
                            f"task {index[ref]} of {len(tasks)} lost its worker "
                            f"{self.max_retries + 1} times ({error})"
                        ) from None
                    yield index[ref], result
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()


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
