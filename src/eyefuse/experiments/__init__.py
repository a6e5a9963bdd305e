"""Experiments of the paper and beyond, one module each, all in one registry.

An experiment is a function `run(options) -> Report` in a module of `paper/` (the
paper's tables and figures) or `beyond/` (what eyefuse adds), made available as
`eyefuse reproduce NAME` by the `register` decorator. `load_all()` imports every module
of those two folders (`pkgutil`: no list of modules to keep), so a new experiment is one
new module. The folder is the experiment's group: `eyefuse list` shows "paper" and
"beyond" apart.
"""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable
from dataclasses import dataclass, replace

from ..errors import ConfigError
from .common import Options, Report, check_memory, check_out

__all__ = [
    "EXPERIMENTS",
    "GROUPS",
    "Experiment",
    "Options",
    "Report",
    "get",
    "load_all",
    "register",
]

GROUPS = ("paper", "beyond")
"""The sub-packages experiments live in, in the order `eyefuse list` shows them."""


@dataclass(frozen=True)
class Experiment:
    """One registered experiment.

    Attributes:
        name: what `eyefuse reproduce NAME` calls it.
        summary: one line for `eyefuse list` and `--help`.
        body: the experiment itself; it sees `Options.runs` resolved to a run count.
        default_runs: Monte Carlo runs per cell when `Options.runs` is None.
        group: "paper" or "beyond", the sub-package of its module.
    """

    name: str
    summary: str
    body: Callable[[Options], Report]
    default_runs: int
    group: str

    def run(self, options: Options) -> Report:
        """Run with the runs resolved, after checking the memory and the output folder.

        Raises:
            OutputError: `options.out` cannot be written (before any work is done).
            ResourceError: the runs would need more memory than the machine has.
        """
        runs = options.runs if options.runs is not None else self.default_runs
        check_memory(runs)
        check_out(options.out)
        return self.body(replace(options, runs=runs))


EXPERIMENTS: dict[str, Experiment] = {}


def register(
    name: str, summary: str, default_runs: int = 1000
) -> Callable[[Callable[[Options], Report]], Callable[[Options], Report]]:
    """Decorator: make `run(options) -> Report` available as `eyefuse reproduce NAME`.

    Args:
        name: the experiment's name.
        summary: one line for `eyefuse list`.
        default_runs: runs per cell when the caller gives none; declared only here.
    """

    def decorate(body: Callable[[Options], Report]) -> Callable[[Options], Report]:
        if name in EXPERIMENTS:
            raise ValueError(f"experiment {name!r} registered twice")
        group = body.__module__.removeprefix(__name__ + ".").partition(".")[0]
        EXPERIMENTS[name] = Experiment(name, summary, body, default_runs, group)
        return body

    return decorate


def load_all() -> None:
    """Import every module of `paper/` and `beyond/` so that each experiment registers."""
    for group in GROUPS:
        package = importlib.import_module(f"{__name__}.{group}")
        for module in pkgutil.iter_modules(package.__path__):
            importlib.import_module(f"{package.__name__}.{module.name}")


def get(name: str) -> Experiment:
    """The experiment called `name`; a clear error lists the known ones."""
    load_all()
    try:
        return EXPERIMENTS[name]
    except KeyError:
        raise ConfigError("experiment", name, "one of " + ", ".join(sorted(EXPERIMENTS))) from None
