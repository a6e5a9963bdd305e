"""What every experiment shares: its options and report, the settings record, writing
JSON/CSV/PNG atomically, the checks made before any work, a printed table, a progress bar."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass, is_dataclass
from enum import Enum
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from ..errors import EyefuseError
from ..servo.memory import ResourceError, available_memory, servo_run_bytes
from ..servo.memory import check_memory as servo_check_memory
from .chunks import chunk_size, memory_budget

__all__ = [
    "KEPT_BYTES_PER_RUN",
    "MAX_CAMERAS",
    "Options",
    "OutputError",
    "Report",
    "ResourceError",
    "atomic_write",
    "available_memory",
    "check_memory",
    "check_out",
    "compare_table",
    "estimated_memory",
    "generator",
    "progress",
    "relative_difference",
    "settings_record",
    "write_csv",
    "write_csv_rows",
    "write_json",
    "write_json_at",
]

T = TypeVar("T")


@dataclass(frozen=True)
class Options:
    """What every experiment accepts from the command line.

    Attributes:
        runs: Monte Carlo runs per cell (None: the experiment's default, declared in
            `register`; the experiment itself always sees a count).
        seed: seed of the experiment's random streams (`experiments.streams`: one per
            run, so that a run's numbers do not depend on the chunk it is in).
        out: directory the experiment writes its JSON, CSV and PNG files into.
        progress: show a progress bar.
        workers: worker processes for the experiments made of independent tasks (the
            scene's runs; the chunks of Tables 1-2 and Figures 2-3; `experiments.pool`);
            None: one per core.
        ray: run those tasks on Ray instead: "auto" (a local Ray) or a cluster's address.
        resume: take the cells an interrupted run of the same settings has saved
            (`experiments.checkpoint`).
        chunk_runs: runs per chunk of a Monte Carlo experiment (None: as many as
            `experiments.chunks.memory_budget` holds, at most `chunks.MAX_CHUNK`); the
            numbers do not depend on it (faults, fig4 and compare cut their runs by the
            run count alone, `chunks.COUPLED_CHUNK`).
        scene: the scene experiments' variant (table4): "target" (every-view |
            one-view), "tool" (mark | motion), "method" (the second procedure, a name
            of `scene.PROCEDURES`); empty: the defaults.
    """

    runs: int | None = None
    seed: int = 1
    out: Path = Path("out")
    progress: bool = True
    # how a sweep of independent tasks runs (experiments.pool, experiments.checkpoint)
    workers: int | None = None
    ray: str | None = None
    resume: bool = False
    # how a Monte Carlo experiment cuts its runs (experiments/chunks.py)
    chunk_runs: int | None = None
    # the scene experiments' variant (table4)
    scene: tuple[tuple[str, str], ...] = ()

    @property
    def n_runs(self) -> int:
        """The run count the experiment was given (`Experiment.run` resolves it)."""
        if self.runs is None:
            raise ValueError("Options.runs is resolved by Experiment.run; call that")
        return self.runs


@dataclass(frozen=True)
class Report:
    """What an experiment hands back: a text table to print and the files it wrote."""

    text: str
    files: tuple[Path, ...]
    data: Mapping[str, Any]


class OutputError(EyefuseError):
    """The output folder cannot be written; raised before any work starts."""


def settings_record(settings: Any, leave_out: tuple[str, ...] = ()) -> dict[str, Any]:
    """A frozen settings dataclass as JSON-ready values (enums by value), `leave_out`
    fields dropped."""
    assert is_dataclass(settings) and not isinstance(settings, type)
    return {
        k: (v.value if isinstance(v, Enum) else v)
        for k, v in asdict(settings).items()
        if k not in leave_out
    }


def generator(seed: int, *keys: int) -> np.random.Generator:
    """The random generator of one part of an experiment, from its seed and the part's keys
    (e.g. the group index): `SeedSequence([seed, *keys])`, so parts never share a stream
    and `generator(seed)` is `default_rng(seed)`."""
    return np.random.default_rng(np.random.SeedSequence([seed, *keys]))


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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: Path, write: Callable[[Path], object]) -> Path:
    """Make `path` by `write(temporary)` in the same folder, then `os.replace`: the file is
    either the old one or the whole new one, never a half-written one.

    Args:
        path: the file to make; its folder must exist.
        write: writes the whole file to the path it is given (a hidden file beside
            `path` with the same extension).
    """
    # the temporary keeps the extension: writers that pick the format by it (cv2) work
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    temporary = Path(name)
    try:
        write(temporary)
        os.chmod(temporary, 0o666 & ~_umask())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    return path


def write_json(out: Path, name: str, data: dict[str, Any]) -> Path:
    """Write `out/name.json` atomically (numpy values converted, NaN as null)."""
    out.mkdir(parents=True, exist_ok=True)
    return write_json_at(out / f"{name}.json", data)


def write_json_at(path: Path, data: dict[str, Any]) -> Path:
    """Write the JSON file `path` atomically (its folder must exist; numpy values
    converted, NaN as null): what `write_json` writes, at a path of the caller's."""
    text = json.dumps(_plain(data), indent=2) + "\n"
    return atomic_write(path, lambda p: p.write_text(text))


def write_csv(out: Path, name: str, rows: Sequence[dict[str, Any]]) -> Path:
    """Write `out/name.csv` atomically, one row per dict (columns from the first row)."""
    out.mkdir(parents=True, exist_ok=True)
    buffer = io.StringIO(newline="")
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]) if rows else [])
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _plain(v) for k, v in row.items()})
    text = buffer.getvalue()
    return atomic_write(out / f"{name}.csv", lambda p: p.write_text(text, newline=""))


def write_csv_rows(
    out: Path, name: str, header: Sequence[str], rows: Iterable[Sequence[Any]]
) -> Path:
    """Write `out/name.csv` atomically, streaming: `header`, then every row of `rows` (an
    iterable, e.g. a generator over chunks); the same format as `write_csv`."""
    out.mkdir(parents=True, exist_ok=True)

    def write(path: Path) -> None:
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            writer.writerows([_plain(v) for v in row] for row in rows)

    return atomic_write(out / f"{name}.csv", write)


def check_out(out: Path) -> None:
    """Make sure `out` is a folder this process can write, creating it if needed.

    Raises:
        OutputError: `out` is an existing file, lies under one, or cannot be written.
    """
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is an existing file, not a folder: choose a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".eyefuse-probe.")
    except OSError as error:
        raise OutputError(
            f"--out {out} cannot be written ({error.strerror or error}): choose a writable folder"
        ) from None
    os.close(fd)
    os.unlink(probe)


MAX_CAMERAS = 6
"""The most cameras any experiment uses (the memory estimate assumes them)."""

KEPT_BYTES_PER_RUN = 128
"""The most memory an experiment keeps per run for its whole length, bytes: the order
statistics of its cells and the figures' end positions (`experiments.chunks`; table3's
medians of 30 cells, 120 bytes, are the most)."""


def estimated_memory(runs: int, available: int | None = None, iterations: int = 201) -> int:
    """Bytes an experiment with `runs` runs per cell needs at most at once: one chunk of
    servo runs with `MAX_CAMERAS` cameras (`servo.memory.servo_run_bytes`, as many as the
    budget `chunks.memory_budget(available)` holds) and `KEPT_BYTES_PER_RUN` for every run.

    Args:
        runs: Monte Carlo runs per cell.
        available: bytes free (None: `available_memory()`).
        iterations: iterations per servo call.
    """
    available = available_memory() if available is None else available
    per_run = servo_run_bytes(MAX_CAMERAS, iterations)
    chunk = min(runs, chunk_size(per_run, budget=memory_budget(available)))
    return chunk * per_run + KEPT_BYTES_PER_RUN * runs


def check_memory(runs: int, available: int | None = None) -> None:
    """Refuse `runs` before anything is allocated when the experiment would not fit.

    Args:
        runs: Monte Carlo runs per cell.
        available: bytes free (None: `available_memory()`; unknown: no check).

    Raises:
        ResourceError: the estimate (`estimated_memory`) exceeds the available memory.
    """
    available = available_memory() if available is None else available
    if available is None:  # unknown: no check
        return
    need = estimated_memory(runs, available)
    servo_check_memory(need, f"--runs {runs}", "use fewer runs", available)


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
