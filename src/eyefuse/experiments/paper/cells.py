"""One Monte Carlo cell of the Section 3 simulation and the statistics the tables show."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...core.affine import affine_from_test_moves
from ...core.status import Status
from ...core.termination import Progress, Termination
from ...methods import make_estimator
from ...servo import ServoResult, servo
from ...sim import SimWorld
from .settings import PaperSettings

__all__ = ["Cell", "run_cell", "stops_on_trajectory"]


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


def summarise(result: ServoResult, residual_mm: np.ndarray, settings: PaperSettings) -> Cell:
    """Table statistics of one servo result and the true final residuals (B,), mm."""
    fired = np.isin(result.status, [s for s in Status if s.converged])
    capped = result.status == Status.MAX_ITERATIONS
    n = settings.reported_iterations(result.iterations).astype(float)
    return Cell(
        n_r=int(fired.sum()),
        n_i=_mean(n[fired]),
        d=_mean(residual_mm[fired]),
        d_m=_mean(residual_mm[capped]),
        n_i_all=float(n.mean()),
        d_all=float(residual_mm.mean()),
        n_i_se=_se(n[fired]),
        d_se=_se(residual_mm[fired]),
        runs=int(result.status.size),
        statuses={
            s.name: int(np.sum(result.status == s)) for s in Status if np.any(result.status == s)
        },
    )


def run_cell(
    settings: PaperSettings, method: str, criterion: str, n_cameras: int, runs: int, seed: int
) -> tuple[Cell, ServoResult, SimWorld]:
    """Run one cell. Every cell with the same seed sees the same starts and targets."""
    rng = np.random.default_rng(seed)
    world = settings.world(n_cameras, runs, rng)
    estimator = make_estimator(method, kalman=settings.kalman)
    result = servo(world, estimator, settings.servo_config(criterion))
    return summarise(result, world.residual_mm(), settings), result, world


def stops_on_trajectory(
    result: ServoResult, test_moves_mm: NDArray[np.float64], termination: Termination
) -> tuple[NDArray[np.int8], NDArray[np.int64]]:
    """Where `termination` would have stopped each run of one batch that ran uncapped.

    `result` comes from a servo call with no convergence criterion and more iterations
    than `termination.max_iterations`. A criterion only stops runs, and the world draws
    its noise for all runs alike, so applying `termination` to the logged frames gives
    what a servo call with it would have given (`tests/experiments/test_fit.py` checks
    this against direct calls). A run the safety checks stopped in the batch stops there
    too, unless the criterion fired first.

    Args:
        result: the uncapped batch (B runs).
        test_moves_mm: (3, 3) D, the batch's test moves as columns, mm.
        termination: the criteria and the cap I_max to evaluate.

    Returns:
        status: (B,) the `Status` each run would have ended with.
        at: (B,) the correction moves it would have made.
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
        new = running & (fire != Status.RUNNING)
        status[new] = fire[new]
        at[new] = k
        late = safety_stop & (status == Status.RUNNING)
        status[late] = ended[late]
        at[late] = k
        if not np.any(status == Status.RUNNING):
            break
    return status, at
