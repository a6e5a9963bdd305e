"""One Monte Carlo cell of the Section 3 simulation and the statistics the tables show."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ...core.affine import affine_from_test_moves
from ...core.status import Status
from ...core.termination import Progress, Termination
from ...methods import make_estimator
from ...servo import ServoConfig, ServoResult, servo
from ...sim import SimWorld
from ..common import generator
from .settings import PaperSettings

__all__ = ["Cell", "cells_on_one_trajectory", "run_cell", "run_uncapped", "stops_on_trajectory"]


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
        n_i_se, d_se: standard errors of n_i and d.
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
    runs: int
    statuses: dict[str, int]

    def averaged(self, over: str) -> tuple[float | None, float | None]:
        """(n_i, d) averaged over the runs that fired ('fired') or over all runs ('all')."""
        return (self.n_i, self.d) if over == "fired" else (self.n_i_all, self.d_all)


def _mean(x: np.ndarray) -> float | None:
    return float(np.mean(x)) if x.size else None


def _se(x: np.ndarray) -> float | None:
    return float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else None


def summarise(
    status: NDArray[np.int8],
    iterations: NDArray[np.int64],
    residual_mm: np.ndarray,
    settings: PaperSettings,
) -> Cell:
    """Table statistics of B runs: their final `Status` codes (B,), correction moves (B,)
    and true final residuals (B,), mm."""
    fired = np.isin(status, [s for s in Status if s.converged])
    capped = status == Status.MAX_ITERATIONS
    n = settings.reported_iterations(iterations).astype(float)
    return Cell(
        n_r=int(fired.sum()),
        n_i=_mean(n[fired]),
        d=_mean(residual_mm[fired]),
        d_m=_mean(residual_mm[capped]),
        n_i_all=float(n.mean()),
        d_all=float(residual_mm.mean()),
        n_i_se=_se(n[fired]),
        d_se=_se(residual_mm[fired]),
        runs=int(status.size),
        statuses={s.name: int(np.sum(status == s)) for s in Status if np.any(status == s)},
    )


def run_cell(
    settings: PaperSettings, method: str, criterion: str, n_cameras: int, runs: int, seed: int
) -> tuple[Cell, ServoResult, SimWorld]:
    """Run one cell. Every cell with the same seed sees the same starts and targets."""
    rng = generator(seed)
    world = settings.world(n_cameras, runs, rng)
    estimator = make_estimator(method, kalman=settings.kalman)
    result = servo(world, estimator, settings.servo_config(criterion))
    cell = summarise(result.status, result.iterations, world.residual_mm(), settings)
    return cell, result, world


def run_uncapped(
    settings: PaperSettings, method: str, n_cameras: int, runs: int, seed: int
) -> tuple[ServoResult, SimWorld, ServoConfig]:
    """The batch `run_cell` would run, with no convergence criterion and I_max + 1
    iterations: every criterion can be evaluated on it afterwards (`stops_on_trajectory`).
    """
    rng = generator(seed)
    world = settings.world(n_cameras, runs, rng)
    config = replace(
        settings.servo_config("5p"),  # the criterion is replaced: none, I_max + 1
        termination=Termination((), settings.max_iterations + 1),
    )
    result = servo(world, make_estimator(method, kalman=settings.kalman), config)
    return result, world, config


def cells_on_one_trajectory(
    settings: PaperSettings,
    method: str,
    criteria: Sequence[str],
    n_cameras: int,
    runs: int,
    seed: int,
) -> dict[str, Cell]:
    """`run_cell` for every criterion of `criteria`, from one uncapped batch.

    Bit for bit what one `run_cell` per criterion gives (tests/experiments/test_fit.py):
    a criterion only stops runs, and the world draws its noise for all runs alike.
    """
    result, world, config = run_uncapped(settings, method, n_cameras, runs, seed)
    cells = {}
    for criterion in criteria:
        termination = Termination.parse(criterion, settings.correction_limit, settings.step_measure)
        status, at, residual = stops_on_trajectory(
            result, world.target, config.D, termination, config.require_evidence
        )
        cells[criterion] = summarise(status, at, residual, settings)
    return cells


def stops_on_trajectory(
    result: ServoResult,
    target_mm: NDArray[np.float64],
    test_moves_mm: NDArray[np.float64],
    termination: Termination,
    require_evidence: bool = False,
) -> tuple[NDArray[np.int8], NDArray[np.int64], NDArray[np.float64]]:
    """Where `termination` would have stopped each run of one batch that ran uncapped.

    `result` comes from a servo call with no convergence criterion and more iterations
    than `termination.max_iterations`. A criterion only stops runs, and the world draws
    its noise for all runs alike, so applying `termination` to the logged frames gives
    what a servo call with it would have given (`tests/experiments/test_fit.py` checks
    this against direct calls). A run the safety checks stopped in the batch stops there
    too, unless the criterion fired first.

    Args:
        result: the uncapped batch (B runs), e.g. from `run_uncapped`.
        target_mm: (B, 3) the runs' targets, mm.
        test_moves_mm: (3, 3) D, the batch's test moves as columns, mm.
        termination: the criteria and the cap I_max to evaluate.
        require_evidence: apply `ServoConfig.require_evidence` (the paper's settings do not).

    Returns:
        status: (B,) the `Status` each run would have ended with.
        at: (B,) the correction moves it would have made.
        residual_mm: (B,) its true distance to the target there, mm.
    """
    log = result.log
    affine = affine_from_test_moves(result.H, test_moves_mm)
    in_use = log.weights > 0
    ended, ended_at = result.status, result.iterations
    cap = termination.max_iterations
    B = ended.size
    status = np.full(B, Status.RUNNING, dtype=np.int8)
    at = np.full(B, cap, dtype=np.int64)
    for k in range(cap + 1):
        running = status == Status.RUNNING
        safety_stop = running & (ended != Status.MAX_ITERATIONS) & (ended_at == k)
        progress = Progress(
            k,
            log.tool_px[k],
            log.tool_px[k - 1] if k else log.tool_px[k],
            in_use[k] & (in_use[k - 1] if k else in_use[k]),
            log.move_mm[:k],
            affine,
        )
        fire = termination.check(progress)
        if require_evidence:  # as the servo does: a claim stands only on evidence
            claims = np.isin(fire, [s for s in Status if s.converged])
            fire[claims & ~log.evidence[k]] = Status.RUNNING
        new = running & (fire != Status.RUNNING)
        status[new] = fire[new]
        at[new] = k
        late = safety_stop & (status == Status.RUNNING)
        status[late] = ended[late]
        at[late] = k
        if not np.any(status == Status.RUNNING):
            break
    positions = result.trajectory_mm[3:]  # after k correction moves: positions[k]
    residual = np.linalg.norm(positions[at, np.arange(B)] - target_mm, axis=1)
    return status, at, residual
