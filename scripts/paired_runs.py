"""Compare two scene sweeps run by run: the paired difference of their residuals.

Two `table4.json` (or `keyed.json`) files of the same cells and seed (`reproduce table4
... --seed S`, each run keyed by its series and run number) share every run's start, block
and noise, so the difference of a run's residual between the two is the change's effect
on that run; its mean and standard error tell the change from the runs' noise, where
the two means alone cannot.

    python scripts/paired_runs.py OLD/table4.json NEW/table4.json [--key d] [--json F]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from eyefuse.experiments.common import write_json_at


def _runs(path: Path) -> dict[tuple[int, int], dict[str, Any]]:
    try:
        data = json.loads(path.read_text())
        return {(int(r["series"]), int(r["run"])): r for r in data["runs"]}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SystemExit(
            f"{path}: not a sweep's JSON with runs keyed by series and run ({exc})"
        ) from None


def paired(
    old: dict[tuple[int, int], dict[str, Any]], new: dict[tuple[int, int], dict[str, Any]], key: str
) -> dict[str, Any]:
    """The paired statistics of `key` over the runs both sweeps finished with a number."""
    both = sorted(
        k
        for k in set(old) & set(new)
        if isinstance(old[k].get(key), int | float) and isinstance(new[k].get(key), int | float)
    )
    if len(both) < 2:
        raise SystemExit(f"{len(both)} runs have {key!r} in both files; at least 2 are needed")
    x = [float(old[k][key]) for k in both]
    y = [float(new[k][key]) for k in both]
    diff = [b - a for a, b in zip(x, y, strict=True)]
    n = len(diff)
    mean = sum(diff) / n
    sd = math.sqrt(sum((d - mean) ** 2 for d in diff) / (n - 1))
    return {
        "key": key,
        "runs": n,
        "only_in_one": len(set(old) ^ set(new)),
        "old_mean": sum(x) / n,
        "new_mean": sum(y) / n,
        "paired_mean": mean,
        "paired_se": sd / math.sqrt(n),
        "new_lower": sum(d < 0 for d in diff),
        "old_inserted": sum(bool(old[k].get("inserted")) for k in both),
        "new_inserted": sum(bool(new[k].get("inserted")) for k in both),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("old", type=Path, help="the reference sweep's JSON")
    parser.add_argument("new", type=Path, help="the changed sweep's JSON")
    parser.add_argument("--key", default="d", help="the run field to compare (d: residual, mm)")
    parser.add_argument("--json", type=Path, help="also write the statistics here")
    args = parser.parse_args(argv)
    out = paired(_runs(args.old), _runs(args.new), args.key)
    print(
        f"{out['runs']} runs in both: {args.key} {out['old_mean']:.4f} -> {out['new_mean']:.4f}, "
        f"paired {out['paired_mean']:+.4f} ± {out['paired_se']:.4f} (standard error), "
        f"lower in {out['new_lower']}/{out['runs']}; inserted {out['old_inserted']} -> "
        f"{out['new_inserted']}"
        + (f"; {out['only_in_one']} runs in one file only" if out["only_in_one"] else "")
    )
    if args.json:
        write_json_at(args.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
