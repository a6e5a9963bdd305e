"""One `reproduce selfcal` geometry at several pixel noises: how close each method comes to
the self-calibration bound CRB_self as σ shrinks (docs/selfcal.md, "What limits selfcal
in the worst cell").

The experiment's own cell runner (`experiments.beyond.selfcal.run_block`: the same frames
for every method, the bounds for the frames `selfcal` is given) with `ml-selfcal` added,
two cameras, 1000 + 100 σ + the seed · 10⁴ as the cell seed. Prints per σ: CRB_self /
CRB_cal, every method's d̄50 / CRB_self with its standard error, and every method's
d̄50 over the calibrated oracle's on the same runs, paired (its standard error from the
per-run differences: the noise sample's luck, common to both, cancels).

    MUJOCO_GL=egl PYTHONPATH=src python scripts/selfcal_noise_sweep.py --distance-mm 3000 \\
        --baseline-deg 30 --sigma 0.25 0.5 1 2 --runs 500
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from eyefuse.experiments.beyond.selfcal import BLOCK, MOVES, Cell, run_block
from eyefuse.experiments.chunks import plan

METHODS = ("km-rls-s1", "calibrated", "selfcal", "ml-selfcal")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--distance-mm", type=float, default=3000.0)
    ap.add_argument("--baseline-deg", type=float, default=30.0)
    ap.add_argument("--sigma", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0])
    ap.add_argument("--runs", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for sigma in args.sigma:
        cell = Cell(args.distance_mm, args.baseline_deg, 2, sigma)
        residual: dict[str, list[np.ndarray]] = {m: [] for m in METHODS}
        own, cal = [], []
        t0 = time.perf_counter()
        for block in plan(args.runs, BLOCK):
            out = run_block(cell, block, args.seed * 10_000 + 1000 + round(sigma * 100), METHODS)
            for m in METHODS:
                residual[m].append(out["residual"][m][MOVES])
            own.append(out["self"][MOVES])
            cal.append(out["calibrated"][MOVES])
        bound = float(np.concatenate(own).mean())
        oracle = np.concatenate(residual["calibrated"])
        ratios, paired = [], []
        for m in METHODS:
            d = np.concatenate(residual[m])
            ratios.append(f"{m} {d.mean() / bound:.3f} ± {d.std() / np.sqrt(d.size) / bound:.3f}")
            if m != "calibrated":  # the same frames as the oracle: its noise luck cancels
                diff = (d - oracle) / oracle.mean()
                paired.append(f"{m} {1 + diff.mean():.3f} ± {diff.std() / np.sqrt(d.size):.3f}")
        print(
            f"{args.distance_mm / 1000:g} m {args.baseline_deg:g}° σ = {sigma:g} px, "
            f"{args.runs} runs: CRB_self / CRB_cal {bound / np.concatenate(cal).mean():.4f}; "
            f"d̄50 / CRB_self: {', '.join(ratios)}; d̄50 / the oracle's (paired): "
            f"{', '.join(paired)} ({time.perf_counter() - t0:.0f} s)",
            flush=True,
        )


if __name__ == "__main__":
    main()
