"""`eyefuse reproduce selfcal`: the perspective mode against the affine estimators, the
calibrated oracle and both Cramér–Rao bounds (issue 10, docs/selfcal.md).

Cells (`CELLS`), one factor at a time around a two-camera set-up at σ = 2 px:

- distance × baseline: cameras 0.5, 1, 2 and 3 m from the scene centre, two of them
  30° (narrow) or 90° (wide) apart in azimuth;
- cameras: J = 3 and 6 spread over the wide arc, at 0.5 m and 3 m;
- noise: σ = 1 and 5 px, wide pair, at 0.5 m and 3 m.

Cameras sit at 30° elevation on an arc around the scene centre (`arc_cameras`), f = 20 mm
at 70 px/mm, no distortion (the oracle needs none). Each run starts `travel(d)` =
min(375 mm, 0.3 d) from its target (the paper's 375 mm, shortened so that cameras half a
metre away keep the tool in front of them), targets uniform in a cube of half-width
min(50 mm, 0.05 d); test moves 50 mm along x, y, z; every method at its own gain where
its registration names one (`km-rls-s1` and `selfcal` s = 1), the calibrated oracle at
`selfcal`'s (its reference), else the reproduced s; 50 correction moves, no early stop,
health monitor off, common random numbers (each run's own streams, `experiments.streams`).
Every method makes the calibration tour after the test moves
(`ServoConfig.calibration_moves`): `selfcal` needs it, the others but the oracle do not
use its frames, and so every method sees the same noise frame for frame (without it the
tour's extra frames shifted `selfcal`'s noise against the others', which moved the
comparison by 2-7 % at 200 runs by chance alone). Residual: the simulator's true
‖m − g‖ after n moves (as `compare`). Bounds: for the frames `selfcal` is given (and
the oracle uses): the noise-free approach at `selfcal`'s s = 1, the tool alone at every
pose the servo hands over (`TruePositions.poses`: the four test-move poses, four more
for each round of longer test moves where a run's H was too noisy (every run of the batch
is seen again then, the others where they stand), the tour's six corners), until
2026-12-25 `compare`'s (four tool-only frames at s = 0.425). The affine bound is for the
same frames, which the affine estimators here do not use, and so is CRB_self
(`bounds.self_calibration_bound`: the cameras' projections unknown, since 2026-12-25),
the floor of any unbiased self-calibrating estimator: where it is above 1.1 CRB_cal the
issue's criterion asks for more than the frames hold (`done.attainable`).

Per cell and method: mean (and standard error) and 95th percentile residual after 10, 20,
50 moves; for `selfcal` the share of runs in pinhole mode at the end and the median move
of the switch. The issue's criterion per cell: d̄50(selfcal) ≤ 1.1 CRB_cal(50) and
d̄50(selfcal) ≤ the best affine estimator's d̄50 (the means); beside it, the paired mean
of selfcal − best affine per run with its standard error, which tells a difference from
the cell's noise (every method sees the same noise frame for frame).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...bounds import mean_distance, pinhole_tangents, self_calibration_bound
from ...core.termination import Termination
from ...methods import make_estimator, method_spec
from ...servo import ServoConfig, servo
from ...sim import PinholeCamera, SimWorld, sample_scenario
from ...sim.camera import look_at
from .. import register
from ..chunks import Mean, Quantile, plan
from ..common import Options, Report, compare_table, progress, write_csv, write_json
from ..paper.settings import REPRODUCED
from ..plots import selfcal_figure
from ..streams import RunStreams
from .compare import TruePositions, _bounds, bound_frames

__all__ = ["AFFINE", "CELLS", "METHODS", "Cell", "arc_cameras", "run_block", "travel_mm"]

METHODS = ("paper-kf", "km-rls", "km-rls-s1", "calibrated", "selfcal")
AFFINE = ("paper-kf", "km-rls", "km-rls-s1")
"""The affine (uncalibrated) estimators the perspective mode must not fall behind."""
MOVES = 50
CHECKPOINTS = (10, 20, 50)
BOUNDS = ("affine", "calibrated", "self")
"""The bounds per cell: the affine model's, the calibrated cameras' (CRB_cal) and the
unknown pinholes' (CRB_self), `bounds`."""
BLOCK = 250
"""Runs per servo call (the cut depends on the run count alone)."""


@dataclass(frozen=True)
class Cell:
    """One cell: camera distance (mm), baseline (degrees of azimuth the cameras span),
    camera count and pixel noise σ (px)."""

    distance_mm: float
    baseline_deg: float
    cameras: int
    noise_px: float


CELLS = (
    *(Cell(d, b, 2, 2.0) for d in (500.0, 1000.0, 2000.0, 3000.0) for b in (30.0, 90.0)),
    *(Cell(d, 90.0, J, 2.0) for J in (3, 6) for d in (500.0, 3000.0)),
    *(Cell(d, 90.0, 2, s) for s in (1.0, 5.0) for d in (500.0, 3000.0)),
)


def travel_mm(distance_mm: float) -> float:
    """Start-to-target distance for cameras `distance_mm` away: min(375, 0.3 d)."""
    return min(REPRODUCED.travel_mm, 0.3 * distance_mm)


def arc_cameras(n: int, distance_mm: float, baseline_deg: float) -> list[PinholeCamera]:
    """`n` cameras at 30° elevation, `distance_mm` from the origin, their azimuths evenly
    over `baseline_deg` (centred on −y), looking at the origin, z up."""
    azimuths = np.deg2rad(-90.0 + np.linspace(-baseline_deg / 2, baseline_deg / 2, n))
    elevation = np.deg2rad(30.0)
    cameras = []
    for a in azimuths:
        centre = distance_mm * np.array(
            [np.cos(elevation) * np.cos(a), np.cos(elevation) * np.sin(a), np.sin(elevation)]
        )
        cameras.append(PinholeCamera(look_at(centre, np.zeros(3)), centre))
    return cameras


def _gain(method: str) -> float:
    """The method's own s where its registration names one; the oracle at `selfcal`'s (it is
    the reference for `selfcal`); else the reproduced s."""
    own = method_spec("selfcal" if method == "calibrated" else method).gain
    return own if own is not None else REPRODUCED.gain


def _config(method: str) -> ServoConfig:
    D = REPRODUCED.test_move_mm * np.eye(3)
    return ServoConfig(
        test_moves_mm=tuple(tuple(float(v) for v in row) for row in D.T),  # type: ignore[misc]
        gain=_gain(method),
        termination=Termination((), MOVES),
        health=None,
        calibration_moves=True,  # every method: the same frames, so the same noise
    )


def run_block(
    cell: Cell, runs: range, seed: int, methods: tuple[str, ...] = METHODS
) -> dict[str, Any]:
    """Every method on `runs` of one cell: residuals (MOVES + 1, B) per method, the
    switch of `selfcal`, the bounds (n -> (B,)) and seconds per method."""
    cameras = arc_cameras(cell.cameras, cell.distance_mm, cell.baseline_deg)
    streams = RunStreams(seed, runs)
    residual, seconds, extra = {}, {}, {}
    spread = min(REPRODUCED.target_spread_mm, 0.05 * cell.distance_mm)
    for method in methods:
        rng = streams.generator()
        scenario = sample_scenario(len(runs), rng, travel_mm(cell.distance_mm), spread)
        world = SimWorld(cameras, scenario, cell.noise_px, rng)
        t0 = time.perf_counter()
        estimator = make_estimator(method, cameras=cameras)
        recorder = TruePositions(estimator, world)
        result = servo(world, recorder, _config(method))
        seconds[method] = time.perf_counter() - t0
        positions = [*recorder.positions, world.tool.copy()]
        positions += [positions[-1]] * (MOVES + 1 - len(positions))
        residual[method] = np.linalg.norm(np.stack(positions) - scenario.target, axis=2)
        if method == "selfcal":
            mode = result.log.mode
            extra["pinhole_at_end"] = mode[-1] == 1 if len(mode) else np.zeros(len(runs), bool)
            extra["switched_at"] = np.asarray(estimator.switched_at, dtype=float)  # type: ignore[attr-defined]
    settings = REPRODUCED
    # every method is told of the same tool-only poses (they come before any correction)
    alone = np.stack(recorder.poses, axis=1) - scenario.target[:, None]
    affine, calibrated = _bounds(
        cameras, scenario.start, scenario.target, cell.noise_px, settings, CHECKPOINTS,
        gain=_gain("selfcal"), tool_only_mm=alone,
    )  # fmt: skip
    own = _self_bound(cameras, scenario.start, scenario.target, cell.noise_px, alone)
    return {"residual": residual, "seconds": seconds, "affine": affine,
            "calibrated": calibrated, "self": own, **extra}  # fmt: skip


def _self_bound(
    cameras: list[PinholeCamera],
    start: np.ndarray,
    target: np.ndarray,
    noise_px: float,
    tool_only_mm: np.ndarray,
    model: str | None = None,
) -> dict[int, np.ndarray]:
    """CRB_self (`bounds.self_calibration_bound`, the cameras unknown) as a mean distance
    (n -> (B,), mm), for the frames and true cameras `_bounds` gives CRB_cal; with `model`
    (a key of `bounds.PINHOLE_MODELS`) the bound for that constrained pinhole instead, true
    of these cameras (zero skew, unit aspect, the principal point the nominal (320, 240),
    no distortion)."""
    tests, offsets = bound_frames(start, target, REPRODUCED, _gain("selfcal"), tool_only_mm)
    positions = target[:, None] + np.concatenate([tests, offsets], axis=1)
    P = np.stack([c.projection_matrix for c in cameras])
    P = np.broadcast_to(P, (len(target), *P.shape))
    tangents = None
    if model is not None:
        tangents = pinhole_tangents(
            np.stack([c.intrinsics for c in cameras]),
            np.stack([c.rotation for c in cameras]),
            np.stack([c.centre_mm for c in cameras]),
            model,
        )
        tangents = np.broadcast_to(tangents, (len(target), *tangents.shape))
    cov = self_calibration_bound(P, positions, target, np.array(CHECKPOINTS), noise_px, tangents)
    distance = mean_distance(cov)
    return {n: distance[:, i] for i, n in enumerate(CHECKPOINTS)}


class _Tally:
    """One cell's statistics, streamed over its blocks."""

    def __init__(self, runs: int, methods: tuple[str, ...]) -> None:
        self.methods = methods
        self.d = {m: {n: Mean() for n in CHECKPOINTS} for m in methods}
        self.p95 = {m: Quantile(runs, 0.95) for m in methods}
        self.bound = {k: {n: Mean() for n in CHECKPOINTS} for k in BOUNDS}
        self.paired = {m: Mean() for m in AFFINE if m in methods and "selfcal" in methods}
        self.pinhole = Mean()
        self.switch = Quantile(runs)
        self.seconds = dict.fromkeys(methods, 0.0)
        self.runs = 0

    def add(self, block: dict[str, Any]) -> None:
        B = next(iter(block["residual"].values())).shape[1]
        keep = np.ones(B, dtype=bool)
        self.runs += B
        for m in self.methods:
            r = block["residual"][m]
            for n in CHECKPOINTS:
                self.d[m][n].add(r[n], keep)
            self.p95[m].add(r[MOVES], keep)
            self.seconds[m] += block["seconds"][m]
        for k in BOUNDS:
            for n in CHECKPOINTS:
                self.bound[k][n].add(block[k][n], keep)
        for m, paired in self.paired.items():
            paired.add(block["residual"]["selfcal"][MOVES] - block["residual"][m][MOVES], keep)
        if "pinhole_at_end" in block:
            self.pinhole.add(block["pinhole_at_end"].astype(float), keep)
            switched = block["switched_at"]
            self.switch.add(np.where(switched >= 0, switched, np.inf), keep)

    def row(self, cell: Cell) -> dict[str, Any]:
        meta = {
            "distance_mm": cell.distance_mm, "baseline_deg": cell.baseline_deg,
            "cameras": cell.cameras, "noise_px": cell.noise_px, "runs": self.runs,
        }  # fmt: skip
        methods: dict[str, dict[str, Any]] = {
            m: {
                "d_mean": {str(n): self.d[m][n].mean for n in CHECKPOINTS},
                "d_se": {str(n): self.d[m][n].se for n in CHECKPOINTS},
                "d_p95_50": self.p95[m].percentile(95),
                "seconds": round(self.seconds[m], 2),
            }
            for m in self.methods
        }
        bounds = {k: {str(n): v[n].mean for n in CHECKPOINTS} for k, v in self.bound.items()}
        out: dict[str, Any] = {**meta, "methods": methods, "bounds": bounds}
        if "selfcal" in self.methods:
            median = self.switch.median
            out["selfcal_pinhole_at_end"] = self.pinhole.mean
            out["selfcal_switch_median"] = None if median is None or median == np.inf else median
            d50 = {m: float(methods[m]["d_mean"]["50"]) for m in self.methods}
            crb = float(bounds["calibrated"]["50"] or np.nan)
            crb_self = float(bounds["self"]["50"] or np.nan)
            best = min((m for m in AFFINE if m in d50), key=lambda m: d50[m])
            out["done"] = {
                "selfcal_over_calibrated_bound": d50["selfcal"] / crb,
                "within_1_1": bool(d50["selfcal"] <= 1.1 * crb),
                "self_bound_over_calibrated_bound": crb_self / crb,
                "selfcal_over_self_bound": d50["selfcal"] / crb_self,
                # can any unbiased self-calibrating estimator meet the 1.1 x CRB_cal?
                "attainable": bool(crb_self <= 1.1 * crb),
                "best_affine": best,
                "selfcal_over_best_affine": d50["selfcal"] / d50[best],
                "not_worse_than_affine": bool(d50["selfcal"] <= d50[best]),
                "paired_minus_best_affine_mm": self.paired[best].mean,
                "paired_se_mm": self.paired[best].se,
            }
        return out


@register(
    "selfcal",
    "the perspective mode (self-calibration) against affine estimators, the oracle and both bounds",
    1000,
)
def selfcal(options: Options) -> Report:
    runs = options.n_runs
    tasks = [(i, block) for i in range(len(CELLS)) for block in plan(runs, BLOCK)]
    rows: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    tally: _Tally | None = None
    for i, block in progress(tasks, len(tasks), "selfcal", options.progress):
        if block.start == 0:
            tally = _Tally(runs, METHODS)
        assert tally is not None
        tally.add(run_block(CELLS[i], block, options.seed * 1000 + i))
        if block.stop == runs:
            rows.append(tally.row(CELLS[i]))
    elapsed = time.perf_counter() - t0
    done = [r["done"] for r in rows]
    data = {
        "rows": rows,
        "done": {
            "cells": len(rows),
            "within_1_1": sum(d["within_1_1"] for d in done),
            "not_worse_than_affine": sum(d["not_worse_than_affine"] for d in done),
            "attainable": sum(d["attainable"] for d in done),
        },
        "settings": {
            "runs": runs, "seed": options.seed, "moves": MOVES, "gain": REPRODUCED.gain,
            "test_move_mm": REPRODUCED.test_move_mm, "methods": list(METHODS),
            "seconds": round(elapsed, 1),
        },
    }  # fmt: skip
    flat = [_flat(r) for r in rows]
    files = [
        write_json(options.out, "selfcal", data),
        write_csv(options.out, "selfcal", flat),
        selfcal_figure(rows, options.out / "selfcal.png"),
    ]
    return Report(_text(rows, elapsed), tuple(files), data)


def _flat(row: dict[str, Any]) -> dict[str, Any]:
    out = {k: v for k, v in row.items() if not isinstance(v, dict)}
    for m, v in row["methods"].items():
        for n, d in v["d_mean"].items():
            out[f"{m}_d{n}"] = d
        out[f"{m}_p95_50"] = v["d_p95_50"]
    for k, v in row["bounds"].items():
        for n, d in v.items():
            out[f"crb_{k}_{n}"] = d
    out |= {f"done_{k}": v for k, v in row["done"].items()}
    return out


def _text(rows: list[dict[str, Any]], elapsed: float) -> str:
    header = ["d mm", "base°", "J", "σ", *METHODS, "CRB aff", "CRB cal", "CRB self",
              "self/cal", "sc/cal", "sc/self", "sc/aff", "sc-aff mm", "± se", "pin%"]  # fmt: skip
    table = []
    for r in rows:
        m, b, d = r["methods"], r["bounds"], r["done"]
        table.append([
            r["distance_mm"], r["baseline_deg"], r["cameras"], r["noise_px"],
            *(m[x]["d_mean"]["50"] for x in METHODS), b["affine"]["50"], b["calibrated"]["50"],
            b["self"]["50"], d["self_bound_over_calibrated_bound"],
            d["selfcal_over_calibrated_bound"], d["selfcal_over_self_bound"],
            d["selfcal_over_best_affine"],
            d["paired_minus_best_affine_mm"], d["paired_se_mm"], 100 * r["selfcal_pinhole_at_end"],
        ])  # fmt: skip
    within = sum(r["done"]["within_1_1"] for r in rows)
    better = sum(r["done"]["not_worse_than_affine"] for r in rows)
    attainable = sum(r["done"]["attainable"] for r in rows)
    return "\n".join([
        "mean residual after 50 moves, mm",
        compare_table(header, table, digits=3),
        f"selfcal within 1.1 x CRB_cal(50): {within} of {len(rows)} cells; "
        f"not worse than the best affine estimator: {better} of {len(rows)} ({elapsed:.0f} s)",
        f"CRB_self(50) <= 1.1 x CRB_cal(50) (the criterion attainable by a self-calibrating "
        f"estimator): {attainable} of {len(rows)} cells",
    ])  # fmt: skip
