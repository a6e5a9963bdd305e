"""Table 3 (paper Section 4): a relative goal, with and without new test moves near it.

"Table 3: Simulation of end position residual using new test moves after 9 iterations."
The paper simulates its experiment set-up; our reading of it:

- geometry of Section 4: the tool starts at (150, 250, 0) mm, the hole is at
  (-30, 340, 163) mm, three cameras about 1.5 m away (the paper's xz, yz, xy views at
  1.5 m around the midpoint of start and goal; the experiment's own placement is not
  given);
- the goal is 50 mm above the hole. The paper writes Δc = (0, 0, -50) mm for "a point
  above the selected target"; we read that as hole - goal in its frame, i.e. the goal
  offset goal - hole = (0, 0, +50) mm in ours (z up). Δc is projected into each camera
  through R̂^j = F^j D⁻¹ from the test moves (eq. 4), which holds only near where they were
  made: that error is what the new test moves remove;
- "with new tests": after exactly 9 correction iterations a second set of test moves
  is made, and only then may the criterion stop the run; "without": one set at the start;
- the paper does not say how noisy Table 3's simulation is. Its "with new tests"
  residuals (0.6-2.0 mm) are far below the noise-limited residuals of Section 3 (5-7 mm),
  so the rows are computed at three noise levels: none, σ² = 5 px² (Section 3 as
  printed) and the reproduced σ of Tables 1-2; the KF and gain are the reproduced ones.
d is the true distance of the tool to the goal at the end, averaged over all runs.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from ...core.status import Status
from ...methods import make_estimator
from ...servo import servo
from ...servo.memory import servo_run_bytes
from ...sim import Scenario, SimWorld, paper_cameras
from .. import register
from ..chunks import Mean, Quantile, chunk_tasks, chunks
from ..common import (
    Options,
    Report,
    compare_table,
    relative_difference,
    settings_record,
    write_csv,
    write_json,
)
from ..plots import table3_figure
from ..pool import Pool
from ..streams import RunStreams, stream_bytes
from .settings import REPRODUCED
from .tables12 import CRITERIA

__all__ = ["GOAL_OFFSET_MM", "HOLE_MM", "PAPER_TABLE3", "START_MM"]

START_MM = (150.0, 250.0, 0.0)
HOLE_MM = (-30.0, 340.0, 163.0)
GOAL_OFFSET_MM = (0.0, 0.0, 50.0)
CAMERA_DISTANCE_MM = 1500.0
RETEST_AFTER = 9
_CONVERGED = [int(s) for s in Status if s.converged]

PAPER_TABLE3: dict[str, tuple[float, float]] = {
    # criterion: (d without, d with new tests), mm, as printed
    "2p": (3.6, 2.0),
    "5p": (3.7, 0.6),
    "3mm": (3.6, 0.8),
    "5mm": (3.7, 0.6),
    "5p|5mm": (4.1, 0.9),
}


def _noise_levels() -> dict[str, float]:
    return {"none": 0.0, "as printed": float(np.sqrt(5.0)), "reproduced": REPRODUCED.noise_px}


Key = tuple[str, bool, float]
"""(criterion, new test moves, noise σ in px): one cell."""


def _runs_bytes() -> int:
    """Bytes one run takes in a chunk: the servo's arrays and its streams (two sets of
    test moves, one frame per iteration, 12 normals a frame)."""
    iterations = REPRODUCED.correction_limit
    return servo_run_bytes(3, iterations) + stream_bytes(12 * (iterations + 10))


_Task = tuple[int, range, tuple[Key, ...]]
"""(seed, runs, cells): the cells of one chunk of runs, from the chunk's one set of
per-run streams (the same noise in every cell)."""


def _chunk(task: _Task) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per cell of `task`: each run's distance to the goal (mm), correction moves and
    whether it converged."""
    seed, part, keys = task
    streams = RunStreams(seed, part)
    goal = np.asarray(HOLE_MM) + np.asarray(GOAL_OFFSET_MM)
    centre = tuple((np.asarray(START_MM) + goal) / 2)
    cameras = paper_cameras(3, distance_mm=CAMERA_DISTANCE_MM, centre_mm=centre)
    start, hole = np.tile(START_MM, (len(part), 1)), np.tile(HOLE_MM, (len(part), 1))
    out = []
    for criterion, retest, noise_px in keys:
        world = SimWorld(cameras, Scenario(start, hole), noise_px, streams.generator())
        config = replace(
            REPRODUCED.servo_config(criterion),
            goal_offset_mm=GOAL_OFFSET_MM,
            retest_after=RETEST_AFTER if retest else None,
        )
        result = servo(world, make_estimator("KF", kalman=REPRODUCED.kalman), config)
        d = np.linalg.norm(world.tool - goal, axis=1)
        out.append((d, result.iterations, np.isin(result.status, _CONVERGED)))
    return out


def _cells(keys: list[Key], runs: int, seed: int, options: Options | None = None) -> list[dict]:
    """The statistics of every cell of `keys`, the runs in chunks on the experiment's pool
    (`--workers`, `--ray`; the same numbers wherever they run), folded here in run order."""
    stats = {k: (Mean(), Quantile(runs), Mean(), Mean()) for k in keys}  # d, d, n_i, conv.
    chunk_runs = options.chunk_runs if options is not None else None
    pool = Pool(options.workers if options else 1, options.ray if options else None, start="fork")
    parts = chunks(runs, _runs_bytes(), chunk_runs, pool.n_workers)
    tasks: list[_Task] = [(seed, r, k) for r, k in chunk_tasks(parts, keys, pool.n_workers)]
    show = options is not None and options.progress
    for (_, _, cells), found in zip(tasks, pool.imap(_chunk, tasks, "table3", show), strict=True):
        for key, (d, iterations, converged) in zip(cells, found, strict=True):
            d_mean, d_order, n_i, conv = stats[key]
            d_mean.add(d)
            d_order.add(d)
            n_i.add(iterations)
            conv.add(converged)
    return [
        {
            "criterion": criterion,
            "new_tests": retest,
            "noise_px": noise_px,
            "runs": runs,
            "d": d_mean.mean,
            "d_median": d_order.median,
            "d_p95": d_order.percentile(95),
            "n_i": n_i.mean,
            "converged": converged.mean,
        }
        for (criterion, retest, noise_px), (d_mean, d_order, n_i, converged) in stats.items()
    ]


def _cell(criterion: str, retest: bool, noise_px: float, runs: int, seed: int) -> dict[str, Any]:
    """One cell on its own (the same numbers as in the table)."""
    return _cells([(criterion, retest, noise_px)], runs, seed)[0]


@register(
    "table3",
    "Table 3: relative goal (50 mm above the hole), residual without and with new test moves",
    1000,
)
def table3(options: Options) -> Report:
    runs = options.n_runs
    levels = _noise_levels()
    grid = [(n, c, r) for n in levels for c in CRITERIA for r in (False, True)]
    keys = [(c, r, levels[n]) for n, c, r in grid]
    found = _cells(keys, runs, options.seed, options)
    cells = [{"noise": n, **cell} for (n, _, _), cell in zip(grid, found, strict=True)]
    by = {(c["noise"], c["criterion"], c["new_tests"]): c for c in cells}
    blocks, rows_csv = [], cells
    header = ["criterion", "d without", "paper", "Δ%", "d with", "paper", "Δ%", "n_i w/o", "n_i w/"]
    for level, sigma in levels.items():
        rows = []
        for c in CRITERIA:
            w, n = by[(level, c, True)], by[(level, c, False)]
            pw, pn = PAPER_TABLE3[c][1], PAPER_TABLE3[c][0]
            rows.append([c, n["d"], pn, relative_difference(n["d"], pn), w["d"], pw,
                         relative_difference(w["d"], pw), n["n_i"], w["n_i"]])  # fmt: skip
        blocks.append(f"noise σ = {sigma:.2f} px ({level})\n" + compare_table(header, rows))
    data = {
        "cells": cells,
        "paper": [
            {"criterion": c, "d_without": v[0], "d_with": v[1]} for c, v in PAPER_TABLE3.items()
        ],
        "settings": {
            **settings_record(REPRODUCED, leave_out=("safety",)),
            "estimator": "KF",
            "start_mm": START_MM,
            "hole_mm": HOLE_MM,
            "goal_offset_mm": GOAL_OFFSET_MM,
            "camera_distance_mm": CAMERA_DISTANCE_MM,
            "cameras": 3,
            "retest_after": RETEST_AFTER,
            "noise_levels_px": levels,
            "runs": runs,
            "seed": options.seed,
        },
    }
    png = table3_figure(
        cells,
        PAPER_TABLE3,
        options.out / "table3.png",
        f"Relative goal 50 mm above the hole: new test moves after {RETEST_AFTER} iterations",
    )
    files = (
        write_json(options.out, "table3", data),
        write_csv(options.out, "table3", rows_csv),
        png,
    )
    text = (
        f"Table 3: residual d to the goal (50 mm above the hole), mm, mean of {runs} runs; "
        f"new test moves after {RETEST_AFTER} iterations\n\n" + "\n\n".join(blocks)
    )
    return Report(text, files, data)
