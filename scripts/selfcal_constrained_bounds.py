"""The self-calibration bound with the cameras' usual constraints (issue 10, docs/selfcal.md
"The self-calibration bound"): for every cell of `eyefuse reproduce selfcal` at a seed,
with its runs and frames, the mean bound after 50 moves for P_j free (11 dof), square pixels
(9), a known principal point (7) and known intrinsics (6), over CRB_cal. Bounds only, but
the tool-only poses the bounds count (`TruePositions.poses`) are the ones the servo hands
`selfcal` (the experiment's; they can differ from another method's: at 3 m 30° `paper-kf`'s
gave CRB_cal 2.2199 against 2.2263), so `selfcal` runs once per block; the 11-dof and
CRB_cal columns are the experiment's (checked against its JSON with --check).

    PYTHONPATH=src python scripts/selfcal_constrained_bounds.py --seed 1 --runs 1000 \\
        [--check /tmp/selfcal/selfcal.json] [--out table.json]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from eyefuse.bounds import PINHOLE_MODELS
from eyefuse.experiments.beyond import selfcal as sc
from eyefuse.experiments.beyond.compare import TruePositions, _bounds
from eyefuse.experiments.chunks import plan
from eyefuse.experiments.paper.settings import REPRODUCED
from eyefuse.experiments.streams import RunStreams
from eyefuse.methods import make_estimator
from eyefuse.servo import servo
from eyefuse.sim import SimWorld, sample_scenario

N = 50
POSE_METHOD = "selfcal"
"""Whose tool-only poses the bounds count: the experiment's recorder is `selfcal`'s."""


def cell_bounds(cell: sc.Cell, runs: int, seed: int) -> dict[str, float]:
    """Mean bounds (mm) after N moves over the cell's runs: cal, 11, and each model."""
    sums = {k: 0.0 for k in ("cal", "11", *PINHOLE_MODELS)}
    ratio = {k: 0.0 for k in ("11", *PINHOLE_MODELS)}
    cameras = sc.arc_cameras(cell.cameras, cell.distance_mm, cell.baseline_deg)
    spread = min(REPRODUCED.target_spread_mm, 0.05 * cell.distance_mm)
    for block in plan(runs, sc.BLOCK):
        rng = RunStreams(seed, block).generator()
        scenario = sample_scenario(len(block), rng, sc.travel_mm(cell.distance_mm), spread)
        world = SimWorld(cameras, scenario, cell.noise_px, rng)
        recorder = TruePositions(make_estimator(POSE_METHOD, cameras=cameras), world)
        servo(world, recorder, sc._config(POSE_METHOD))
        alone = np.stack(recorder.poses, axis=1) - scenario.target[:, None]
        args = (cameras, scenario.start, scenario.target, cell.noise_px)
        _, cal = _bounds(*args, REPRODUCED, (N,), gain=sc._gain("selfcal"), tool_only_mm=alone)
        sums["cal"] += cal[N].sum()
        for key, model in (("11", None), *((m, m) for m in PINHOLE_MODELS)):
            own = sc._self_bound(*args, alone, model)[N]
            sums[key] += own.sum()
            ratio[key] += (own / cal[N]).sum()
    out = {k: v / runs for k, v in sums.items()}
    out |= {f"{k}/cal per run": v / runs for k, v in ratio.items()}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--check", help="the experiment's selfcal.json: its CRB_cal, CRB_self")
    parser.add_argument("--out", help="write the rows as JSON here")
    a = parser.parse_args()
    check = json.load(open(a.check))["rows"] if a.check else None
    rows = []
    print("| d (m) | baseline | J | σ px | CRB_cal | 11 dof | 9 (square pixels) | "
          "7 (known c) | 6 (known K) | 11/cal | 9/cal | 7/cal | 6/cal |")  # fmt: skip
    print("|" + "---|" * 13)
    for i, cell in enumerate(sc.CELLS):
        b = cell_bounds(cell, a.runs, a.seed * 1000 + i)
        if check is not None:
            ref = check[i]["bounds"]
            assert abs(ref["calibrated"]["50"] - b["cal"]) < 1e-9 * b["cal"], (i, ref, b)
            assert abs(ref["self"]["50"] - b["11"]) < 1e-9 * b["11"], (i, ref, b)
        rows.append({"cell": vars(cell), **b})
        keys = ("11", *PINHOLE_MODELS)
        print(f"| {cell.distance_mm / 1000:g} | {cell.baseline_deg:g}° | {cell.cameras} | "
              f"{cell.noise_px:g} | {b['cal']:.4f} | "
              + " | ".join(f"{b[k]:.4f}" for k in keys) + " | "
              + " | ".join(f"{b[k] / b['cal']:.4f}" for k in keys) + " |", flush=True)  # fmt: skip
    if a.out:
        json.dump(rows, open(a.out, "w"), indent=1)


if __name__ == "__main__":
    main()
