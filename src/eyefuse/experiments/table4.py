"""Table 4 and Figure 5 of the paper: four series of peg-in-hole runs on the simulated PUMA.

Each series re-places the three cameras (each pose jittered around the default views:
azimuth +-10 deg, elevation +-5 deg, distance +-100 mm, roll +-5 deg) and uses its own
sensor-noise level (1, 2, 3, 4 grey levels); each run starts from the paper's start
position plus a uniform offset of +-40 mm per axis and draws fresh image noise. The
procedure is `eyefuse demo`'s. Reported per series, as in the paper: the mean residual d
(mm) from the goal, the mean number of iterations n_i, and the number of insertions.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from eyefuse.errors import EyefuseError
from eyefuse.experiments.demo import DemoConfig, run_peg_in_hole
from eyefuse.experiments.output import compare_table, progress, write_csv, write_json
from eyefuse.experiments.registry import Options, Report, register
from eyefuse.scene.config import CameraConfig

__all__ = ["PAPER_TABLE4", "run_table4", "series_config"]

PAPER_TABLE4 = ((1, 2.5, 12), (2, 2.5, 11), (3, 2.5, 9), (4, 3.0, 9))
"""(series, d [mm], n_i) as printed in the paper's Table 4 (mean: 2.6 mm, 10)."""

SERIES_NOISE = (1.0, 2.0, 3.0, 4.0)
_BUDGET = ("stop_mm", "goal_image_mm", "tool_mark_mm")
START_JITTER_MM = 40.0


def _jitter(cam: CameraConfig, rng: np.random.Generator, noise: float) -> CameraConfig:
    return dataclasses.replace(
        cam,
        azimuth_deg=cam.azimuth_deg + rng.uniform(-10, 10),
        elevation_deg=cam.elevation_deg + rng.uniform(-5, 5),
        distance_mm=cam.distance_mm + rng.uniform(-100, 100),
        roll_deg=cam.roll_deg + rng.uniform(-5, 5),
        noise_sigma=noise,
    )


def series_config(base: DemoConfig, series: int, rng: np.random.Generator) -> DemoConfig:
    """The configuration of series `series` (0-based): re-placed cameras, its noise level."""
    noise = SERIES_NOISE[series % len(SERIES_NOISE)]
    cams = tuple(_jitter(c, rng, noise) for c in base.scene.cameras)
    return dataclasses.replace(base, scene=dataclasses.replace(base.scene, cameras=cams))


def _one_run(cfg: DemoConfig, series: int, run: int, rng: np.random.Generator) -> dict[str, Any]:
    start = np.asarray(cfg.scene.start_mm) + rng.uniform(-START_JITTER_MM, START_JITTER_MM, 3)
    cfg = dataclasses.replace(cfg, scene=dataclasses.replace(cfg.scene, start_mm=tuple(start)))
    row: dict[str, Any] = {"series": series + 1, "run": run + 1, "start_mm": start.round(2)}
    try:
        res = run_peg_in_hole(cfg, rng)
    except EyefuseError as error:  # reported as a failed run, never silently dropped
        return {**row, "status": "FAILED", "error": str(error), "inserted": False}
    return {
        **row,
        "status": res.status.name,
        "iterations": res.iterations,
        "d": res.residual_mm,
        "lateral_mm": res.lateral_mm,
        "end_offset_mm": res.end_offset_mm.round(3),
        "inserted": res.inserted,
        "depth_mm": round(res.depth_mm, 2),
        "stop_mm": res.budget.stop_mm.round(3),
        "goal_image_mm": res.budget.goal_image_mm.round(3),
        "tool_mark_mm": res.budget.tool_mark_mm.round(3),
        "seconds": round(res.seconds["setup"] + res.seconds["servo"] + res.seconds["insertion"], 2),
        "error": "",
    }


def _summary(rows: list[dict[str, Any]], series: int) -> dict[str, Any]:
    mine = [r for r in rows if r["series"] == series]
    ok = [r for r in mine if r["status"] != "FAILED"]
    d = np.array([r["d"] for r in ok])
    return {
        "series": series,
        "runs": len(mine),
        "d": float(d.mean()) if len(d) else float("nan"),
        "d_std": float(d.std()) if len(d) else float("nan"),
        "lateral_mm": float(np.mean([r["lateral_mm"] for r in ok])) if ok else float("nan"),
        "n_i": float(np.mean([r["iterations"] for r in ok])) if ok else float("nan"),
        "inserted": int(sum(bool(r["inserted"]) for r in mine)),
        "failed": len(mine) - len(ok),
        "noise_sigma": SERIES_NOISE[(series - 1) % len(SERIES_NOISE)],
    }


def run_table4(
    runs_per_series: int = 16,
    seed: int = 1,
    out_dir: str | Path = "out",
    show_progress: bool = True,
    base: DemoConfig | None = None,
) -> Report:
    """Run the four series; write table4.json, table4.csv and figure5.png into `out_dir`.

    Args:
        runs_per_series: runs in each of the four series (16 in the paper).
        seed: one seed for everything (camera placements, starts, image noise).
        out_dir: output directory.
        show_progress: show a tqdm progress bar.
        base: the configuration to vary (default: the demo's).

    Returns:
        The report: the table beside the paper's, the files, the data.
    """
    from eyefuse.experiments.plots import end_distribution_figure

    base = base or DemoConfig()
    out = Path(out_dir)
    series_seeds = np.random.SeedSequence(seed).spawn(len(PAPER_TABLE4))
    jobs = []
    for k, ss in enumerate(series_seeds):
        cam_seed, *run_seeds = ss.spawn(1 + runs_per_series)
        cfg = series_config(base, k, np.random.default_rng(cam_seed))
        jobs += [(cfg, k, r, np.random.default_rng(s)) for r, s in enumerate(run_seeds)]
    rows = [
        _one_run(*job)
        for job in progress(jobs, len(jobs), "table4 peg-in-hole runs", show_progress)
    ]
    series = [_summary(rows, k + 1) for k in range(len(PAPER_TABLE4))]
    ok = [r for r in rows if r["status"] != "FAILED"]
    total = {
        "runs": len(rows),
        "d": float(np.mean([r["d"] for r in ok])) if ok else float("nan"),
        "n_i": float(np.mean([r["iterations"] for r in ok])) if ok else float("nan"),
        "inserted": int(sum(bool(r["inserted"]) for r in rows)),
    }
    data = {
        "series": series,
        "mean": total,
        "runs": rows,
        "paper": [{"series": s, "d": d, "n_i": n} for s, d, n in PAPER_TABLE4],
        "paper_mean": {"d": 2.6, "n_i": 10, "inserted": "all 64"},
        "settings": {
            "runs_per_series": runs_per_series,
            "seed": seed,
            "series_noise_sigma": SERIES_NOISE,
            "start_jitter_mm": START_JITTER_MM,
            "procedure": dataclasses.asdict(base.procedure),
        },
    }
    budget = {
        part: float(np.sqrt(np.mean([np.sum(np.square(r[part])) for r in ok]))) if ok else None
        for part in _BUDGET
    }
    data["error_budget_rms_mm"] = budget
    csv_rows = [{k: v for k, v in r.items() if k not in ("end_offset_mm", *_BUDGET)} for r in rows]
    files = [write_json(out, "table4", data), write_csv(out, "table4", csv_rows)]
    if ok:
        ends = np.array([r["end_offset_mm"] for r in ok], dtype=float)
        groups = np.array([r["series"] for r in ok])
        files.append(
            end_distribution_figure(
                ends,
                out / "figure5.png",
                "Figure 5: end points relative to the goal, 1σ ellipse per series",
                groups,
            )
        )
    table = [
        [s["series"], s["runs"], s["d"], p[1], s["n_i"], p[2], s["inserted"], s["failed"]]
        for s, p in zip(series, PAPER_TABLE4, strict=True)
    ]
    table.append(
        [
            "mean",
            total["runs"],
            total["d"],
            2.6,
            total["n_i"],
            10,
            total["inserted"],
            len(rows) - len(ok),
        ]
    )
    header = ["series", "runs", "d [mm]", "paper", "n_i", "paper", "inserted", "failed"]
    text = (
        "Table 4: peg-in-hole on the simulated PUMA 560, 3 rendered cameras "
        "(d = residual from the goal 50 mm above the hole; paper: hole found in all runs)\n"
        + compare_table(header, table)
    )
    if ok:
        text += (
            "\nwhere the residual comes from (rms over the runs, mm): "
            + ", ".join(
                f"{p.removesuffix('_mm').replace('_', ' ')} {budget[p]:.2f}" for p in _BUDGET
            )
            + " (docs/scene.md)"
        )
    return Report(text, tuple(files), data)


@register(
    "table4",
    "Table 4 / Fig. 5: peg-in-hole on the simulated PUMA (MuJoCo)",
    16,
    ("paper", "section4", "scene"),
)
def table4(options: Options) -> Report:
    return run_table4(options.runs or 16, options.seed, options.out, options.progress)
