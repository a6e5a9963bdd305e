"""scripts/paired_runs.py: the run-by-run comparison of two scene sweeps."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_SPEC = importlib.util.spec_from_file_location(
    "paired_runs", Path(__file__).parents[2] / "scripts" / "paired_runs.py"
)
assert _SPEC is not None and _SPEC.loader is not None
paired_runs = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(paired_runs)


def _sweep(path: Path, ds: list[float | None]) -> Path:
    runs = [
        {"series": 1 + i // 2, "run": i % 2 + 1, "d": d, "inserted": d is not None}
        for i, d in enumerate(ds)
    ]
    path.write_text(json.dumps({"runs": runs}))
    return path


def test_the_paired_difference_is_the_mean_of_the_runs_differences(tmp_path: Path) -> None:
    old = _sweep(tmp_path / "old.json", [1.0, 2.0, 3.0, 4.0, None])
    new = _sweep(tmp_path / "new.json", [1.5, 2.0, 2.5, 4.5, 9.0])
    out = tmp_path / "stats.json"
    assert paired_runs.main([str(old), str(new), "--json", str(out)]) == 0
    stats = json.loads(out.read_text())
    assert stats["runs"] == 4  # the run without a residual in one file is left out
    assert stats["paired_mean"] == pytest.approx(0.125)  # (0.5 + 0 - 0.5 + 0.5) / 4
    assert stats["paired_se"] == pytest.approx((0.6875 / 3) ** 0.5 / 2)
    assert stats["new_lower"] == 1


def test_a_file_without_runs_is_refused_with_its_name(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"mean": 1}')
    good = _sweep(tmp_path / "good.json", [1.0, 2.0])
    with pytest.raises(SystemExit, match=r"bad\.json"):
        paired_runs.main([str(bad), str(good)])
