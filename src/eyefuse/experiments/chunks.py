"""Chunked Monte Carlo: how many runs one servo call takes, and statistics over chunks.

An experiment with R runs per cell simulates them in chunks (consecutive run indices, at
most `chunk` runs each, split evenly: `plan`), so that memory is bounded by the chunk,
not by R. Each run draws from its own random stream (`experiments.streams`), so a run's
numbers do not depend on the chunk it is in, and the statistics below are combined so
that they do not depend on where the chunks were cut: the same bits for any chunk size.

- `Sum` adds per-run values in fixed blocks of `SUM_BLOCK` consecutive runs (each block
  summed by numpy in the same order whatever the chunks) and the block sums with
  `math.fsum` (exactly rounded): a mean is Sum / count, a standard error comes from the
  sums of x and x².
- `Quantile` gives exact order statistics (numpy's default linear interpolation): it
  keeps the largest (1 − q) · capacity + 2 values seen, which hold the order statistics
  an upper quantile q of at most `capacity` values needs (for a median: half of them).
  That is the only memory that grows with R: 8 bytes × (1 − q) per run and quantity.

The chunk is derived from a memory budget (`memory_budget`: a quarter of the available
memory, at most `MAX_BUDGET`) and the bytes one run needs in a servo call (the caller's
estimate, `servo.memory.servo_run_bytes` plus its random streams), at most `MAX_CHUNK`
runs (where the servo is fastest), or given (`Options.chunk_runs`, `--chunk-runs`).
faults, fig4 and compare always cut their runs into `COUPLED_CHUNK`s (see there).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..servo.memory import ResourceError, available_memory

__all__ = [
    "BUDGET_FRACTION",
    "COUPLED_CHUNK",
    "MAX_BUDGET",
    "MAX_CHUNK",
    "SUM_BLOCK",
    "Mean",
    "Quantile",
    "Sum",
    "chunk_size",
    "chunk_tasks",
    "chunks",
    "memory_budget",
    "plan",
]

MAX_BUDGET = 1 << 30
"""The most memory (bytes) the runs of one chunk may take by default: 1 GiB."""
BUDGET_FRACTION = 0.25
"""The share of the available memory a chunk may take by default."""
MAX_CHUNK = 2000
"""The most runs in a chunk by default: the servo is fastest per run near this batch size
(Table 1's uncapped KF batch, CPU time per run on the 2-core machine of
docs/benchmarks.md: 286, 240, 212, 223, 225 µs at 500, 1000, 2000, 4000, 8000 runs)."""
SUM_BLOCK = 1024
"""Consecutive runs whose values `Sum` adds as one block (fixed: the bits depend on it)."""
COUPLED_CHUNK = 1000
"""Runs per servo call of the experiments whose runs are coupled within a call (faults,
fig4, compare): there a run that makes new test moves (a rescue, longer test moves)
takes frames for the whole batch, so the other runs' later frames draw further along
their streams, and a run's numbers depend on the runs beside it. Those experiments
therefore always cut their runs the same way, into chunks of at most this many (their
memory per chunk is a few hundred MB at most), whatever `--chunk-runs` says."""

FloatArray = NDArray[np.float64]
G = TypeVar("G")


def memory_budget(available: int | None = None) -> int:
    """Bytes one chunk may take: `BUDGET_FRACTION` of `available` (None: the machine's
    `available_memory()`), at most `MAX_BUDGET` (also when the memory is unknown)."""
    available = available_memory() if available is None else available
    if available is None:
        return MAX_BUDGET
    return max(1, min(MAX_BUDGET, int(available * BUDGET_FRACTION)))


def chunk_size(bytes_per_run: int, chunk_runs: int | None = None, budget: int | None = None) -> int:
    """Runs per chunk: `chunk_runs` if given, else as many as the budget holds (>= 1), at
    most `MAX_CHUNK`.

    Args:
        bytes_per_run: what one run takes in a servo call and its evaluation, bytes.
        chunk_runs: the caller's choice (`--chunk-runs`), or None.
        budget: bytes a chunk may take (None: `memory_budget()`).

    Raises:
        ResourceError: `chunk_runs` runs would need more than the available memory.
    """
    if chunk_runs is not None:
        available = available_memory()
        need = chunk_runs * bytes_per_run
        if available is not None and need > available:
            raise ResourceError(
                f"--chunk-runs {chunk_runs} would need about {need / 1e9:.3g} GB ({need} "
                f"bytes) at once, more than the {available / 1e9:.3g} GB ({available} bytes) "
                "of memory available: use fewer runs per chunk (or leave --chunk-runs out)"
            )
        return chunk_runs
    budget = memory_budget() if budget is None else budget
    return max(1, min(MAX_CHUNK, budget // max(1, bytes_per_run)))


def chunks(
    runs: int, bytes_per_run: int, chunk_runs: int | None = None, workers: int = 1
) -> list[range]:
    """Runs 0 .. runs - 1 in chunks of at most `chunk_size(bytes_per_run, chunk_runs)`,
    the memory shared by `workers` chunks in memory at once (one in every worker)."""
    return plan(runs, chunk_size(bytes_per_run * workers, chunk_runs))


def chunk_tasks(
    parts: Sequence[range], groups: Sequence[G], workers: int
) -> list[tuple[range, tuple[G, ...]]]:
    """The (chunk, groups) tasks of an experiment whose every chunk of runs is simulated
    once per group (a method, a reading, a cell) from the chunk's one set of streams:
    one task per chunk with all its groups, or, where there are fewer chunks than
    `workers`, each chunk's groups dealt round-robin into as many tasks as keep every
    worker busy (each task then draws its runs' streams itself), in run order."""
    split = max(1, min(len(groups), -(-workers // max(1, len(parts)))))
    return [(runs, tuple(groups[i::split])) for runs in parts for i in range(split)]


def plan(runs: int, size: int, start: int = 0) -> list[range]:
    """Runs `start` .. `start + runs - 1` in ceil(runs / size) chunks of nearly equal size
    (they differ by at most one run), in order."""
    if runs < 1 or size < 1:
        raise ValueError(f"runs and size must be >= 1, not {runs} and {size}")
    n = -(-runs // size)
    edges = [start + (i * runs) // n for i in range(n + 1)]
    return [range(a, b) for a, b in itertools.pairwise(edges)]


class Sum:
    """Σ over runs of per-run values (scalars or arrays of one shape) fed in run order, in
    chunks of any size; the same float whatever the chunks.

    Args:
        shape: the shape of one run's value (() for a number).
    """

    def __init__(self, shape: tuple[int, ...] = ()) -> None:
        self.shape = shape
        self._carry = np.zeros((0, *shape))
        # the block sums so far, 8 bytes a block and value, in an array grown by doubling
        self._sums = np.zeros((0, math.prod(shape)))
        self._blocks = 0

    def add(self, values: ArrayLike) -> None:
        """Add the values (n, *shape) of the next n runs."""
        v = np.asarray(values, dtype=float).reshape(-1, *self.shape)
        if self._carry.shape[0]:
            v = np.concatenate([self._carry, v])
        full = v.shape[0] // SUM_BLOCK * SUM_BLOCK
        if full:  # each block summed along a contiguous last axis: numpy's pairwise order
            blocks = v[:full].reshape(-1, SUM_BLOCK, math.prod(self.shape))
            self._keep(np.ascontiguousarray(blocks.transpose(0, 2, 1)).sum(axis=-1))
        self._carry = v[full:].copy()

    def _keep(self, sums: FloatArray) -> None:
        n = self._blocks + sums.shape[0]
        if n > self._sums.shape[0]:
            grown = np.zeros((max(n, 2 * self._sums.shape[0], 16), self._sums.shape[1]))
            grown[: self._blocks] = self._sums[: self._blocks]
            self._sums = grown
        self._sums[self._blocks : n] = sums
        self._blocks = n

    @property
    def total(self) -> FloatArray | float:
        """The sum: a float for scalar values, else an array of `shape`."""
        carry = np.ascontiguousarray(self._carry.reshape(-1, math.prod(self.shape)).T)
        stacked = np.concatenate([self._sums[: self._blocks], carry.sum(axis=-1)[None]])
        out = np.array([math.fsum(column) for column in stacked.T]).reshape(self.shape)
        return float(out) if not self.shape else out


class Mean:
    """Mean and standard error of per-run values over the runs of a mask, streamed.

    `add(x, mask)` for every chunk; `mean` and `se` (std with ddof = 1 over √n) at the end,
    None where there are too few values. The standard error comes from Σx and Σx²: its
    rounding error is about 1e-16 · mean²/variance, negligible for the tables' numbers.
    """

    def __init__(self) -> None:
        self.count = 0
        self._x, self._x2 = Sum(), Sum()

    def add(self, values: ArrayLike, mask: ArrayLike | None = None) -> None:
        x = np.asarray(values, dtype=float)
        if mask is not None:
            m = np.asarray(mask, dtype=bool)
            x = np.where(m, x, 0.0)
            self.count += int(m.sum())
        else:
            self.count += x.size
        self._x.add(x)
        self._x2.add(x * x)

    @property
    def total(self) -> float:
        return float(self._x.total)

    @property
    def mean(self) -> float | None:
        return self.total / self.count if self.count else None

    @property
    def se(self) -> float | None:
        n = self.count
        if n < 2:
            return None
        s, s2 = self.total, float(self._x2.total)
        variance = max(0.0, (s2 - s * s / n) / (n - 1))
        return math.sqrt(variance / n)


class Quantile:
    """Exact quantiles q of at most `capacity` per-run values fed in chunks.

    Keeps the largest ⌈(1 − q_min)·capacity⌉ + 2 values, q_min the smallest quantile asked
    for: they hold every order statistic an upper quantile needs. `percentile(p)` is
    numpy's `np.percentile(all values, p)` (linear interpolation), `median` its
    `np.median`.

    Args:
        capacity: the most values that will be added (the runs of the cell).
        lowest: the smallest quantile that will be asked for, in [0, 1].
    """

    def __init__(self, capacity: int, lowest: float = 0.5) -> None:
        if not 0 <= lowest <= 1:
            raise ValueError(f"lowest must be a quantile in [0, 1], not {lowest}")
        self.count = 0
        self._lowest = lowest
        self._keep = max(1, min(capacity, math.ceil((1 - lowest) * capacity) + 2))
        self._parts: list[FloatArray] = []
        self._held = 0

    def add(self, values: ArrayLike, mask: ArrayLike | None = None) -> None:
        x = np.asarray(values, dtype=float).ravel()
        if mask is not None:
            x = x[np.asarray(mask, dtype=bool).ravel()]
        self.count += x.size
        self._parts.append(x.copy())
        self._held += x.size
        if self._held > 2 * self._keep:  # cut back now and then: linear time overall
            self._parts = [self._top()]
            self._held = self._parts[0].size

    def _top(self) -> FloatArray:
        """The `_keep` largest values held (all of them if fewer)."""
        held = np.concatenate(self._parts) if self._parts else np.zeros(0)
        if held.size <= self._keep:
            return held
        return np.partition(held, held.size - self._keep)[held.size - self._keep :]

    def _order(self, indices: Iterable[int]) -> list[float]:
        """The order statistics (0 = smallest) at `indices` of every value added."""
        ordered = np.sort(self._top())
        skipped = self.count - ordered.size
        out = []
        for i in indices:
            if i < skipped:
                raise ValueError(
                    f"order statistic {i} of {self.count} values is below the kept top "
                    f"(quantiles >= {self._lowest} only)"
                )
            out.append(float(ordered[i - skipped]))
        return out

    def count_above(self, x: float) -> int:
        """How many of the values added are greater than `x`.

        Raises:
            ValueError: `x` is below the smallest value kept (and some were not kept).
        """
        top = self._top()
        if self.count > top.size and (top.size == 0 or x < top.min()):
            raise ValueError(f"{x} is below the values kept (quantiles >= {self._lowest} only)")
        return int(np.sum(top > x))

    def percentile(self, p: float) -> float | None:
        """np.percentile(values, p) of the values added (None if there are none)."""
        n = self.count
        if n == 0:
            return None
        q = np.float64(p) / 100
        virtual = (n - 1) * q  # numpy's linear method, then its interpolation
        below = np.floor(virtual)
        lo, hi = (int(np.clip(i, 0, n - 1)) for i in (below, below + 1))
        t = virtual - below
        a, b = self._order((lo, hi))
        diff = b - a
        return float(b - diff * (1 - t)) if t >= 0.5 else float(a + diff * t)

    @property
    def median(self) -> float | None:
        """np.median of the values added (None if there are none)."""
        n = self.count
        if n == 0:
            return None
        if n % 2:
            return self._order((n // 2,))[0]
        a, b = self._order((n // 2 - 1, n // 2))
        return float(np.mean([a, b]))
