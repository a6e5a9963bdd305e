"""`eyefuse reproduce orientation`: the orientation stage in simulation (issue 11).

Three parts, every run of a cell with the same poses, cameras and noise for every method
(`orientation_runs`):

- `grid`: cameras J ∈ {2, 3} (the paper's placement at 2.2 m) × pixel noise σ ∈ {1, √5,
  4.5} px × rotational test move θ ∈ {5, 10, 20}°, each with the point servo's
  estimators in the orientation stage (`paper-ls`, `paper-kf`, `km-rls`, `km-rls-s1`),
  50 correction turns, the camera monitor on (`servo.pose.ORIENTATION_HEALTH`); the
  calibrated and the affine Cramér–Rao bounds on the orientation error along the
  nominal approach (`orientation_runs.nominal_bounds`).
- `faults`: J = 3, σ = √5 px, θ = 20°, each failure mode of `sim.faults.FAULTS` in one
  camera (each camera in a third of the blocks' runs, by block), `paper-kf` and `km-rls`.
- `design`: the same start poses with the tool point 30 mm off as well, J ∈ {2, 3},
  σ = √5 px: the two-stage design (position stage, 50 moves, then orientation stage,
  50 turns; both THE servo loop) against one fusion equation with six unknowns
  (`core.orientation.stacked`, 100 moves), each with eq. (9) least squares, and the
  two-stage design with the other estimators.

Done check (issue 11): at σ = √5 px ("a variance of 5") and θ = 20°, the best method's
mean error after 50 turns within 1.2× the bound for J = 2 and 3, reported against both
bounds (`within_1_2`: the calibrated one; `within_1_2_affine`: the affine one, the
orientation's equivalent of the bound the position's criterion uses); zero divergences
in `faults` (each mode).
"""

from __future__ import annotations

import itertools
import math
import time
from typing import Any

import numpy as np

from ...core.orientation import OrientationView
from ...core.orientation.stacked import stacked_servo
from ...core.termination import Termination
from ...methods import make_estimator
from ...servo import ServoConfig, servo
from ...servo.pose import orientation_config
from ...sim import FAULTS, paper_cameras
from ...sim.pose import PoseSimWorld, sample_pose_scenario
from .. import register
from ..chunks import COUPLED_CHUNK, plan
from ..common import Options, Report, compare_table, progress, write_csv, write_json
from ..plots import orientation_figure
from ..streams import RunStreams
from .orientation_runs import CHECKPOINTS, METHODS, MOVES, SETTINGS, AngleTally, marks, run_block

__all__ = ["CAMERAS", "NOISES", "TEST_MOVES_DEG", "done_check"]

CAMERAS = (2, 3)
NOISES = (1.0, math.sqrt(5.0), 4.5)
TEST_MOVES_DEG = (5.0, 10.0, 20.0)
PAPER_NOISE = math.sqrt(5.0)
FAULT_METHODS = ("paper-kf", "km-rls", "km-rls-turn")
DESIGN_OFFSET_MM = 30.0


def _grid_cells() -> list[tuple[int, float, float]]:
    return [(J, s, t) for J in CAMERAS for s in NOISES for t in TEST_MOVES_DEG]


def _design(runs: int, seed: int, n_cameras: int) -> list[dict[str, Any]]:
    """Two stages vs six unknowns on the same runs (module docstring)."""
    cameras = paper_cameras(n_cameras, distance_mm=SETTINGS["camera_distance_mm"])
    totals: dict[str, list[np.ndarray]] = {}
    cond: list[np.ndarray] = []
    for block in plan(runs, COUPLED_CHUNK):
        streams = RunStreams(seed, block, (9, n_cameras))

        def world(streams: RunStreams = streams, block: range = block) -> PoseSimWorld:
            rng = streams.generator()
            scenario = sample_pose_scenario(
                len(block), rng, DESIGN_OFFSET_MM, SETTINGS["rotation_error_deg"]
            )
            return PoseSimWorld(cameras, scenario, marks(), PAPER_NOISE, rng)

        w = world()
        trace = stacked_servo(
            w, 2 * MOVES, SETTINGS["gain"], frames_per_pose=SETTINGS["frames_per_pose"]
        )
        cond.append(trace.conditioning)
        totals.setdefault("six unknowns, paper-ls", []).append(
            np.stack([w.orientation_error_deg(), w.residual_mm()])
        )
        for name in ("paper-ls", "paper-kf", "km-rls"):
            w = world()
            position = ServoConfig(
                termination=Termination((), MOVES),
                gain=SETTINGS["gain"],
                health=None,
                frames_per_pose=SETTINGS["frames_per_pose"],
            )
            servo(w, make_estimator(name), position)
            factory, _ = METHODS[name]
            turn = orientation_config(20.0, SETTINGS["gain"], health=None)
            servo(OrientationView(w), factory(), turn)
            totals.setdefault(f"two stages, {name}", []).append(
                np.stack([w.orientation_error_deg(), w.residual_mm()])
            )
    rows = []
    for label, parts in totals.items():
        a = np.concatenate(parts, axis=1)
        rows.append(
            {
                "cameras": n_cameras,
                "design": label,
                "runs": a.shape[1],
                "angle_mean_deg": float(a[0].mean()),
                "angle_p95_deg": float(np.percentile(a[0], 95)),
                "position_mean_mm": float(a[1].mean()),
                "position_p95_mm": float(np.percentile(a[1], 95)),
                "stacked_h_conditioning_median": float(np.median(np.concatenate(cond)))
                if label.startswith("six")
                else None,
            }
        )
    return rows


def done_check(grid: list[dict[str, Any]], faults: list[dict[str, Any]]) -> dict[str, Any]:
    """Issue 11's simulation criteria."""
    out: dict[str, Any] = {}
    for J in CAMERAS:
        cell = [
            r
            for r in grid
            if r["cameras"] == J and r["noise_px"] == PAPER_NOISE and r["test_move_deg"] == 20.0
        ]
        if not cell:
            continue
        best = min(cell, key=lambda r: r["angle_mean_deg"]["50"])
        out[f"J{J}"] = {
            "best": best["method"],
            "angle_mean_50_deg": best["angle_mean_deg"]["50"],
            "bound_50_deg": best["bound_deg"]["50"],
            "over_bound": best["over_bound_50"],
            "within_1_2": best["over_bound_50"] is not None and best["over_bound_50"] <= 1.2,
            "affine_bound_50_deg": best["affine_bound_deg"]["50"],
            "over_affine_bound": best["over_affine_50"],
            "within_1_2_affine": best["over_affine_50"] is not None
            and best["over_affine_50"] <= 1.2,
        }
    if faults:
        out["fault_divergences"] = {
            f"{r['mode']}/{r['method']}": r["diverged"] for r in faults if r["mode"] != "none"
        }
        out["zero_divergences"] = all(v == 0 for v in out["fault_divergences"].values())
    return out


@register("orientation", "Beyond the paper: orientation control with track points (issue 11)", 1000)
def orientation(options: Options) -> Report:
    runs, seed = options.n_runs, options.seed
    t0 = time.perf_counter()
    cells = _grid_cells()
    modes = [("none", None), *FAULTS.items()]
    blocks = plan(runs, COUPLED_CHUNK)
    tasks = [("grid", i, b) for i in range(len(cells)) for b in blocks]
    # each camera fails in a third of a fault cell's runs: three blocks at least
    fault_blocks = plan(runs, min(COUPLED_CHUNK, -(-runs // min(3, runs))))
    tasks += [("faults", i, b) for i in range(len(modes)) for b in fault_blocks]
    grid: list[dict[str, Any]] = []
    fault_rows: list[dict[str, Any]] = []
    curves: dict[int, dict[str, Any]] = {}
    bar = progress(tasks, len(tasks), "orientation", options.progress)
    for (part, i), group in itertools.groupby(bar, key=lambda t: (t[0], t[1])):
        if part == "grid":
            J, sigma, theta = cells[i]
            tally = AngleTally(runs, tuple(METHODS))
            for *_, block in group:
                tally.add(run_block(J, sigma, theta, block, seed, (1, i)))
            meta = {"cameras": J, "noise_px": sigma, "test_move_deg": theta}
            grid += tally.rows(meta)
            if sigma == PAPER_NOISE and theta == 20.0:
                curves[J] = {
                    "methods": {m: tally.curve[m] / tally.runs for m in METHODS},
                    "bound": {n: tally.bound["calibrated"][n].mean for n in CHECKPOINTS},
                    "affine": {n: tally.bound["affine"][n].mean for n in CHECKPOINTS},
                }
        else:
            mode, fault = modes[i]
            tally = AngleTally(runs, FAULT_METHODS)
            for k, (*_, block) in enumerate(group):
                failing = None if fault is None else {k % 3: fault}
                tally.add(
                    run_block(
                        3, PAPER_NOISE, 20.0, block, seed, (2, i), FAULT_METHODS, failing, False
                    )
                )
            fault_rows += tally.rows({"mode": mode, "cameras": 3, "noise_px": PAPER_NOISE})
    design = [row for J in CAMERAS for row in _design(runs, seed, J)]
    elapsed = time.perf_counter() - t0
    done = done_check(grid, fault_rows)
    data = {
        "grid": grid,
        "faults": fault_rows,
        "design": design,
        "done": done,
        "settings": {**SETTINGS, "runs": runs, "seed": seed, "seconds": round(elapsed, 1)},
    }
    files = [
        write_json(options.out, "orientation", data),
        write_csv(options.out, "orientation", [_flat(r) for r in grid]),
        write_csv(options.out, "orientation_faults", [_flat(r) for r in fault_rows]),
        write_csv(options.out, "orientation_design", design),
    ]
    if curves:
        files.append(orientation_figure(curves, fault_rows, options.out / "orientation.png"))
    return Report(_text(grid, fault_rows, design, done, elapsed), tuple(files), data)


def _flat(row: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in row.items() if not isinstance(v, dict)}
    for key in ("angle_mean_deg", "angle_p95_deg", "bound_deg", "affine_bound_deg"):
        for n in CHECKPOINTS:
            if key in row:
                out[f"{key}_{n}"] = row[key][str(n)]
    return out


def _text(
    grid: list[dict[str, Any]],
    faults: list[dict[str, Any]],
    design: list[dict[str, Any]],
    done: dict[str, Any],
    elapsed: float,
) -> str:
    header = [
        "J",
        "σ",
        "θ",
        "method",
        "e10",
        "e20",
        "e50",
        "p95@50",
        "bound50",
        "ratio",
        "aff50",
        "ratio aff",
        "div",
        "undet",
    ]
    table = [
        [
            r["cameras"], r["noise_px"], r["test_move_deg"], r["method"],
            r["angle_mean_deg"]["10"], r["angle_mean_deg"]["20"], r["angle_mean_deg"]["50"],
            r["angle_p95_deg"]["50"], r["bound_deg"]["50"], r["over_bound_50"],
            r["affine_bound_deg"]["50"], r["over_affine_50"], r["diverged"], r["undetermined"],
        ]
        for r in grid
    ]  # fmt: skip
    lines = ["orientation error [deg] after n correction turns", compare_table(header, table, 3)]
    fheader = ["mode", "method", "e50", "p95@50", "div", "undet"]
    ftable = [
        [r["mode"], r["method"], r["angle_mean_deg"]["50"], r["angle_p95_deg"]["50"],
         r["diverged"], r["undetermined"]]
        for r in faults
    ]  # fmt: skip
    lines += [
        "one of three cameras failing (J = 3, σ = √5 px, θ = 20°)",
        compare_table(fheader, ftable, 3),
    ]
    dheader = ["J", "design", "angle mean", "angle p95", "pos mean", "pos p95"]
    dtable = [
        [r["cameras"], r["design"], r["angle_mean_deg"], r["angle_p95_deg"],
         r["position_mean_mm"], r["position_p95_mm"]]
        for r in design
    ]  # fmt: skip
    lines += [
        "two stages vs six unknowns (σ = √5 px, tool point 30 mm off)",
        compare_table(dheader, dtable, 3),
    ]
    lines.append(f"done: {done}")
    lines.append(f"({elapsed:.0f} s)")
    return "\n".join(lines)
