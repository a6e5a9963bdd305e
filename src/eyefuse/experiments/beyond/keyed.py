"""`eyefuse reproduce keyed`: the keyed peg in the MuJoCo scene, 4 camera placements x 16
runs, like Table 4 (issue 11, docs/orientation.md "The scene").

Each series re-places the three cameras as Table 4's series do (`paper.table4.series_config`:
azimuth ±10°, elevation ±5°, distance ±100 mm, roll ±5°, sensor noise 1/2/3/4 grey levels);
each run draws the block's pose (`scene.keyed.sample_block_pose`: turned by up to ±45°
about the vertical, tilted by up to 15°), the start (the paper's ±40 mm per axis) and its
image noise from its own seed, and runs `scene.keyed_run.run_keyed`. The runs go through
`experiments.pool` (--workers, --ray; the same JSON whichever runs them) with a
checkpoint per series (--resume).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...errors import EyefuseError
from .. import register
from ..checkpoint import Checkpoint, run_cells
from ..common import Options, Report, compare_table, write_csv, write_json
from ..pool import RENDERING, Pool

if TYPE_CHECKING:
    from ...scene.config import DemoConfig

__all__ = ["DONE", "run_keyed_sweep"]

SERIES = 4
START_JITTER_MM = 40.0
METHOD = "km-rls"
"""The position stages' procedure (`scene.PROCEDURES`), with its stop relaxed to
"cov<0.3mm/0.05mm": the covariance of the 95 mm offset's carry does not fall under
0.3 mm (measured: every stage ran to I_max)."""
TERMINATION = "cov<0.3mm/0.05mm"
DONE = {"inserted": 63, "residual_mm": 1.0, "orientation_deg": 0.5}
"""Issue 11's done criteria for 64 runs: insertions, mean position and orientation
residual before the insertion."""


@dataclass(frozen=True)
class Run:
    """One keyed run: its series' configuration, indices and own random stream."""

    config: DemoConfig
    series: int
    run: int
    seed: np.random.SeedSequence
    perspective: str


def base_config() -> DemoConfig:
    """The demo's scene with the position stages' procedure (`METHOD`, `TERMINATION`)."""
    from msgspec.structs import replace

    from ...scene.config import DemoConfig
    from ...scene.procedure import with_method

    base = DemoConfig()
    proc = replace(with_method(base.procedure, METHOD), termination=TERMINATION)
    return replace(base, procedure=proc)


def _one_run(task: Run) -> dict[str, Any]:
    """One run's row of keyed.json (plus `seconds`, for the CSV)."""
    from msgspec.structs import replace

    from ...scene.keyed import sample_block_pose
    from ...scene.keyed_run import run_keyed

    cfg, rng = task.config, np.random.default_rng(task.seed)
    block = sample_block_pose(rng)
    start = np.asarray(cfg.scene.start_mm) + rng.uniform(-START_JITTER_MM, START_JITTER_MM, 3)
    cfg = replace(cfg, scene=replace(cfg.scene, start_mm=tuple(start)))
    row: dict[str, Any] = {
        "series": task.series + 1,
        "run": task.run + 1,
        "start_mm": start.round(2),
        "yaw_deg": round(block.yaw_deg, 3),
        "tilt_deg": round(block.tilt_deg, 3),
        "tilt_towards_deg": round(block.tilt_towards_deg, 3),
    }
    try:
        res = run_keyed(cfg, block, rng, perspective=task.perspective)
    except EyefuseError as error:  # reported as a failed run, never silently dropped
        return {**row, "status": "FAILED", "error": str(error), "inserted": False}
    except Exception as error:  # a defect: the run fails with its type, the sweep goes on
        message = f"{type(error).__name__}: {error}"
        return {**row, "status": "FAILED", "error": message, "inserted": False}
    return {
        **row,
        "status": res.status.name,
        "orientation_status": res.orientation_status.name,
        "iterations": list(res.iterations),
        "stages": list(res.stages),
        "d": res.residual_mm,
        "tip_mm": res.tip_residual_mm,
        "orientation_error_deg": res.orientation_error_deg,
        "lateral_mm": res.lateral_mm,
        "end_offset_mm": res.end_offset_mm.round(3),
        "inserted": res.inserted,
        "depth_mm": round(res.depth_mm, 2),
        "unrefined": res.unrefined,
        "seconds": round(res.seconds["setup"] + res.seconds["servo"] + res.seconds["insertion"], 2),
        "error": "",
    }


def _stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if r["status"] != "FAILED"]

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in ok])) if ok else float("nan")

    return {
        "runs": len(rows),
        "d": mean("d"),
        "tip_mm": mean("tip_mm"),
        "orientation_deg": mean("orientation_error_deg"),
        "orientation_p95_deg": float(np.percentile([r["orientation_error_deg"] for r in ok], 95))
        if ok
        else float("nan"),
        "lateral_mm": mean("lateral_mm"),
        "n_i": float(np.mean([sum(r["iterations"]) for r in ok])) if ok else float("nan"),
        "inserted": int(sum(bool(r["inserted"]) for r in rows)),
        "failed": len(rows) - len(ok),
    }


def run_keyed_sweep(
    runs_per_series: int = 16,
    seed: int = 1,
    out_dir: str | Path = "out",
    show_progress: bool = True,
    pool: Pool | None = None,
    resume: bool = False,
    perspective: str | None = None,
) -> Report:
    """Run the four series; write keyed.json, keyed.csv and keyed.png into `out_dir`
    (`perspective`: the refined stages' goal images, `scene.keyed_goal.Perspective`; None:
    `DEFAULT_PERSPECTIVE`)."""
    from msgspec import to_builtins
    from msgspec.structs import asdict

    from ...scene.keyed_goal import DEFAULT_PERSPECTIVE, Perspective
    from ..paper.table4 import series_config

    mode = Perspective.of(perspective or DEFAULT_PERSPECTIVE).value
    base = base_config()
    out = Path(out_dir)
    cells: dict[str, list[Run]] = {}
    for k, ss in enumerate(np.random.SeedSequence(seed).spawn(SERIES)):
        cam_seed, *run_seeds = ss.spawn(1 + runs_per_series)
        cfg = series_config(base, k, np.random.default_rng(cam_seed))
        cells[f"keyed-series{k + 1}"] = [Run(cfg, k, r, s, mode) for r, s in enumerate(run_seeds)]
    key = {"runs_per_series": runs_per_series, "seed": seed, "base": to_builtins(base)}
    checkpoint = Checkpoint.of(out, "keyed", {**key, "perspective": mode})
    done = run_cells(
        _one_run,
        cells,
        pool or Pool(env=RENDERING),
        checkpoint,
        resume,
        "keyed runs",
        show_progress,
    )
    rows = [row for name in cells for row in done[name]]
    series = [
        {"series": k + 1, **_stats([r for r in rows if r["series"] == k + 1])}
        for k in range(SERIES)
    ]
    total = _stats(rows)
    n = len(rows)
    need = math.ceil(DONE["inserted"] * n / 64)  # 63 of 64, scaled for a shorter sweep
    criteria = {
        "inserted": {
            "value": total["inserted"],
            "goal": f">= {need:g} of {n}",
            "met": total["inserted"] >= need,
        },
        "residual_mm": {"value": total["d"], "goal": "<= 1.0", "met": bool(total["d"] <= 1.0)},
        "orientation_deg": {
            "value": total["orientation_deg"],
            "goal": "<= 0.5",
            "met": bool(total["orientation_deg"] <= 0.5),
        },
    }
    data = {
        "series": series,
        "mean": total,
        "done": criteria,
        "runs": [{k: v for k, v in r.items() if k != "seconds"} for r in rows],
        "settings": {
            "runs_per_series": runs_per_series,
            "seed": seed,
            "start_jitter_mm": START_JITTER_MM,
            "perspective": mode,
            "procedure": asdict(base.procedure),
        },
    }
    files = [write_json(out, "keyed", data)]
    files.append(
        write_csv(
            out, "keyed", [{k: v for k, v in r.items() if k != "end_offset_mm"} for r in rows]
        )
    )
    ok = [r for r in rows if r["status"] != "FAILED"]
    if ok:
        from ..plots import end_distribution_figure

        ends = np.array([r["end_offset_mm"] for r in ok], dtype=float)
        groups = np.array([r["series"] for r in ok])
        files.append(
            end_distribution_figure(
                ends,
                out / "keyed.png",
                "keyed peg: tool point's end relative to its goal, 1σ ellipse per series",
                groups,
            )
        )
    checkpoint.clear()
    header = [
        "series",
        "runs",
        "d [mm]",
        "tip [mm]",
        "orient. [deg]",
        "p95 [deg]",
        "lateral",
        "n_i",
        "inserted",
    ]
    table = [
        [
            s["series"],
            s["runs"],
            s["d"],
            s["tip_mm"],
            s["orientation_deg"],
            s["orientation_p95_deg"],
            s["lateral_mm"],
            s["n_i"],
            s["inserted"],
        ]
        for s in [*series, {"series": "mean", **total}]
    ]
    text = (
        "keyed peg on the simulated PUMA 560, 3 rendered cameras (d: tool point from its goal; "
        "tip: the peg's tip from 50 mm above the hole; before the insertion)\n"
        + compare_table(header, table)
        + "\ndone: "
        + ", ".join(
            f"{k} {v['value']:.3g} ({v['goal']}: {'met' if v['met'] else 'NOT met'})"
            for k, v in criteria.items()
        )
    )
    if total["failed"]:
        text += f"\nfailed runs: {total['failed']}: " + "; ".join(
            sorted({r["error"] for r in rows if r["status"] == "FAILED"})[:5]
        )
    return Report(text, tuple(files), data)


@register("keyed", "issue 11: the keyed peg in the MuJoCo scene, 4 placements x 16 runs", 16)
def keyed(options: Options) -> Report:
    return run_keyed_sweep(
        options.n_runs,
        options.seed,
        options.out,
        options.progress,
        pool=Pool(options.workers, options.ray, env=RENDERING),
        resume=options.resume,
        perspective=dict(options.scene).get("perspective"),
    )
