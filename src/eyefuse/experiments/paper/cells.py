"""One Monte Carlo cell of the Section 3 simulation and the statistics the tables show.

This is the one home of "evaluate the termination criteria on a logged trajectory":
`run_uncapped` servos a batch with no criterion for I_max + 1 iterations and
`stops_on_trajectory` applies any `Termination` to its log with the real criterion
classes; Tables 1-2 (`tables12`) and the fit (`fit`) both use them. Cells are streamed:
a `CellTally` takes the runs chunk by chunk (`experiments.chunks`), each run from its
own random stream (`experiments.streams`), and gives the same `Cell` whatever the chunks.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ...core.affine import affine_from_test_moves
from ...core.status import CONVERGED, Status
from ...core.termination import Criterion, Progress, Termination
from ...methods import make_estimator
from ...servo import ServoConfig, ServoResult, servo
from ...servo.memory import servo_run_bytes
from ...sim import SimWorld
from ..chunks import Mean
from ..streams import RunStreams, stream_bytes
from .settings import PaperSettings

__all__ = [
    "Cell",
    "CellTally",
    "add_stops",
    "cells_on_one_trajectory",
    "run_bytes",
    "run_cell",
    "run_uncapped",
    "stops_of_criteria",
    "stops_on_trajectory",
    "summarise",
]

_CONVERGED = [int(s) for s in Status if s.converged]
_RUNNING, _MAX_ITERATIONS = int(Status.RUNNING), int(Status.MAX_ITERATIONS)


@dataclass(frozen=True)
class Cell:
    """The outcome of one table cell: B runs of one method under one criterion.

    Attributes:
        n_r: runs stopped by the criterion (not by I_max).
        n_i: mean iterations of those runs, counted as the settings say (correction moves,
            plus the three test moves where `count_test_moves`).
        d: mean 3D residual of those runs, mm.
        d_m: mean 3D residual of the runs stopped by I_max, mm (None if there are none).
        n_i_all, d_all: the same means over every run (I_max runs count I_max iterations).
        n_i_se, d_se, d_m_se, n_i_all_se, d_all_se: standard errors of those means.
        runs: B.
        statuses: runs per `Status` name.
    """

    n_r: int
    n_i: float | None
    d: float | None
    d_m: float | None
    n_i_all: float
    d_all: float
    n_i_se: float | None
    d_se: float | None
    d_m_se: float | None
    n_i_all_se: float | None
    d_all_se: float | None
    runs: int
    statuses: dict[str, int]

    def averaged(self, over: str) -> tuple[float | None, float | None]:
        """(n_i, d) averaged over the runs that fired ('fired') or over all runs ('all')."""
        return (self.n_i, self.d) if over == "fired" else (self.n_i_all, self.d_all)


class CellTally:
    """A `Cell` accumulated over chunks of runs (fed in run order).

    Args:
        offset: added to every run's correction moves to give the n_i the table counts
            (`PaperSettings.reported_iterations`: 3 where the test moves count).
    """

    def __init__(self, offset: int = 0) -> None:
        self.offset = offset
        self.n_fired, self.d_fired, self.d_capped = Mean(), Mean(), Mean()
        self.n_all, self.d_all = Mean(), Mean()
        self.statuses = np.zeros(max(int(s) for s in Status) + 1, dtype=np.int64)

    def add(
        self, status: NDArray[np.int8], iterations: NDArray[np.int64], residual_mm: np.ndarray
    ) -> None:
        """The next runs' final `Status` codes (n,), correction moves (n,) and true final
        residuals (n,), mm."""
        fired = np.isin(status, _CONVERGED)
        capped = status == Status.MAX_ITERATIONS
        n = np.asarray(iterations, dtype=float) + self.offset
        self.n_fired.add(n, fired)
        self.d_fired.add(residual_mm, fired)
        self.d_capped.add(residual_mm, capped)
        self.n_all.add(n)
        self.d_all.add(residual_mm)
        self.statuses += np.bincount(status, minlength=self.statuses.size)

    def cell(self) -> Cell:
        """The cell of every run added."""
        n_all, d_all = self.n_all.mean, self.d_all.mean
        assert n_all is not None and d_all is not None, "no runs were added"
        return Cell(
            n_r=self.n_fired.count,
            n_i=self.n_fired.mean,
            d=self.d_fired.mean,
            d_m=self.d_capped.mean,
            n_i_all=n_all,
            d_all=d_all,
            n_i_se=self.n_fired.se,
            d_se=self.d_fired.se,
            d_m_se=self.d_capped.se,
            n_i_all_se=self.n_all.se,
            d_all_se=self.d_all.se,
            runs=self.n_all.count,
            statuses={s.name: int(self.statuses[s]) for s in Status if self.statuses[s]},
        )


def summarise(
    status: NDArray[np.int8],
    iterations: NDArray[np.int64],
    residual_mm: np.ndarray,
    settings: PaperSettings,
) -> Cell:
    """Table statistics of B runs: their final `Status` codes (B,), correction moves (B,)
    and true final residuals (B,), mm."""
    tally = CellTally(settings.iteration_offset)
    tally.add(status, iterations, residual_mm)
    return tally.cell()


def run_cell(
    settings: PaperSettings,
    method: str,
    criterion: str,
    n_cameras: int,
    runs: int | RunStreams,
    seed: int = 1,
) -> tuple[Cell, ServoResult, SimWorld]:
    """Run one cell in one servo call: runs 0 .. runs - 1 of `seed`'s streams, or the runs
    of `runs` when it is a chunk's `RunStreams`."""
    streams = runs if isinstance(runs, RunStreams) else RunStreams(seed, range(runs))
    world = settings.world(n_cameras, streams.n_runs, streams.generator())
    estimator = make_estimator(method, kalman=settings.kalman)
    result = servo(world, estimator, settings.servo_config(criterion))
    cell = summarise(result.status, result.iterations, world.residual_mm(), settings)
    return cell, result, world


def run_uncapped(
    settings: PaperSettings, method: str, n_cameras: int, streams: RunStreams
) -> tuple[ServoResult, SimWorld, ServoConfig]:
    """The batch `run_cell` would run on `streams`' runs, with no convergence criterion
    and I_max + 1 iterations: every criterion can be evaluated on it afterwards
    (`stops_on_trajectory`)."""
    world = settings.world(n_cameras, streams.n_runs, streams.generator())
    config = replace(
        settings.servo_config("5p"),  # the criterion is replaced: none, I_max + 1
        termination=Termination((), settings.max_iterations + 1),
    )
    result = servo(world, make_estimator(method, kalman=settings.kalman), config)
    return result, world, config


def run_bytes(settings: PaperSettings, n_cameras: int) -> int:
    """Bytes one run of an uncapped batch (`run_uncapped`) takes: the servo's arrays and
    its random streams (4J normals a frame: one frame per iteration and four for the test
    moves; the scenario's three normals and three uniforms)."""
    iterations = settings.max_iterations + 1
    normals = 4 * n_cameras * (iterations + 5) + 3
    return servo_run_bytes(n_cameras, iterations) + stream_bytes(normals) + stream_bytes(3)


def add_stops(tallies: Mapping[str, CellTally], stops: Sequence[Stop]) -> None:
    """Add the next runs to the tally of every criterion of `tallies` (criterion text ->
    tally), from where each criterion stopped them (`stops_of_criteria` of the same
    criteria, in the same order)."""
    for tally, (status, at, residual) in zip(tallies.values(), stops, strict=True):
        tally.add(status, at, residual)


def stops_of_criteria(
    settings: PaperSettings,
    method: str,
    n_cameras: int,
    streams: RunStreams,
    criteria: Sequence[str],
) -> list[Stop]:
    """Where each criterion of `criteria` stops each of `streams`' runs, from one
    uncapped batch (`run_uncapped`, `stops_on_trajectory`).

    Bit for bit what one `run_cell` per criterion gives (tests/experiments/test_fit.py):
    a criterion only stops runs, and the world draws its noise for all runs alike.
    """
    result, world, config = run_uncapped(settings, method, n_cameras, streams)
    terminations = [
        Termination.parse(criterion, settings.correction_limit, settings.step_measure)
        for criterion in criteria
    ]
    return stops_on_trajectory(
        result, world.target, config.D, terminations, config.require_evidence
    )


def cells_on_one_trajectory(
    settings: PaperSettings,
    method: str,
    criteria: tuple[str, ...],
    n_cameras: int,
    runs: int,
    seed: int,
) -> dict[str, Cell]:
    """`run_cell` for every criterion of `criteria`, from one uncapped batch of `runs`."""
    tallies = {c: CellTally(settings.iteration_offset) for c in criteria}
    streams = RunStreams(seed, range(runs))
    add_stops(tallies, stops_of_criteria(settings, method, n_cameras, streams, criteria))
    return {c: t.cell() for c, t in tallies.items()}


Stop = tuple[NDArray[np.int8], NDArray[np.int64], NDArray[np.float64]]
"""Where a termination stops each run of a batch: status, correction moves, residual mm."""


class _Once(Criterion):
    """A criterion evaluated once per frame, however many terminations hold it."""

    def __init__(self, inner: Criterion) -> None:
        self.inner, self.status = inner, inner.status
        self._frame: tuple[int, NDArray[np.bool_]] | None = None

    @property
    def label(self) -> str:
        return self.inner.label

    def fired(self, progress: Progress) -> NDArray[np.bool_]:
        if self._frame is None or self._frame[0] != progress.iteration:
            self._frame = (progress.iteration, self.inner.fired(progress))
        return self._frame[1]


def stops_on_trajectory(
    result: ServoResult,
    target_mm: NDArray[np.float64],
    test_moves_mm: NDArray[np.float64],
    terminations: Sequence[Termination],
    require_evidence: bool = False,
) -> list[Stop]:
    """Where each of `terminations` would have stopped each run of one batch that ran
    uncapped.

    `result` comes from a servo call with no convergence criterion and more iterations
    than any `max_iterations` of `terminations`. A criterion only stops runs, and the
    world draws its noise for all runs alike, so applying a termination to the logged
    frames gives what a servo call with it would have given (`tests/experiments/
    test_fit.py` checks this against direct calls). A run the safety checks stopped in
    the batch stops there too, unless the criterion fired first. Every frame's `Progress`
    is made once, and a criterion that several terminations hold is evaluated once.

    Args:
        result: the uncapped batch (B runs), e.g. from `run_uncapped`.
        target_mm: (B, 3) the runs' targets, mm.
        test_moves_mm: (3, 3) D, the batch's test moves as columns, mm.
        terminations: the criteria and caps I_max to evaluate.
        require_evidence: apply `ServoConfig.require_evidence` (the paper's settings do not).

    Returns:
        Per termination: (B,) the `Status` each run would have ended with, (B,) the
        correction moves it would have made, (B,) its true distance to the target
        there, mm.
    """
    once: dict[Criterion, _Once] = {}
    shared = [
        Termination(tuple(once.setdefault(c, _Once(c)) for c in t.criteria), t.max_iterations)
        for t in terminations
    ]
    log = result.log
    affine = affine_from_test_moves(result.H, test_moves_mm)
    in_use = log.weights > 0
    ended, ended_at = result.status, result.iterations
    B = ended.size
    # the iteration at which the batch's safety checks stopped a run (-1: they did not)
    safety_at = np.where(ended != _MAX_ITERATIONS, ended_at, -1)
    status = [np.full(B, _RUNNING, dtype=np.int8) for _ in shared]
    at = [np.full(B, t.max_iterations, dtype=np.int64) for t in shared]
    running_runs = [B] * len(shared)
    for k in range(max(t.max_iterations for t in shared) + 1):
        open_ = [i for i, t in enumerate(shared) if k <= t.max_iterations and running_runs[i] > 0]
        if not open_:
            break
        progress = Progress(
            k,
            log.tool_px[k],
            log.tool_px[k - 1] if k else log.tool_px[k],
            in_use[k] & (in_use[k - 1] if k else in_use[k]),
            log.move_mm[:k],
            affine,
        )
        safety_stop = safety_at == k
        for i in open_:
            running = status[i] == _RUNNING
            fire = shared[i].check(progress)
            if require_evidence:  # as the servo does: a claim stands only on evidence
                fire[CONVERGED[fire] & ~log.evidence[k]] = _RUNNING
            new = running & (fire != _RUNNING)
            status[i][new] = fire[new]
            at[i][new] = k
            late = running & safety_stop & (status[i] == _RUNNING)
            status[i][late] = ended[late]
            at[i][late] = k
            running_runs[i] -= int(np.count_nonzero(new)) + int(np.count_nonzero(late))
    positions = result.trajectory_mm[3:]  # after k correction moves: positions[k]
    return [
        (s, a, np.linalg.norm(positions[a, np.arange(B)] - target_mm, axis=1))
        for s, a in zip(status, at, strict=True)
    ]
