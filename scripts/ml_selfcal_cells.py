"""`ml-selfcal` beside `selfcal`, `km-rls-s1` and the oracle in `reproduce selfcal`'s cells
(docs/selfcal.md, "A maximum-likelihood self-calibrating estimator").

The experiment's own cell runner (`run_block`, the same seeds: seed · 1000 + cell, the same
frames for every method), with `ml-selfcal` added to its method list here rather than in
the experiment, so that `reproduce selfcal`'s outputs stay as they were. Prints per cell
d̄50 of each method, CRB_self and CRB_cal, the ratios and the paired ml-selfcal − selfcal
with its standard error.

    MUJOCO_GL=egl PYTHONPATH=src python scripts/ml_selfcal_cells.py --runs 200 --cells 6 2
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import eyefuse.experiments.beyond.selfcal as experiment
from eyefuse.experiments.beyond.selfcal import BLOCK, CELLS, MOVES, run_block
from eyefuse.experiments.chunks import plan

METHODS = ("km-rls-s1", "calibrated", "selfcal", "ml-selfcal")
_made: list[object] = []
_make = experiment.make_estimator


def _keep(name: str, **kwargs: object) -> object:
    """The experiment's `make_estimator`, keeping `ml-selfcal`'s instance (its `used`)."""
    estimator = _make(name, **kwargs)  # type: ignore[arg-type]
    if name == "ml-selfcal":
        _made.append(estimator)
    return estimator


experiment.make_estimator = _keep  # type: ignore[assignment]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cells", type=int, nargs="*", default=list(range(len(CELLS))))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    rows = []
    for i in args.cells:
        cell = CELLS[i]
        res: dict[str, list[np.ndarray]] = {m: [] for m in METHODS}
        bounds: dict[str, list[np.ndarray]] = {"self": [], "calibrated": []}
        seconds = dict.fromkeys(METHODS, 0.0)
        used: list[np.ndarray] = []
        t0 = time.perf_counter()
        for block in plan(args.runs, BLOCK):
            out = run_block(cell, block, args.seed * 1000 + i, METHODS)
            for m in METHODS:
                res[m].append(out["residual"][m][MOVES])
                seconds[m] += out["seconds"][m]
            for k in bounds:
                bounds[k].append(out[k][MOVES])
            used.append(np.asarray(_made[-1].used))  # type: ignore[attr-defined]
        d = {m: np.concatenate(v) for m, v in res.items()}
        b = {k: float(np.concatenate(v).mean()) for k, v in bounds.items()}
        diff = d["ml-selfcal"] - d["selfcal"]
        row = {
            "cell": i, "distance_mm": cell.distance_mm, "baseline_deg": cell.baseline_deg,
            "cameras": cell.cameras, "noise_px": cell.noise_px, "runs": args.runs,
            "d50": {m: float(v.mean()) for m, v in d.items()},
            "se": {m: float(v.std(ddof=1) / np.sqrt(len(v))) for m, v in d.items()},
            "crb_self": b["self"], "crb_cal": b["calibrated"],
            "ml_minus_selfcal": float(diff.mean()),
            "ml_minus_selfcal_se": float(diff.std(ddof=1) / np.sqrt(len(diff))),
            "ml_at_end": float(np.concatenate(used).mean()),
            "seconds": {m: round(s, 1) for m, s in seconds.items()},
            "wall": round(time.perf_counter() - t0, 1),
        }  # fmt: skip
        rows.append(row)
        r = row["d50"]
        print(
            f"cell {i} d={cell.distance_mm:.0f} b={cell.baseline_deg:.0f} J={cell.cameras} "
            f"s={cell.noise_px:g}: ml {r['ml-selfcal']:.3f} selfcal {r['selfcal']:.3f} "
            f"km-rls-s1 {r['km-rls-s1']:.3f} oracle {r['calibrated']:.3f} "
            f"CRB_self {b['self']:.3f} CRB_cal {b['calibrated']:.3f} | ml/self "
            f"{r['ml-selfcal'] / b['self']:.3f} ml/cal {r['ml-selfcal'] / b['calibrated']:.3f} "
            f"selfcal/self {r['selfcal'] / b['self']:.3f} | ml-selfcal "
            f"{row['ml_minus_selfcal']:+.4f} ± {row['ml_minus_selfcal_se']:.4f} mm | "
            f"ML at end {100 * row['ml_at_end']:.0f} % | "
            f"s {row['seconds']}",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
