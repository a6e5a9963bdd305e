"""Experiments of the paper and beyond, one module each, all in one registry.

Importing this package registers every experiment; `eyefuse list` shows them.
"""

from .registry import EXPERIMENTS, Experiment, Options, Report, get, register

__all__ = ["EXPERIMENTS", "Experiment", "Options", "Report", "get", "register"]


def load_all() -> None:
    """Import every experiment module so that it registers itself."""
    import importlib

    for module in _MODULES:
        importlib.import_module(f"{__name__}.{module}")


# one line per experiment module; a module that needs an extra imports it lazily
_MODULES: list[str] = [
    "paper_sim",
    "paper_figures",
    "paper.table4",
    "compare",
    "fig4",
    "table3",
    "faults",
]
