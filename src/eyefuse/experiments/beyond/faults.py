"""Beyond the paper: every failure mode, one failing camera among three, detection on and off.

For each mode of `sim.faults.FAULTS` the same runs (the Section 3 simulation, KF, 5p|5mm,
the standard safety limits with hold, new test moves and stop) are made with the camera
monitor off (every valid camera at weight 1, as in the paper) and on. Two baselines
frame them: all three cameras healthy, and the two healthy cameras alone. A run
succeeds when the termination criterion stopped it with a true residual no larger than
the 99th percentile of the two-healthy-camera baseline (the accuracy the two good
cameras give on their own).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...core.status import Status
from ...sim.faults import FAULTS
from .. import register
from ..common import Options, Report, compare_table, progress, write_csv, write_json
from ..paper.settings import REPRODUCED
from ..plots import faults_figure
from .fault_runs import CRITERION, FaultCell, fault_settings, run_fault_cell

__all__ = ["fault_row"]

BASELINES = ("healthy", "two_healthy")


def fault_row(mode: str, detection: bool, cell: FaultCell, threshold_mm: float) -> dict[str, Any]:
    """One row of faults.json (the keys the issue asks for, then diagnostics)."""
    d = cell.residual_mm
    isolated = cell.isolated_at >= 0
    return {
        "mode": mode,
        "detection": detection,
        "runs": cell.runs,
        "success_rate": float(np.mean(cell.converged & (d <= threshold_mm))),
        "d_mean": float(d.mean()),
        "d_p95": float(np.percentile(d, 95)),
        "n_i": float(cell.iterations.mean()),
        "diverged": cell.count(Status.DIVERGED),
        "max_step_mm": cell.max_step_mm,
        "isolated_after": float(cell.isolated_at[isolated].mean()) if isolated.any() else None,
        "isolated_runs": int(isolated.sum()),
        "healthy_isolated_runs": int(cell.healthy_isolated.sum()),
        "undetermined": cell.count(Status.UNDETERMINED),
        "aborted": cell.count(Status.ABORTED),
        "max_iterations": cell.count(Status.MAX_ITERATIONS),
        "d_over_two_healthy": None,
    }


_HEADER = [
    "mode",
    "detect",
    "success",
    "d_mean",
    "d_p95",
    "vs 2 cams",
    "n_i",
    "diverged",
    "undet.",
    "max step",
    "isolated",
    "after",
    "false iso.",
]


def _table_rows(rows: list[dict[str, Any]]) -> list[list[Any]]:
    return [
        [
            r["mode"],
            "on" if r["detection"] else "off",
            r["success_rate"],
            r["d_mean"],
            r["d_p95"],
            r["d_over_two_healthy"],
            r["n_i"],
            r["diverged"],
            r["undetermined"],
            r["max_step_mm"],
            r["isolated_runs"],
            r["isolated_after"],
            r["healthy_isolated_runs"],
        ]
        for r in rows
    ]


@register(
    "faults",
    "Beyond the paper: each failure mode of one camera among three, detection on vs off",
    1000,
)
def faults(options: Options) -> Report:
    runs = options.n_runs
    settings = REPRODUCED
    grid = [(m, det) for m in (*BASELINES, *FAULTS) for det in (False, True)]
    cells: dict[tuple[str, bool], FaultCell] = {}
    for mode, detect in progress(grid, len(grid), "faults", options.progress):
        fault = FAULTS.get(mode)
        cells[(mode, detect)] = run_fault_cell(
            settings, fault, detect, runs, options.seed, drop_failing=mode == "two_healthy"
        )
    two = cells[("two_healthy", False)]
    threshold = float(np.percentile(two.residual_mm, 99))
    rows = []
    for mode, detect in grid:
        row = fault_row(mode, detect, cells[(mode, detect)], threshold)
        row["d_over_two_healthy"] = row["d_mean"] / float(two.residual_mm.mean())
        rows.append(row)
    png = faults_figure(rows, options.out / "faults.png", threshold)
    data = {
        "rows": rows,
        "success_threshold_mm": threshold,
        "faults": {name: repr(fault) for name, fault in FAULTS.items()},
        "settings": {
            **fault_settings(settings),
            "criterion": CRITERION,
            "estimator": "KF",
            "cameras": 3,
            "failing_camera": "each camera in a third of the runs",
            "runs": runs,
            "seed": options.seed,
        },
    }
    files = (write_json(options.out, "faults", data), write_csv(options.out, "faults", rows), png)
    text = (
        f"One failing camera among three, {runs} runs per row (KF, {CRITERION}); residuals "
        f"in mm, 'vs 2 cams' = d_mean / the two healthy cameras' d_mean; success: stopped "
        f"by the criterion within {threshold:.1f} mm (p99 of the two healthy cameras)\n"
        + compare_table(_HEADER, _table_rows(rows), digits=2)
    )
    return Report(text, files, data)
