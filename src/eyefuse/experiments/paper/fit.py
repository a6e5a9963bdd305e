"""Fit the paper's open choices (Section 3) against its Tables 1 and 2.

For every reading on a grid (gain s, pixel noise σ, scenario geometry) the script runs
three Monte Carlo batches through the real servo loop (LS with 2 cameras, KF with 2 and 3
cameras) with no convergence criterion and I_max + 1 iterations, then applies every
termination criterion of the tables to the logged trajectory with the real criterion
classes (`Termination.check`) — exactly what a servo call with that criterion does,
because a criterion only stops runs and the world draws its noise for all runs alike
(`--verify` checks this against direct servo calls). Post-hoc choices — what d2
measures, what n_i and d average over, whether n_i counts the three test moves — are
evaluated on the same batches.

Each reading gets a loss: the sum over table cells of ((ours − paper) / SE)², SE combining
the Monte Carlo standard error of our cell, that of the paper's (same size, same
spread), and the paper's rounding. Results go to OUT/grid.json and OUT/grid.csv; the best
readings are printed.

    .venv/bin/python scripts/fit_paper.py --out out/fit --seed 1
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eyefuse.core.affine import affine_from_test_moves
from eyefuse.core.estimators import KalmanFilter, LeastSquares
from eyefuse.core.status import Status
from eyefuse.core.termination import (
    CartesianStep,
    Criterion,
    ImageStep,
    Progress,
    StepMeasure,
    Termination,
)
from eyefuse.experiments.paper_settings import AS_PRINTED, REPRODUCED, PaperSettings
from eyefuse.experiments.paper_sim import CRITERIA, PAPER_TABLE1, PAPER_TABLE2
from eyefuse.servo import ServoResult, servo

FloatArray = NDArray[np.float64]

# the paper's printed tables, one copy for the whole project
TABLE1, TABLE2 = PAPER_TABLE1, PAPER_TABLE2
BATCHES = (("LS", 2), ("KF", 2), ("KF", 3))
READINGS = {"reproduced": REPRODUCED, "as_printed": AS_PRINTED}


class ErrorStep(Criterion):
    """Exploratory d2 reading, post hoc only: the image error z = f_m − f_g changed by
    less than `px` in every camera (tool and target both re-measured). The servo's
    `Progress` carries no target image, so this reading exists only in this script."""

    status = Status.IMAGE_STEP

    def __init__(self, px: float, error_px: FloatArray) -> None:
        self.px = px
        self.error_px = error_px  # (K, B, J, 2) tool − goal image per iteration

    @property
    def label(self) -> str:
        return f"{self.px:g}p(z)"

    def fired(self, progress: Progress) -> NDArray[np.bool_]:
        k = progress.iteration
        if k < 1:
            return np.zeros(progress.tool_px.shape[0], dtype=bool)
        step = self.error_px[k] - self.error_px[k - 1]
        length = np.linalg.norm(np.where(progress.in_use[..., None], step, 0.0), axis=-1)
        small = (length < self.px) | ~progress.in_use
        return np.all(small, axis=1) & np.any(progress.in_use, axis=1)


MEASURES = ("observed", "predicted", "error")


def _criteria(text: str, measure: str, error_px: FloatArray) -> tuple[Criterion, ...]:
    out: list[Criterion] = []
    for c in Termination.parse(text).criteria:
        if isinstance(c, ImageStep):
            if measure == "error":
                out.append(ErrorStep(c.px, error_px))
            else:
                out.append(ImageStep(c.px, StepMeasure(measure)))
        else:
            assert isinstance(c, CartesianStep)
            out.append(c)
    return tuple(out)


@dataclass
class Batch:
    """One trajectory batch and, per (measure, criterion), where each run stopped."""

    result: ServoResult
    target: FloatArray
    stops: dict[tuple[str, str], tuple[NDArray[np.int8], NDArray[np.int64], FloatArray]]


def run_batch(
    settings: PaperSettings,
    method: str,
    cameras: int,
    runs: int,
    seed: int,
    measures: tuple[str, ...] = MEASURES,
    offsets: tuple[int, ...] = (0, 3),
) -> Batch:
    """Servo with no convergence criterion, I_max + 1 iterations; evaluate criteria post hoc.

    `offsets`: 0 — n_i counts correction moves and I_max = 200 of them; 3 — n_i counts the
    three test moves too and I_max = 200 bounds that count (197 correction moves), the
    only way counting test moves agrees with Table 2 = Table 1 averaged over all runs.
    """
    rng = np.random.default_rng(seed)
    world = settings.world(cameras, runs, rng)
    target = world.target.copy()
    config = settings.servo_config("5p")  # criterion replaced below
    config = type(config)(
        test_moves_mm=config.test_moves_mm,
        gain=config.gain,
        termination=Termination((), settings.max_iterations + 1),
        safety=config.safety,
    )
    estimator = LeastSquares() if method == "LS" else KalmanFilter(settings.kalman)
    result = servo(world, estimator, config)
    log = result.log
    I_max = settings.max_iterations
    D = config.D
    affine = affine_from_test_moves(result.H, D)
    moves = log.move_mm
    in_use = log.weights > 0
    error_px = log.tool_px - log.goal_px
    positions = result.trajectory_mm[3:]  # after k correction moves: positions[k]
    ended = result.status  # DIVERGED / ABORTED / UNDETERMINED / MAX_ITERATIONS
    ended_at = result.iterations
    B = runs
    stops = {}
    for measure, text, offset in itertools.product(measures, CRITERIA, offsets):
        cap = I_max - offset
        term = Termination(_criteria(text, measure, error_px), cap)
        status = np.full(B, Status.RUNNING, dtype=np.int8)
        at = np.full(B, cap, dtype=np.int64)
        for k in range(cap + 1):
            running = status == Status.RUNNING
            # a run the safety checks stopped in the trajectory batch stops there too
            safety_stop = running & (ended != Status.MAX_ITERATIONS) & (ended_at == k)
            progress = Progress(
                k,
                log.tool_px[k],
                log.tool_px[k - 1] if k else log.tool_px[k],
                in_use[k] & (in_use[k - 1] if k else in_use[k]),
                moves[:k],
                affine,
            )
            fire = term.check(progress)
            new = running & (fire != Status.RUNNING)
            status[new] = fire[new]
            at[new] = k
            late = safety_stop & (status == Status.RUNNING)
            status[late] = ended[late]
            at[late] = k
            if not np.any(status == Status.RUNNING):
                break
        residual = np.linalg.norm(positions[at, np.arange(B)] - target, axis=1)
        stops[(measure, text, offset)] = (status, at, residual)
    return Batch(result, target, stops)


def cell_stats(status: NDArray[np.int8], at: NDArray[np.int64], res: FloatArray) -> dict[str, Any]:
    fired = np.isin(status, [Status.IMAGE_STEP, Status.CARTESIAN_STEP])
    capped = status == Status.MAX_ITERATIONS
    n = at.astype(float)

    def m(x: FloatArray) -> float | None:
        return float(x.mean()) if x.size else None

    def se(x: FloatArray) -> float | None:
        return float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else None

    return {
        "runs": int(status.size),
        "n_r": int(fired.sum()),
        "n_i": m(n[fired]),
        "n_i_se": se(n[fired]),
        "d": m(res[fired]),
        "d_se": se(res[fired]),
        "d_m": m(res[capped]),
        "d_m_se": se(res[capped]),
        "n_i_all": float(n.mean()),
        "n_i_all_se": se(n),
        "d_all": float(res.mean()),
        "d_all_se": se(res),
        "other": int((~fired & ~capped).sum()),
    }


PAPER_RUNS = 1000  # "The experiments were run 1000 times each"


def _z(
    ours: float | None,
    ours_se: float | None,
    n_ours: int,
    paper: float | None,
    n_paper: int,
    rounding: float,
) -> float:
    """(ours − paper)/SE of a mean; SE combines our Monte Carlo error, the paper's (the same
    spread over its `n_paper` runs) and the paper's rounding to `rounding` (uniform)."""
    if paper is None:
        return 0.0
    if ours is None or n_ours < 2:
        return 10.0  # the paper averages over runs where we have (almost) none
    sd = (ours_se or 0.0) * math.sqrt(n_ours)
    se = math.sqrt((ours_se or 0.0) ** 2 + sd**2 / max(n_paper, 1) + rounding**2 / 12)
    return (ours - paper) / max(se, 1e-9)


def _z_count(ours: int, n_ours: int, paper: int) -> float:
    """Two-proportion z of our n_r/runs against the paper's n_r/1000."""
    N = PAPER_RUNS
    p = (ours + paper) / (n_ours + N)
    p = min(max(p, 0.5 / N), 1 - 0.5 / N)
    return (ours / n_ours - paper / N) / math.sqrt(p * (1 - p) * (1 / n_ours + 1 / N))


def score(stats: dict[tuple[str, int, str], dict[str, Any]], t2_average: str) -> dict[str, Any]:
    """z-scores of every cell and the losses of Table 1, Table 2 and both.

    Args:
        stats: (method, cameras, criterion) -> cell_stats.
        t2_average: 'all' (Table 2 averages over every run, I_max runs at I_max) or
            'fired' (the same averages as Table 1).
    """
    z: dict[str, float] = {}
    for (method, crit), (n_r, n_i, d, d_m) in TABLE1.items():
        c = stats[(method, 2, crit)]
        key = f"T1 {method} {crit}"
        z[f"{key} n_r"] = _z_count(c["n_r"], c["runs"], n_r)
        ni = c["n_i"]
        n_capped = c["runs"] - c["n_r"] - c["other"]
        z[f"{key} n_i"] = _z(ni, c["n_i_se"], c["n_r"], n_i, n_r, 1.0)
        z[f"{key} d"] = _z(c["d"], c["d_se"], c["n_r"], d, n_r, 0.1)
        if d_m is not None:
            z[f"{key} d_m"] = _z(c["d_m"], c["d_m_se"], n_capped, d_m, PAPER_RUNS - n_r, 0.1)
    for (cams, crit), (n_i, d) in TABLE2.items():
        c = stats[("KF", cams, crit)]
        key = f"T2 {cams}cam {crit}"
        if t2_average == "all":
            ni, ni_se, dd, dd_se = c["n_i_all"], c["n_i_all_se"], c["d_all"], c["d_all_se"]
            n_o, n_p = c["runs"], PAPER_RUNS
        else:  # the paper's fired count is unknown for the 3-camera row: take ours, scaled
            ni, ni_se, dd, dd_se = c["n_i"], c["n_i_se"], c["d"], c["d_se"]
            n_o = c["n_r"]
            n_p = round(c["n_r"] * PAPER_RUNS / c["runs"])
        z[f"{key} n_i"] = _z(ni, ni_se, n_o, n_i, n_p, 1.0)
        z[f"{key} d"] = _z(dd, dd_se, n_o, d, n_p, 0.1)
    t1 = sum(v * v for k, v in z.items() if k.startswith("T1"))
    t2 = sum(v * v for k, v in z.items() if k.startswith("T2"))
    # Table 2's 2-camera row repeats Table 1's KF cells; count only its 3-camera row
    t2_3 = sum(v * v for k, v in z.items() if k.startswith("T2 3cam"))
    return {"loss_t1": t1, "loss_t2": t2, "loss": t1 + t2_3, "z": z}


def evaluate(
    settings: PaperSettings, runs: int, seed: int, measures: tuple[str, ...] = MEASURES
) -> dict[tuple[str, int, str, str, int], Any]:
    """(method, cameras, measure, criterion, n_i offset) -> cell_stats for one reading."""
    out = {}
    for method, cams in BATCHES:
        batch = run_batch(settings, method, cams, runs, seed, measures)
        for (measure, crit, offset), (status, at, res) in batch.stops.items():
            out[(method, cams, measure, crit, offset)] = cell_stats(status, at + offset, res)
    return out


def verify(settings: PaperSettings, runs: int, seed: int) -> None:
    """Post-hoc stops must equal direct servo calls with each criterion."""
    from eyefuse.experiments.cells import run_cell

    worst = 0
    for method, cams in BATCHES:
        for measure in ("observed", "predicted"):
            s = settings.but(step_measure=StepMeasure(measure))
            offset = 3 if s.count_test_moves else 0
            batch = run_batch(s, method, cams, runs, seed, measures=(measure,), offsets=(offset,))
            for crit in CRITERIA:
                status, at, res = batch.stops[(measure, crit, offset)]
                _, result, world = run_cell(s, method, crit, cams, runs, seed)
                same = (
                    np.array_equal(status, result.status)
                    and np.array_equal(at, result.iterations)
                    and np.allclose(res, world.residual_mm())
                )
                bad = int(np.sum(status != result.status) + np.sum(at != result.iterations))
                worst = max(worst, bad)
                print(
                    f"verify {method} {cams}cam {measure:9s} {crit:7s}: "
                    f"{'identical' if same else f'{bad} runs differ'}"
                )
    print("verify:", "all identical" if worst == 0 else "MISMATCH")
    if worst:
        sys.exit(1)


def table2_identity(i_max: int = 200) -> str:
    """Table 2's 2-camera row recomputed from Table 1's KF row averaged over every run.

    If Table 2 averages over all runs (a run stopped by I_max counting I_max iterations and
    its residual d_m), then n_i = (n_r·n_i + (N − n_r)·I_max)/N and d likewise.
    """
    lines = ["criterion  T1 KF (n_r, n_i, d, d_m)   -> all-run n_i, d   T2 2-camera n_i, d"]
    for crit in CRITERIA:
        n_r, n_i, d, d_m = TABLE1[("KF", crit)]
        N = 1000
        ni_all = (n_r * n_i + (N - n_r) * i_max) / N
        d_all = (n_r * d + (N - n_r) * (d_m if d_m is not None else 0.0)) / N
        t2 = TABLE2[(2, crit)]
        lines.append(
            f"{crit:9s}  ({n_r}, {n_i:g}, {d:g}, {d_m})".ljust(38)
            + f"-> {ni_all:6.1f}, {d_all:4.2f}      {t2[0]:g}, {t2[1]:g}"
        )
    return "\n".join(lines)


def _fmt(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def show(settings: PaperSettings, runs: int, seed: int) -> tuple[str, dict[str, Any]]:
    """Markdown Tables 1 and 2 of one reading beside the paper's numbers, and the cells.

    The reading's own d2 measure, test-move counting and averages are applied.
    """
    measure = settings.step_measure.value
    offset = 3 if settings.count_test_moves else 0
    stats = evaluate(settings, runs, seed, (measure,))

    def means(c: dict[str, Any], average: str) -> tuple[float | None, float | None]:
        return (c["n_i"], c["d"]) if average == "fired" else (c["n_i_all"], c["d_all"])

    def pct(ours: float | None, paper: float) -> str:
        return "-" if ours is None else f"{100 * (ours - paper) / paper:+.0f}"

    lines = [
        f"Table 1 (n_i, d over {settings.table1_average} runs)",
        "",
        "| method | criterion | n_r | paper | n_i | paper | Δ% | d | paper | Δ% | d_m | paper |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    cells: dict[str, Any] = {}
    for (method, crit), (n_r, n_i, d, d_m) in TABLE1.items():
        c = stats[(method, 2, measure, crit, offset)]
        cells[f"T1 {method} {crit}"] = c
        ni, dd = means(c, settings.table1_average)
        lines.append(
            f"| {method} | {crit} | {c['n_r']} | {n_r} | {_fmt(ni)} | {n_i:g} | {pct(ni, n_i)} | "
            f"{_fmt(dd, 2)} | {d:g} | {pct(dd, d)} | {_fmt(c['d_m'], 2)} | {_fmt(d_m)} |"
        )
    lines += [
        "",
        f"Table 2 (KF; n_i, d over {settings.table2_average} runs)",
        "",
        "| cameras | criterion | n_r | n_i | paper | Δ% | d | paper | Δ% |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (cams, crit), (n_i, d) in TABLE2.items():
        c = stats[("KF", cams, measure, crit, offset)]
        cells[f"T2 {cams}cam {crit}"] = c
        ni, dd = means(c, settings.table2_average)
        lines.append(
            f"| {cams} | {crit} | {c['n_r']} | {_fmt(ni)} | {n_i:g} | {pct(ni, n_i)} | "
            f"{_fmt(dd, 2)} | {d:g} | {pct(dd, d)} |"
        )
    sub = {(m, c, k): v for (m, c, ms, k, o), v in stats.items() if ms == measure and o == offset}
    sc = score(sub, settings.table2_average)
    worst = sorted(sc["z"].items(), key=lambda kv: -abs(kv[1]))[:8]
    lines += [
        "",
        f"loss {sc['loss']:.0f} (Table 1 {sc['loss_t1']:.0f}, "
        f"Table 2 both rows {sc['loss_t2']:.0f}); "
        "largest |z|: " + ", ".join(f"{k} {v:+.1f}" for k, v in worst),
    ]
    return "\n".join(lines), {"cells": cells, "z": sc["z"], "loss": sc["loss"]}


def _floats(text: str) -> list[float]:
    out = []
    for part in text.split(","):
        part = part.strip()
        out.append(math.sqrt(float(part[5:-1])) if part.startswith("sqrt(") else float(part))
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/fit"), help="directory for grid.json/csv")
    p.add_argument("--seed", type=int, default=1, help="seed of every batch (same scenarios)")
    p.add_argument("--runs", type=int, default=1000, help="Monte Carlo runs per batch")
    p.add_argument(
        "--gains", default="0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9", help="comma-separated s values"
    )
    p.add_argument(
        "--noise", default="sqrt(5),3,4,5,6", help="comma-separated σ in px; sqrt(x) allowed"
    )
    p.add_argument("--travel", default="375", help="comma-separated start-target distances, mm")
    p.add_argument("--spread", default="50", help="comma-separated target half-widths, mm")
    p.add_argument("--distance", default="2000", help="comma-separated camera distances, mm")
    p.add_argument("--top", type=int, default=10, help="best readings to print")
    p.add_argument(
        "--verify",
        action="store_true",
        help="check post-hoc stops against direct servo calls at the first reading",
    )
    p.add_argument(
        "--show",
        choices=sorted(READINGS),
        help="print Tables 1-2 (markdown) at a named reading of "
        "eyefuse.experiments.paper_settings and write OUT/tables_NAME.md/.json",
    )
    p.add_argument(
        "--t2-average",
        choices=("all", "fired", "both"),
        default="all",
        help="what Table 2's n_i and d average over (default all: see --identity)",
    )
    p.add_argument(
        "--identity",
        action="store_true",
        help="print Table 2's 2-camera row recomputed from Table 1 and exit",
    )
    p.add_argument(
        "--measures",
        default=",".join(MEASURES),
        help="comma-separated d2 readings to score: observed, predicted, error",
    )
    args = p.parse_args(argv)
    measures = tuple(m.strip() for m in args.measures.split(","))
    if not set(measures) <= set(MEASURES):
        p.error(f"--measures: each of {', '.join(MEASURES)}")
    if args.identity:
        print(table2_identity())
        return

    grid = list(
        itertools.product(
            _floats(args.gains),
            _floats(args.noise),
            _floats(args.travel),
            _floats(args.spread),
            _floats(args.distance),
        )
    )
    if args.verify:
        if args.show:
            settings = READINGS[args.show]
        else:
            g, s, t, w, dist = grid[0]
            settings = PaperSettings(
                gain=g, noise_px=s, travel_mm=t, target_spread_mm=w, camera_distance_mm=dist
            )
        verify(settings, args.runs, args.seed)
        return
    if args.show:
        settings = READINGS[args.show]
        text, shown = show(settings, args.runs, args.seed)
        head = f"{args.show}: {settings}\n{args.runs} runs, seed {args.seed}\n"
        print(head)
        print(text)
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / f"tables_{args.show}.md").write_text(head + "\n" + text + "\n")
        (args.out / f"tables_{args.show}.json").write_text(
            json.dumps(
                {"reading": str(settings), "runs": args.runs, "seed": args.seed, **shown},
                indent=1,
            )
            + "\n"
        )
        return
    args.out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    cells: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    for i, (gain, noise, travel, spread, dist) in enumerate(grid):
        settings = PaperSettings(
            gain=gain,
            noise_px=noise,
            travel_mm=travel,
            target_spread_mm=spread,
            camera_distance_mm=dist,
        )
        stats = evaluate(settings, args.runs, args.seed, measures)
        n_scores = len(measures) * 2 * (2 if args.t2_average == "both" else 1)
        reading = {
            "gain": gain,
            "noise_px": round(noise, 4),
            "travel_mm": travel,
            "target_spread_mm": spread,
            "camera_distance_mm": dist,
        }
        for (method, cams, measure, crit, offset), c in stats.items():
            cells.append(
                {
                    **reading,
                    "method": method,
                    "cameras": cams,
                    "measure": measure,
                    "criterion": crit,
                    "n_i_offset": offset,
                    **c,
                }
            )
        for measure, offset, t2avg in itertools.product(
            measures, (0, 3), ("all", "fired") if args.t2_average == "both" else (args.t2_average,)
        ):
            sub = {
                (m, c, k): v
                for (m, c, ms, k, o), v in stats.items()
                if ms == measure and o == offset
            }
            sc = score(sub, t2avg)
            rows.append(
                {
                    **reading,
                    "measure": measure,
                    "n_i_offset": offset,
                    "t2_average": t2avg,
                    "loss": sc["loss"],
                    "loss_t1": sc["loss_t1"],
                    "loss_t2": sc["loss_t2"],
                    "z": sc["z"],
                }
            )
        print(
            f"[{i + 1}/{len(grid)}] s={gain:g} σ={noise:.3g} travel={travel:g} "
            f"spread={spread:g} dist={dist:g}  best loss here "
            f"{min(r['loss'] for r in rows[-n_scores:]):.0f}  ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )

    meta = {
        "command": " ".join(sys.argv),
        "seed": args.seed,
        "runs": args.runs,
        "paper_table1": {f"{m} {c}": v for (m, c), v in TABLE1.items()},
        "paper_table2": {f"{j} {c}": v for (j, c), v in TABLE2.items()},
    }
    (args.out / "grid.json").write_text(
        json.dumps({"meta": meta, "readings": rows, "cells": cells}, indent=1) + "\n"
    )
    with (args.out / "grid.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[k for k in rows[0] if k != "z"])
        w.writeheader()
        for r in rows:
            w.writerow({k: v for k, v in r.items() if k != "z"})
    with (args.out / "cells.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(cells[0]))
        w.writeheader()
        w.writerows(cells)

    rows.sort(key=lambda r: r["loss"])
    print(
        f"\nbest {args.top} readings (loss = Table 1 + Table 2 3-camera row, Σ z²; "
        f"{sum(not k.startswith('T2 2cam') for k in rows[0]['z'])} numbers; Table 2's "
        "2-camera z's reported, not added)"
    )
    for r in rows[: args.top]:
        print(
            f"  loss {r['loss']:8.1f} (T1 {r['loss_t1']:7.1f}, T2 both rows {r['loss_t2']:7.1f})  "
            f"s={r['gain']:g} σ={r['noise_px']:g} travel={r['travel_mm']:g} "
            f"spread={r['target_spread_mm']:g} dist={r['camera_distance_mm']:g} "
            f"d2={r['measure']} n_i+{r['n_i_offset']} T2 over {r['t2_average']}"
        )
    best = rows[0]
    print("\nworst cells at the best reading (z = (ours − paper)/SE):")
    for k, v in sorted(best["z"].items(), key=lambda kv: -abs(kv[1]))[:12]:
        print(f"  {k:24s} {v:+7.1f}")
    print(f"\nwrote {args.out / 'grid.json'}, grid.csv, cells.csv")


if __name__ == "__main__":
    main()
