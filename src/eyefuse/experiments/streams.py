"""One random stream per Monte Carlo run, so that a run's numbers do not depend on which
runs share its servo call (the chunk size).

Run r of an experiment part (its seed and keys) draws from its own counter-based Philox
stream, keyed by (r, a 64-bit word hashed from the seed and keys): key = [r, word]. Each
stream is cut into blocks of `BLOCK` values; block b of sub-stream s (0: standard normals,
1: uniforms on [0, 1)) is what Philox gives from the counter [0, b, s, 0] on. A block is
therefore a pure function of (seed, keys, r, s, b): any chunk of runs draws exactly its
runs' blocks, and two chunkings of the same runs see the same numbers.

Why this generator, for 10⁷ runs: the world draws a frame's noise for every run of a
batch at once, so a run's draws must come from a stream that can be reached without
drawing the others'. `SeedSequence(seed).spawn(n)` gives such streams but costs about
9 µs a run to build a generator from (hashing); a counter-based generator needs no
hashing: one Philox bit generator is re-keyed per run by setting its state (about 2.4 µs
a run, measured), then fills that run's block of `BLOCK` values with numpy's own
ziggurat (12 ns a value). Blocks are drawn as they are first needed and kept, so the
worlds of one chunk that share runs (every method and reading of Tables 1-2) draw them
once. numpy has no vectorised keyed draw, hence the loop over runs once per block; at
`BLOCK` = 1024 its cost is about 20 % of drawing the values.

`RunGenerator` is a `numpy.random.Generator` whose `normal`, `standard_normal`, `uniform`
and `random` draw (B, ...) arrays, row r from run r's stream, so `SimWorld`,
`sample_scenario` and the faults take it unchanged. Every other method refuses: it would
draw from one stream for the whole batch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["BLOCK", "RunGenerator", "RunStreams", "stream_bytes"]

BLOCK = 1024
"""Values per block of a run's sub-stream (fixed: changing it changes every number)."""

_NORMAL, _UNIFORM = 0, 1
FloatArray = NDArray[np.float64]


def stream_bytes(values_per_run: int) -> int:
    """Bytes `RunStreams` keeps per run for `values_per_run` values of one sub-stream
    (whole blocks of float64)."""
    return 8 * BLOCK * max(1, math.ceil(values_per_run / BLOCK))


class RunStreams:
    """The random streams of runs `runs` of one experiment part, drawn block by block.

    Args:
        seed: the experiment's seed (>= 0).
        runs: the global indices of the runs (e.g. `range(2000, 3000)` for a chunk).
        keys: further integers >= 0 naming the part (a cell, a group): parts with other
            keys never share a stream.
    """

    def __init__(self, seed: int, runs: range, keys: tuple[int, ...] = ()) -> None:
        if len(runs) < 1 or runs.step != 1 or runs.start < 0:
            raise ValueError(f"runs must be a non-empty range of indices >= 0, not {runs}")
        self.runs = runs
        word = np.random.SeedSequence([seed, *keys]).generate_state(1, np.uint64)[0]
        self._word = np.uint64(word)
        self._blocks: dict[tuple[int, int], FloatArray] = {}
        self._bits = np.random.Philox(key=[0, 0])
        self._draw = np.random.Generator(self._bits)
        self._state: Any = self._bits.state  # the dict numpy reads, re-keyed per run

    @property
    def n_runs(self) -> int:
        return len(self.runs)

    def generator(self) -> RunGenerator:
        """A fresh generator at the start of every run's streams (each call starts over:
        worlds made from one `RunStreams` see the same numbers)."""
        return RunGenerator(self)

    def block(self, stream: int, index: int) -> FloatArray:
        """(BLOCK, B) block `index` of sub-stream `stream` of every run, drawn once: column
        r is run r's values, kept value-major so that a frame's few values of every run
        are one contiguous slab (a (B, BLOCK) block's columns would be read with a stride
        of 8 kB, a cache line or more per value)."""
        key = (stream, index)
        if key not in self._blocks:
            self._blocks[key] = np.ascontiguousarray(self._fill(stream, index).T)
        return self._blocks[key]

    def _fill(self, stream: int, index: int) -> FloatArray:
        out = np.empty((self.n_runs, BLOCK))
        state, draw = self._state, self._draw
        inner = state["state"]
        fill: Callable[..., Any] = draw.standard_normal if stream == _NORMAL else draw.random
        counter = np.array([0, index, stream, 0], dtype=np.uint64)
        for i, r in enumerate(self.runs):
            inner["key"] = np.array([r, self._word], dtype=np.uint64)
            inner["counter"] = counter
            state["buffer_pos"] = 4  # empty buffer: the next value comes from the counter
            state["has_uint32"] = 0
            self._bits.state = state
            fill(out=out[i])
        return out


class RunGenerator(np.random.Generator):
    """A generator that draws (B, ...) arrays, row r from run r's own stream.

    Made by `RunStreams.generator()`. Each sub-stream (normals, uniforms) keeps one
    position, the same for every run: a draw of shape (B, *rest) takes the next
    prod(rest) values of each run's sub-stream.
    """

    def __init__(self, streams: RunStreams) -> None:
        super().__init__(np.random.Philox(0))
        self.streams = streams
        self._position = [0, 0]

    def _take(self, stream: int, size: Any) -> FloatArray:
        shape = (size,) if isinstance(size, int | np.integer) else tuple(size or ())
        B = self.streams.n_runs
        if not shape or shape[0] != B:
            raise TypeError(
                f"a RunGenerator of {B} runs draws arrays of shape ({B}, ...), "
                f"one row per run, not size={size!r}"
            )
        m = math.prod(shape[1:])
        if m == 0:
            return np.zeros(shape)
        start = self._position[stream]
        stop = self._position[stream] = start + m
        parts = [
            self.streams.block(stream, b)[max(start - b * BLOCK, 0) : stop - b * BLOCK]
            for b in range(start // BLOCK, -(-stop // BLOCK))
        ]
        values = parts[0] if len(parts) == 1 else np.concatenate(parts, axis=0)
        return np.array(values.T, order="C").reshape(shape)  # a copy, never a view

    def standard_normal(self, size: Any = None, dtype: Any = np.float64, out: Any = None) -> Any:
        if out is not None or np.dtype(dtype) != np.float64:
            raise TypeError("a RunGenerator draws float64 arrays of a given size, no out=")
        return self._take(_NORMAL, size)

    def normal(self, loc: ArrayLike = 0.0, scale: ArrayLike = 1.0, size: Any = None) -> Any:
        return np.add(loc, np.multiply(scale, self._take(_NORMAL, size)))

    def random(self, size: Any = None, dtype: Any = np.float64, out: Any = None) -> Any:
        if out is not None or np.dtype(dtype) != np.float64:
            raise TypeError("a RunGenerator draws float64 arrays of a given size, no out=")
        return self._take(_UNIFORM, size)

    def uniform(self, low: ArrayLike = 0.0, high: ArrayLike = 1.0, size: Any = None) -> Any:
        low_a = np.asarray(low, dtype=float)
        return low_a + (np.asarray(high, dtype=float) - low_a) * self._take(_UNIFORM, size)


_DRAWS = {"standard_normal", "normal", "random", "uniform"}


def _refuse(name: str) -> Callable[..., Any]:
    def refused(self: RunGenerator, *args: Any, **kwargs: Any) -> Any:
        raise TypeError(
            f"RunGenerator.{name}: a per-run generator draws only "
            + ", ".join(sorted(_DRAWS))
            + " (B, ...) arrays; use a numpy Generator for anything else"
        )

    return refused


for _name in dir(np.random.Generator):
    if not _name.startswith("_") and _name not in _DRAWS:
        if callable(getattr(np.random.Generator, _name)):
            setattr(RunGenerator, _name, _refuse(_name))
