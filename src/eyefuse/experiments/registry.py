"""The registry of experiments; the command line is generated from it."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError

__all__ = ["EXPERIMENTS", "Experiment", "Options", "Report", "get", "register"]


@dataclass(frozen=True)
class Options:
    """What every experiment accepts from the command line.

    Attributes:
        runs: Monte Carlo runs per cell (None: the experiment's default).
        seed: seed of the one `numpy.random.Generator` the experiment uses.
        out: directory the experiment writes its JSON, CSV and PNG files into.
        progress: show a progress bar.
    """

    runs: int | None = None
    seed: int = 1
    out: Path = Path("out")
    progress: bool = True


@dataclass(frozen=True)
class Report:
    """What an experiment hands back: a text table to print and the files it wrote."""

    text: str
    files: tuple[Path, ...]
    data: Mapping[str, Any]


@dataclass(frozen=True)
class Experiment:
    name: str
    summary: str
    run: Callable[[Options], Report]
    default_runs: int
    tags: tuple[str, ...]


EXPERIMENTS: dict[str, Experiment] = {}


def register(
    name: str, summary: str, default_runs: int = 1000, tags: tuple[str, ...] = ()
) -> Callable[[Callable[[Options], Report]], Callable[[Options], Report]]:
    """Decorator: make `run(options) -> Report` available as `eyefuse reproduce NAME`."""

    def decorate(run: Callable[[Options], Report]) -> Callable[[Options], Report]:
        if name in EXPERIMENTS:
            raise ValueError(f"experiment {name!r} registered twice")
        EXPERIMENTS[name] = Experiment(name, summary, run, default_runs, tags)
        return run

    return decorate


def get(name: str) -> Experiment:
    """The experiment called `name`; a clear error lists the known ones."""
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ConfigError("experiment", name, "one of " + ", ".join(sorted(EXPERIMENTS))) from None
