"""Writing results the same way for every experiment: JSON, CSV, PNG, a printed table."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

__all__ = ["compare_table", "progress", "relative_difference", "write_csv", "write_json"]

T = TypeVar("T")


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars and arrays to Python, NaN to None."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(out: Path, name: str, data: dict[str, Any]) -> Path:
    """Write `out/name.json` (numpy values converted, NaN as null)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.json"
    path.write_text(json.dumps(_plain(data), indent=2) + "\n")
    return path


def write_csv(out: Path, name: str, rows: Sequence[dict[str, Any]]) -> Path:
    """Write `out/name.csv` with one row per dict (columns from the first row)."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.csv"
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else [])
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _plain(v) for k, v in row.items()})
    return path


def progress(items: Iterable[T], total: int | None, desc: str, enabled: bool) -> Iterator[T]:
    """Iterate with a tqdm progress bar on stderr when enabled and tqdm is installed."""
    if enabled:
        try:
            from tqdm import tqdm
        except ImportError:  # the bar is a convenience, not a requirement
            pass
        else:
            yield from tqdm(items, total=total, desc=desc, leave=False)
            return
    yield from items


def _cell(value: Any, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def compare_table(
    header: Sequence[str],
    rows: Sequence[Sequence[Any]],
    digits: int = 1,
) -> str:
    """A plain aligned text table."""
    cells = [list(header)] + [[_cell(v, digits) for v in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    lines = ["  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def relative_difference(ours: float | None, paper: float | None) -> float | None:
    """(ours - paper) / paper in percent, None where either is missing."""
    if ours is None or paper is None or paper == 0 or not math.isfinite(ours):
        return None
    return 100.0 * (ours - paper) / paper
