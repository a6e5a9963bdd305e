"""Table 4 and Figure 5 of the paper: four series of peg-in-hole runs on the simulated PUMA.

Each series re-places the three cameras (each pose jittered around the default views:
azimuth +-10 deg, elevation +-5 deg, distance +-100 mm, roll +-5 deg) and uses its own
sensor-noise level (1, 2, 3, 4 grey levels); each run starts from the paper's start
position plus a uniform offset of +-40 mm per axis and draws fresh image noise. The
procedure is `eyefuse demo`'s. Reported per series, as in the paper: the mean residual d
(mm) from the goal, the mean number of iterations n_i, and the number of insertions.

Every run is made twice, with common random numbers: with the paper's procedure (the
default, reported as in the paper) and with eyefuse's estimator in it (the scene's
"km-rls" procedure: km-rls and the covariance stopping rule, issue 5), reported beside it
(docs/scene.md). The scene is imported when the experiment runs (extra ``scene``).
"""

from __future__ import annotations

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
    from ...scene.config import CameraConfig, DemoConfig
    from ...scene.procedure import ProcedureConfig

__all__ = ["PAPER_TABLE4", "run_table4", "series_config"]

PAPER_TABLE4 = ((1, 2.5, 12), (2, 2.5, 11), (3, 2.5, 9), (4, 3.0, 9))
"""(series, d [mm], n_i) as printed in the paper's Table 4 (mean: 2.6 mm, 10)."""

SERIES_NOISE = (1.0, 2.0, 3.0, 4.0)
_BUDGET = ("stop_mm", "goal_image_mm", "tool_mark_mm", "target_mark_mm", "goal_offset_mm")
START_JITTER_MM = 40.0


def _jitter(cam: CameraConfig, rng: np.random.Generator, noise: float) -> CameraConfig:
    from msgspec.structs import replace

    return replace(
        cam,
        azimuth_deg=cam.azimuth_deg + rng.uniform(-10, 10),
        elevation_deg=cam.elevation_deg + rng.uniform(-5, 5),
        distance_mm=cam.distance_mm + rng.uniform(-100, 100),
        roll_deg=cam.roll_deg + rng.uniform(-5, 5),
        noise_sigma=noise,
    )


def series_config(base: DemoConfig, series: int, rng: np.random.Generator) -> DemoConfig:
    """The configuration of series `series` (0-based): re-placed cameras, its noise level."""
    from msgspec.structs import replace

    noise = SERIES_NOISE[series % len(SERIES_NOISE)]
    cams = tuple(_jitter(c, rng, noise) for c in base.scene.cameras)
    return replace(base, scene=replace(base.scene, cameras=cams))


@dataclass(frozen=True)
class Run:
    """One peg-in-hole run of the sweep, a task for `experiments.pool`.

    Attributes:
        config: the series' configuration with the procedure to run.
        series: the series, 0-based.
        run: the run within its series, 0-based.
        seed: the run's own random stream (its start offset, then its image noise).
    """

    config: DemoConfig
    series: int
    run: int
    seed: np.random.SeedSequence


def _one_run(task: Run) -> dict[str, Any]:
    """One run's row of table4.json (plus its wall time, `seconds`, for the CSV)."""
    from msgspec.structs import replace

    from ...scene.procedure import run_peg_in_hole

    cfg, series, run, rng = task.config, task.series, task.run, np.random.default_rng(task.seed)
    start = np.asarray(cfg.scene.start_mm) + rng.uniform(-START_JITTER_MM, START_JITTER_MM, 3)
    cfg = replace(cfg, scene=replace(cfg.scene, start_mm=tuple(start)))
    row: dict[str, Any] = {"series": series + 1, "run": run + 1, "start_mm": start.round(2)}
    try:
        res = run_peg_in_hole(cfg, rng)
    except EyefuseError as error:  # reported as a failed run, never silently dropped
        return {**row, "status": "FAILED", "error": str(error), "inserted": False}
    return {
        **row,
        **_marking_row(res),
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
        "target_mark_mm": res.budget.target_mark_mm.round(3),
        "goal_offset_mm": res.budget.goal_offset_mm.round(3),
        "seconds": round(res.seconds["setup"] + res.seconds["servo"] + res.seconds["insertion"], 2),
        "error": "",
    }


def _marking_row(res: Any) -> dict[str, Any]:
    """A run's marking measured against the full marking and the truth (survey only):
    per camera, the transferred target's distance from the colour detector's and from
    the true image, the tool's (found by its motion or colour) from its true image."""
    report = res.marking
    if report is None:
        return {}
    J = len(report.marked)
    row: dict[str, Any] = {
        "marked": [bool(m) for m in report.marked],
        "marking_problems": [p or "" for p in report.problems],
        "tool_found": [r is None for r in report.tool_reason],
        "tool_true_px": np.round(
            np.linalg.norm(report.tool_px[-1] - report.tool_true_px[-1], axis=1), 3
        ),
    }
    if report.transfers:
        px = np.stack([t.px for t in report.transfers])
        row |= {
            "target_view": report.target_view,
            "target_found": [bool(t.found) for t in report.transfers],
            "target_full_px": np.round(np.linalg.norm(px - report.target_full_px, axis=1), 3),
            "target_true_px": np.round(np.linalg.norm(px - report.target_true_px, axis=1), 3),
            "full_true_px": np.round(
                np.linalg.norm(report.target_full_px - report.target_true_px, axis=1), 3
            ),
            "calibration_rms_px": np.round(report.calibration_rms_px, 3),
        }
    assert len(row["marked"]) == J
    return row


def _floats(values: Any) -> np.ndarray:
    """A row's per-camera numbers as floats (a checkpoint read back holds None for NaN)."""
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _marking_summary(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Over the runs: the target found in every other camera (and within 1 px of the full
    marking), the tool found in every camera; failed runs count as misses."""
    if not any("marked" in r for r in rows):
        return None
    out: dict[str, Any] = {"runs": len(rows), "failed": sum(r["status"] == "FAILED" for r in rows)}
    surveyed = [r for r in rows if "marked" in r]
    out["all_cameras_marked"] = sum(all(r["marked"]) for r in surveyed)
    out["tool_found_everywhere"] = sum(all(r["tool_found"]) for r in surveyed)
    tool = np.concatenate([_floats(r["tool_true_px"]) for r in surveyed])
    out["tool_true_px_mean"] = float(np.nanmean(tool)) if np.isfinite(tool).any() else None
    out["tool_true_px_max"] = float(np.nanmax(tool)) if np.isfinite(tool).any() else None
    views = [r for r in surveyed if "target_found" in r]
    if views:
        others = [
            (r, [j for j in range(len(r["target_found"])) if j != r["target_view"]]) for r in views
        ]
        out["target_found_everywhere"] = sum(
            all(r["target_found"][j] for j in js) for r, js in others
        )
        within = [
            all(r["target_found"][j] and _floats(r["target_full_px"])[j] <= 1.0 for j in js)
            for r, js in others
        ]
        out["target_within_1px_of_full"] = int(sum(within))
        full = np.concatenate([_floats(r["target_full_px"])[js] for r, js in others])
        true = np.concatenate([_floats(r["target_true_px"])[js] for r, js in others])
        base = np.concatenate([_floats(r["full_true_px"])[js] for r, js in others])
        for name, values in (("from_full", full), ("from_true", true), ("full_from_true", base)):
            ok = values[np.isfinite(values)]
            out[f"target_{name}_px_mean"] = float(ok.mean()) if len(ok) else None
            out[f"target_{name}_px_max"] = float(ok.max()) if len(ok) else None
        out["refusals"] = sorted({p for r in surveyed for p in r["marking_problems"] if p})[:20]
    out["failures"] = sorted({r["error"] for r in rows if r["status"] == "FAILED"})[:20]
    return out


def _marking_text(name: str, m: dict[str, Any]) -> str:
    """One line per finding of the marking summary."""

    def px(key: str) -> str:
        mean, top = m.get(f"{key}_mean"), m.get(f"{key}_max")
        return "n/a" if mean is None else f"{mean:.2f} mean, {top:.2f} max px"

    runs = m["runs"]
    lines = [
        f"{name} marking: all cameras marked in {m['all_cameras_marked']}/{runs} runs, "
        f"tool found in every camera in {m['tool_found_everywhere']}/{runs} "
        f"(from its true image: {px('tool_true_px')}); failed runs {m['failed']}"
    ]
    if "target_found_everywhere" in m:
        lines.append(
            f"  one-view target: found in every other camera in "
            f"{m['target_found_everywhere']}/{runs}, within 1 px of the full marking in "
            f"{m['target_within_1px_of_full']}/{runs}; from the full marking "
            f"{px('target_from_full_px')}, from the true image {px('target_from_true_px')} "
            f"(the full marking from the true image: {px('target_full_from_true_px')})"
        )
    return "\n".join(lines)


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


def _block(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-series summaries, the mean and the error budget of one configuration's runs."""
    ok = [r for r in rows if r["status"] != "FAILED"]
    total = {
        "runs": len(rows),
        "d": float(np.mean([r["d"] for r in ok])) if ok else float("nan"),
        "n_i": float(np.mean([r["iterations"] for r in ok])) if ok else float("nan"),
        "inserted": int(sum(bool(r["inserted"]) for r in rows)),
        "failed": len(rows) - len(ok),
    }
    budget = {
        part: float(np.sqrt(np.mean([np.sum(np.square(r[part])) for r in ok]))) if ok else None
        for part in _BUDGET
    }
    block = {
        "series": [_summary(rows, k + 1) for k in range(len(PAPER_TABLE4))],
        "mean": total,
        "runs": [{k: v for k, v in r.items() if k != "seconds"} for r in rows],
        "error_budget_rms_mm": budget,
    }
    marking = _marking_summary(rows)
    if marking is not None:
        block["marking"] = marking
    return block


def _figure(rows: list[dict[str, Any]], path: Path, title: str) -> Path | None:
    from ..plots import end_distribution_figure

    ok = [r for r in rows if r["status"] != "FAILED"]
    if not ok:
        return None
    ends = np.array([r["end_offset_mm"] for r in ok], dtype=float)
    groups = np.array([r["series"] for r in ok])
    return end_distribution_figure(ends, path, title, groups)


def _budget_text(name: str, budget: dict[str, float | None]) -> str:
    if budget["stop_mm"] is None:
        return f"{name}: no successful run"
    b = {k: float(v or 0.0) for k, v in budget.items()}
    return (
        f"{name}: stop {b['stop_mm']:.2f}, goal image {b['goal_image_mm']:.2f} "
        f"(target mark {b['target_mark_mm']:.2f}, goal offset {b['goal_offset_mm']:.2f}), "
        f"tool mark {b['tool_mark_mm']:.2f}"
    )


def run_table4(
    runs_per_series: int = 16,
    seed: int = 1,
    out_dir: str | Path = "out",
    show_progress: bool = True,
    base: DemoConfig | None = None,
    eyefuse: ProcedureConfig | str | bool | None = True,
    pool: Pool | None = None,
    resume: bool = False,
) -> Report:
    """Run the four series; write table4.json, table4.csv and figure5.png into `out_dir`.

    The paper's procedure (`base.procedure`) always runs; its results are the top-level
    `series`, `mean`, `runs` of table4.json, figure5.png. With `eyefuse`, the same runs
    (same camera placements, starts and noise seeds) are repeated with eyefuse's estimator
    (the scene's "km-rls" procedure: km-rls and the covariance stop), reported beside them
    in the `"eyefuse"` block (same schema), table4_eyefuse.csv and figure5_eyefuse.png.

    Every run has its own random stream, so the files are the same whichever `pool` runs
    them (table4.json bit for bit; the CSVs add each run's wall time, `seconds`). Each
    finished series of each procedure is saved to a checkpoint under `out_dir` as it
    completes (`experiments.checkpoint`), deleted once the files are written.

    Args:
        runs_per_series: runs in each of the four series (16 in the paper).
        seed: one seed for everything (camera placements, starts, image noise).
        out_dir: output directory.
        show_progress: show a tqdm progress bar (advancing as runs finish).
        base: the configuration to vary (default: the demo's).
        eyefuse: the eyefuse procedure to run beside the paper's (True: "km-rls" in
            `base.procedure`, `with_method`; a name of `PROCEDURES`: that one; False or
            None: the paper's procedure only). `base.marking` applies to both.
        pool: where the runs are made (default: one worker process per core).
        resume: take the series an interrupted run of the same settings has saved.

    Returns:
        The report: the table beside the paper's, the files, the data.
    """
    from msgspec import to_builtins
    from msgspec.structs import asdict, replace

    from ...scene.config import DemoConfig
    from ...scene.procedure import ProcedureConfig, with_method

    base = base or DemoConfig()
    if eyefuse is True:
        eyefuse = with_method(base.procedure, "km-rls")
    if isinstance(eyefuse, str):
        eyefuse = with_method(base.procedure, eyefuse)
    out = Path(out_dir)
    configs = [("paper", base.procedure)]
    if isinstance(eyefuse, ProcedureConfig):
        configs.append(("eyefuse", eyefuse))
    series = []
    for k, ss in enumerate(np.random.SeedSequence(seed).spawn(len(PAPER_TABLE4))):
        cam_seed, *run_seeds = ss.spawn(1 + runs_per_series)
        series.append((series_config(base, k, np.random.default_rng(cam_seed)), run_seeds))
    cells = {
        f"{name}-series{k + 1}": [
            Run(replace(cfg, procedure=proc), k, r, s) for r, s in enumerate(run_seeds)
        ]
        for name, proc in configs
        for k, (cfg, run_seeds) in enumerate(series)
    }
    checkpoint = Checkpoint.of(
        out,
        "table4",
        {
            "runs_per_series": runs_per_series,
            "seed": seed,
            "base": to_builtins(base),
            "eyefuse": to_builtins(eyefuse) if isinstance(eyefuse, ProcedureConfig) else None,
        },
    )
    label = "table4 peg-in-hole runs" + (" (paper, eyefuse)" if len(configs) > 1 else "")
    done = run_cells(
        _one_run,
        cells,
        pool or Pool(env=RENDERING),
        checkpoint,
        resume,
        label,
        show_progress,
    )
    rows: dict[str, list[dict[str, Any]]] = {
        name: [row for k in range(len(series)) for row in done[f"{name}-series{k + 1}"]]
        for name, _ in configs
    }
    paper = _block(rows["paper"])
    data: dict[str, Any] = {
        **paper,
        "paper": [{"series": s, "d": d, "n_i": n} for s, d, n in PAPER_TABLE4],
        "paper_mean": {"d": 2.6, "n_i": 10, "inserted": "all 64"},
        "settings": {
            "runs_per_series": runs_per_series,
            "seed": seed,
            "series_noise_sigma": SERIES_NOISE,
            "start_jitter_mm": START_JITTER_MM,
            "procedure": asdict(base.procedure),
        },
    }
    if base.marking.surveys:  # the default marking keeps the file as it was
        data["settings"]["marking"] = asdict(base.marking)
    files = [write_csv(out, "table4", _csv_rows(rows["paper"]))]
    figure = _figure(
        rows["paper"],
        out / "figure5.png",
        "Figure 5: end points relative to the goal, 1σ ellipse per series "
        + (
            "(paper's procedure)"
            if base.procedure.estimator == "kalman"
            else f"({base.procedure.estimator})"
        ),
    )
    first = base.procedure.estimator
    blocks = [("paper procedure (KF)" if first == "kalman" else f"procedure ({first})", paper)]
    if "eyefuse" in rows:
        assert isinstance(eyefuse, ProcedureConfig)
        ours = _block(rows["eyefuse"])
        data["eyefuse"] = {
            "method": f"{eyefuse.estimator} + {eyefuse.servo_config().termination.label}",
            **ours,
            "procedure": _procedure_record(eyefuse),
        }
        blocks.append((f"eyefuse ({eyefuse.estimator})", ours))
        files.append(write_csv(out, "table4_eyefuse", _csv_rows(rows["eyefuse"])))
        ours_figure = _figure(
            rows["eyefuse"],
            out / "figure5_eyefuse.png",
            f"Figure 5, eyefuse's estimator ({eyefuse.estimator}, "
            f"{eyefuse.servo_config().termination.label}): end points, 1σ ellipses",
        )
        files += [f for f in (ours_figure,) if f is not None]
    files.insert(0, write_json(out, "table4", data))
    if figure is not None:
        files.insert(2, figure)
    checkpoint.clear()
    return Report(_table_text(blocks), tuple(files), data)


def _procedure_record(proc: ProcedureConfig) -> dict[str, Any]:
    """`proc` as table4.json's "eyefuse" block has stored it since issue 5: the fields
    but the stopping rule's text, the covariance stop's parameters by name, its label."""
    from msgspec.structs import asdict

    from ...core.stopping import CovarianceStop

    rule = proc.servo_config().termination
    record = {k: v for k, v in asdict(proc).items() if k != "termination"}
    for stop in rule.criteria:
        if isinstance(stop, CovarianceStop):
            record |= {"covariance_mm": stop.mm, "covariance_min_gain_mm": stop.min_gain_mm}
    return {**record, "stopping": rule.label}


def _csv_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k not in ("end_offset_mm", *_BUDGET)} for r in rows]


def _table_text(blocks: list[tuple[str, dict[str, Any]]]) -> str:
    """The table: per series d, n_i and insertions of every configuration beside the paper's."""
    header = ["series", "runs"]
    for name, _ in blocks:
        short = (
            "paper-proc"
            if name.startswith("paper")
            else ("eyefuse" if name.startswith("eyefuse") else name.split("(")[-1].rstrip(")"))
        )
        header += [f"d {short}", f"n_i {short}", f"ins {short}"]
    header += ["d paper", "n_i paper"]
    table = []
    for k, (s, d, n) in enumerate(PAPER_TABLE4):
        row: list[Any] = [s, blocks[0][1]["series"][k]["runs"]]
        for _, block in blocks:
            mine = block["series"][k]
            row += [mine["d"], mine["n_i"], mine["inserted"]]
        table.append([*row, d, n])
    row = ["mean", blocks[0][1]["mean"]["runs"]]
    for _, block in blocks:
        row += [block["mean"]["d"], block["mean"]["n_i"], block["mean"]["inserted"]]
    table.append([*row, 2.6, 10])
    failed = {name: block["mean"]["failed"] for name, block in blocks}
    text = (
        "Table 4: peg-in-hole on the simulated PUMA 560, 3 rendered cameras "
        "(d [mm] = residual from the goal 50 mm above the hole; paper: hole found in all "
        "runs)\n" + " | ".join(name for name, _ in blocks) + "\n" + compare_table(header, table)
    )
    if any(failed.values()):
        text += "\nfailed runs: " + ", ".join(f"{k} {v}" for k, v in failed.items())
    for name, block in blocks:
        if "marking" in block:
            text += "\n" + _marking_text(name, block["marking"])
    text += "\nwhere the residual comes from (rms over the runs, mm; docs/scene.md):\n" + "\n".join(
        "  " + _budget_text(name, block["error_budget_rms_mm"]) for name, block in blocks
    )
    return text


@register(
    "table4",
    "Table 4 / Fig. 5: peg-in-hole on the simulated PUMA (MuJoCo)",
    16,
)
def table4(options: Options) -> Report:
    from msgspec.structs import replace

    from ...scene.config import DemoConfig
    from ...scene.procedure import with_method

    variant = dict(options.scene)
    chosen: dict[str, Any] = {}
    if variant:  # --target, --tool, --centres, --method (docs/scene.md)
        base = DemoConfig()
        marking = {k: variant[k] for k in ("target", "tool", "centres") if k in variant}
        if marking:
            base = replace(base, marking=replace(base.marking, **marking))
        chosen = {"base": base, "eyefuse": variant.get("method", True)}
        if variant.get("paper") == "no":  # the chosen procedure alone, as the only block
            method = variant.get("method", "km-rls")
            chosen = {
                "base": replace(base, procedure=with_method(base.procedure, method)),
                "eyefuse": False,
            }
    return run_table4(
        options.n_runs,
        options.seed,
        options.out,
        options.progress,
        pool=Pool(options.workers, options.ray, env=RENDERING),
        resume=options.resume,
        **chosen,
    )
