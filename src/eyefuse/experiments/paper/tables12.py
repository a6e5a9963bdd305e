"""The paper's Section 3 simulation: Tables 1-2 (Figures 1-3: `figures123`).

Every table is computed twice: at the `REPRODUCED` reading of the paper's open choices
(the tables' "cells") and at its `AS_PRINTED` reading ("as_printed"), so that both are
always on view; docs/reproduction.md gives the evidence for each reading.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from .. import register
from ..chunks import chunk_tasks, chunks
from ..common import (
    Options,
    Report,
    compare_table,
    relative_difference,
    settings_record,
    write_csv,
    write_json,
)
from ..pool import Pool
from ..streams import RunStreams
from .cells import Cell, CellTally, Stop, add_stops, run_bytes, stops_of_criteria
from .settings import AS_PRINTED, REPRODUCED, PaperSettings

__all__ = ["CRITERIA", "PAPER_RUNS", "PAPER_TABLE1", "PAPER_TABLE2"]

CRITERIA = ("2p", "5p", "3mm", "5mm", "5p|5mm")
PAPER_RUNS = 1000
"""The paper's runs per cell ("The experiments were run 1000 times each")."""

PAPER_TABLE1: dict[tuple[str, str], tuple[int, float, float, float | None]] = {
    # (method, criterion): (n_r, n_i, d, d_m) as printed in Table 1
    ("LS", "2p"): (371, 97, 7.2, 8.5),
    ("LS", "5p"): (1000, 34, 7.1, None),
    ("LS", "3mm"): (166, 106, 5.5, 8.4),
    ("LS", "5mm"): (909, 57, 6.8, 10.1),
    ("LS", "5p|5mm"): (1000, 29, 7.2, None),
    ("KF", "2p"): (380, 97, 6.4, 7.5),
    ("KF", "5p"): (1000, 32, 6.9, None),
    ("KF", "3mm"): (573, 92, 6.0, 8.3),
    ("KF", "5mm"): (1000, 28, 6.6, None),
    ("KF", "5p|5mm"): (1000, 22, 6.9, None),
}

PAPER_TABLE2: dict[tuple[int, str], tuple[float, float]] = {
    # (cameras, criterion): (n_i, d) as printed in Table 2 (KF)
    (2, "2p"): (161, 7.1),
    (2, "5p"): (32, 6.9),
    (2, "3mm"): (138, 7.0),
    (2, "5mm"): (28, 6.6),
    (2, "5p|5mm"): (22, 6.9),
    (3, "2p"): (196, 6.0),
    (3, "5p"): (84, 5.4),
    (3, "3mm"): (78, 5.0),
    (3, "5mm"): (19, 5.6),
    (3, "5p|5mm"): (19, 5.7),
}


def _reported(cell: Cell, over: str) -> dict[str, Any]:
    """A cell as the table reports it: n_i and d averaged `over` 'fired' or 'all' runs
    (both averages stay in the record as n_i_fired/d_fired and n_i_all/d_all)."""
    n_i, d = cell.averaged(over)
    record = asdict(cell)
    record["n_i_fired"], record["d_fired"] = record.pop("n_i"), record.pop("d")
    return {
        "n_r": cell.n_r,
        "n_i": n_i,
        "d": d,
        "d_m": cell.d_m,
        "averaged_over": over,
        **{k: v for k, v in record.items() if k not in ("n_r", "d_m")},
    }


Group = tuple[PaperSettings, str, int]
"""(reading, method, cameras): the cells of one uncapped trajectory per chunk."""


@dataclass(frozen=True)
class _Task:
    """The uncapped batches of some groups on one chunk of runs, every group drawing from
    the chunk's one set of per-run random streams (every cell sees the same starts,
    targets and noise)."""

    seed: int
    runs: range
    groups: tuple[Group, ...]


def _stops(task: _Task) -> list[list[Stop]]:
    """Per group of `task`: where every criterion of `CRITERIA` stops each run."""
    streams = RunStreams(task.seed, task.runs)
    return [
        stops_of_criteria(settings, method, cameras, streams, CRITERIA)
        for settings, method, cameras in task.groups
    ]


def _cells(groups: list[Group], options: Options, label: str) -> dict[Group, dict[str, Cell]]:
    """Every criterion for every group, in chunks of runs: per chunk one uncapped batch
    per group (`stops_of_criteria`), the chunks' batches on the experiment's pool
    (`--workers`, `--ray`; the same numbers wherever they run) and folded here in run
    order (`chunk_tasks`: a chunk's groups split between tasks where there are fewer
    chunks than workers)."""
    pool = Pool(options.workers, options.ray, start="fork")
    tallies = {g: {c: CellTally(g[0].iteration_offset) for c in CRITERIA} for g in groups}
    need = max(run_bytes(settings, cameras) for settings, _, cameras in groups)
    parts = chunks(options.n_runs, need, options.chunk_runs, pool.n_workers)
    tasks = [_Task(options.seed, r, g) for r, g in chunk_tasks(parts, groups, pool.n_workers)]
    for task, stops in zip(tasks, pool.imap(_stops, tasks, label, options.progress), strict=True):
        for group, by_criterion in zip(task.groups, stops, strict=True):
            add_stops(tallies[group], by_criterion)
    return {g: {c: t.cell() for c, t in by.items()} for g, by in tallies.items()}


def _records(
    cells: dict[Group, dict[str, Cell]], settings: PaperSettings, over: str
) -> list[dict[str, Any]]:
    """The cells of one reading as the JSON lists them, n_i and d averaged `over`."""
    out = []
    for (reading, method, cameras), by in cells.items():
        if reading is settings:
            for criterion, cell in by.items():
                record = {"method": method, "cameras": cameras, "criterion": criterion}
                out.append({**record, **_reported(cell, over)})
    return out


def _difference_rows(cells: list[dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for c in cells:
        n_r, n_i, d, d_m = PAPER_TABLE1[(c["method"], c["criterion"])]
        rows.append(
            [
                c["method"],
                c["criterion"],
                c["n_r"],
                n_r,
                relative_difference(c["n_r"] * PAPER_RUNS / c["runs"], n_r),  # rates
                c["n_i"],
                n_i,
                relative_difference(c["n_i"], n_i),
                c["d"],
                d,
                relative_difference(c["d"], d),
                c["d_m"],
                d_m,
            ]
        )
    return rows


_T1_HEADER = [
    "method",
    "criterion",
    "n_r",
    "paper",
    "Δ%",
    "n_i",
    "paper",
    "Δ%",
    "d",
    "paper",
    "Δ%",
    "d_m",
    "paper",
]


@register("table1", "Table 1: LS vs KF under five termination criteria (2 cameras)", 1000)
def table1(options: Options) -> Report:
    groups = [(r, m, 2) for r in (REPRODUCED, AS_PRINTED) for m in ("LS", "KF")]
    by = _cells(groups, options, "table1")
    cells = _records(by, REPRODUCED, REPRODUCED.table1_average)
    printed = _records(by, AS_PRINTED, AS_PRINTED.table1_average)
    data = {
        "cells": cells,
        "settings": {
            **settings_record(REPRODUCED),
            "runs": options.n_runs,
            "seed": options.seed,
            "cameras": 2,
            "reading": "reproduced",
        },
        "as_printed": {"cells": printed, "settings": settings_record(AS_PRINTED)},
        "paper": [
            {"method": m, "criterion": c, "n_r": v[0], "n_i": v[1], "d": v[2], "d_m": v[3]}
            for (m, c), v in PAPER_TABLE1.items()
        ],
    }
    files = (write_json(options.out, "table1", data), write_csv(options.out, "table1", cells))
    text = (
        "Table 1 at the reproduced reading (d in mm; Δ% = ours vs paper, n_r as a share of "
        "the runs)\n"
        + compare_table(_T1_HEADER, _difference_rows(cells))
        + "\n\nTable 1 at the as-printed reading\n"
        + compare_table(_T1_HEADER, _difference_rows(printed))
    )
    return Report(text, files, data)


def _table2_rows(cells: list[dict[str, Any]]) -> list[list[Any]]:
    rows = []
    for c in cells:
        n_i, d = PAPER_TABLE2[(c["cameras"], c["criterion"])]
        rows.append(
            [
                c["cameras"],
                c["criterion"],
                c["n_i"],
                n_i,
                relative_difference(c["n_i"], n_i),
                c["d"],
                d,
                relative_difference(c["d"], d),
            ]
        )
    return rows


def _camera_diff_rows(cells: list[dict[str, Any]]) -> list[list[Any]]:
    """The paper's Diff[%] rows: 3 cameras against 2, ours beside the paper's."""
    by = {(c["cameras"], c["criterion"]): c for c in cells}
    rows = []
    for criterion in CRITERIA:
        two, three = by[(2, criterion)], by[(3, criterion)]
        (pn2, pd2), (pn3, pd3) = PAPER_TABLE2[(2, criterion)], PAPER_TABLE2[(3, criterion)]
        rows.append(
            [
                criterion,
                relative_difference(three["n_i"], two["n_i"]),
                relative_difference(pn3, pn2),
                relative_difference(three["d"], two["d"]),
                relative_difference(pd3, pd2),
            ]
        )
    return rows


_DIFF_HEADER = ["criterion", "n_i Δ% 3 vs 2", "paper", "d Δ% 3 vs 2", "paper"]


_T2_HEADER = ["cameras", "criterion", "n_i", "paper", "Δ%", "d", "paper", "Δ%"]


@register("table2", "Table 2: KF with 2 vs 3 cameras under five criteria", 1000)
def table2(options: Options) -> Report:
    """Table 2 averages n_i and d over all runs (I_max runs included): the paper's
    2-camera row equals Table 1's KF row averaged that way (2p: 0.38·97 + 0.62·200 = 161)."""
    groups = [(r, "KF", j) for r in (REPRODUCED, AS_PRINTED) for j in (2, 3)]
    by = _cells(groups, options, "table2")
    cells = _records(by, REPRODUCED, REPRODUCED.table2_average)
    printed = _records(by, AS_PRINTED, AS_PRINTED.table2_average)
    data = {
        "cells": cells,
        "settings": {
            **settings_record(REPRODUCED),
            "runs": options.n_runs,
            "seed": options.seed,
            "reading": "reproduced",
            "averaged_over": REPRODUCED.table2_average,
        },
        "as_printed": {"cells": printed, "settings": settings_record(AS_PRINTED)},
        "paper": [
            {"cameras": j, "criterion": c, "n_i": v[0], "d": v[1]}
            for (j, c), v in PAPER_TABLE2.items()
        ],
    }
    files = (write_json(options.out, "table2", data), write_csv(options.out, "table2", cells))
    text = (
        "Table 2 at the reproduced reading (KF; n_i and d over "
        + f"{REPRODUCED.table2_average} runs)\n"
        + compare_table(_T2_HEADER, _table2_rows(cells))
        + "\n\nDiff[%] rows: 3 cameras against 2\n"
        + compare_table(_DIFF_HEADER, _camera_diff_rows(cells), digits=0)
        + "\n\nTable 2 at the as-printed reading\n"
        + compare_table(_T2_HEADER, _table2_rows(printed))
    )
    return Report(text, files, data)
