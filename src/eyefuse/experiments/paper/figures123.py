"""The paper's Section 3 figures: one approach (Figure 1) and end-position distributions
with 2 and 3 cameras (Figures 2-3), at the `REPRODUCED` reading.

Figures 2-3 run in chunks (`experiments.chunks`) on the experiment's pool (`--workers`,
`--ray`: the same numbers wherever they run); they keep every run's end position (24
bytes a run), which their CSV lists, and scatter the first `FIGURE_RUNS`."""

from __future__ import annotations

import numpy as np

from .. import register
from ..chunks import chunks
from ..common import Options, Report, settings_record, write_csv_rows, write_json
from ..plots import approach_figure, end_distribution_figure
from ..pool import Pool
from ..streams import RunStreams
from .cells import CellTally, run_bytes, run_cell
from .settings import REPRODUCED

__all__: list[str] = []


@register("fig1", "Figure 1: one simulated point-to-point approach under noise", 1)
def fig1(options: Options) -> Report:
    cell, result, world = run_cell(REPRODUCED, "KF", "5p|5mm", 2, 1, options.seed)
    png = approach_figure(
        result.trajectory_mm[:, 0],
        world.target[0],
        result.log.tool_px[:, 0],
        result.log.goal_px[:, 0],
        options.out / "fig1.png",
        f"KF, 5p|5mm, 2 cameras: {cell.n_i_all:.0f} iterations, residual {cell.d_all:.1f} mm",
    )
    data = {
        "iterations": int(result.iterations[0]),
        "residual_mm": cell.d_all,
        "status": result.statuses()[0].name,
        "trajectory_mm": result.trajectory_mm[:, 0],
        "target_mm": world.target[0],
        "settings": {**settings_record(REPRODUCED), "seed": options.seed},
    }
    files = (write_json(options.out, "fig1", data), png)
    text = (
        f"one approach: {data['status']} after {data['iterations']} iterations, "
        f"residual {cell.d_all:.2f} mm"
    )
    return Report(text, files, data)


FIGURE_RUNS = 10_000
"""The most end positions a figure scatters (the first runs); the statistics use all."""


def _ends(task: tuple[int, range, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One chunk (seed, runs, cameras) of Figures 2-3: its runs' final status, correction
    moves, true residual (mm) and end position relative to the target (mm)."""
    seed, runs, cameras = task
    _, result, world = run_cell(REPRODUCED, "KF", "5p|5mm", cameras, RunStreams(seed, runs))
    return result.status, result.iterations, world.residual_mm(), world.tool - world.target


def _end_distribution(name: str, cameras: int, options: Options) -> Report:
    runs, settings = options.n_runs, REPRODUCED
    pool = Pool(options.workers, options.ray, start="fork")
    tally = CellTally(settings.iteration_offset)
    end = np.empty((runs, 3))  # every run's end position: the CSV lists them all
    parts = chunks(runs, run_bytes(settings, cameras), options.chunk_runs, pool.n_workers)
    tasks = [(options.seed, part, cameras) for part in parts]
    for (_, part, _), (status, iterations, residual, ends) in zip(
        tasks, pool.imap(_ends, tasks, name, options.progress), strict=True
    ):
        tally.add(status, iterations, residual)
        end[part.start : part.stop] = ends
    cell = tally.cell()
    shown = min(runs, FIGURE_RUNS)
    png = end_distribution_figure(
        end[:shown],
        options.out / f"{name}.png",
        f"End positions, KF, 5p|5mm, {cameras} cameras, "
        + (f"{runs} runs" if shown == runs else f"the first {shown} of {runs} runs")
        + " (target at origin)",
    )
    cov = np.cov(end.T)
    data = {
        "cameras": cameras,
        "runs": runs,
        "mean_mm": end.mean(axis=0),
        "covariance_mm2": cov,
        "std_mm": np.sqrt(np.diag(cov)),
        "d": cell.d_all,
        "n_i": cell.n_i_all,
        "settings": {**settings_record(REPRODUCED), "seed": options.seed},
    }
    rows = (row for i in range(0, runs, FIGURE_RUNS) for row in end[i : i + FIGURE_RUNS].tolist())
    csv = write_csv_rows(options.out, name, ("x_mm", "y_mm", "z_mm"), rows)
    files = (write_json(options.out, name, data), csv, png)
    std = data["std_mm"]
    text = (
        f"{cameras} cameras: std x/y/z = {std[0]:.2f}/{std[1]:.2f}/{std[2]:.2f} mm, "
        f"mean residual {cell.d_all:.2f} mm, {cell.n_i_all:.1f} iterations"
    )
    return Report(text, files, data)


@register("fig2", "Figure 2: end-position distribution with 2 cameras", 1000)
def fig2(options: Options) -> Report:
    return _end_distribution("fig2", 2, options)


@register("fig3", "Figure 3: end-position distribution with 3 cameras", 1000)
def fig3(options: Options) -> Report:
    return _end_distribution("fig3", 3, options)
