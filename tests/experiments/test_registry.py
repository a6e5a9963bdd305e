"""Every experiment module registers itself, and the command line shows them all."""

import ast
import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

from eyefuse.cli import main
from eyefuse.experiments import EXPERIMENTS, GROUPS, load_all

load_all()


def _modules_with_register() -> set[str]:
    """Modules of paper/ and beyond/ that call the `register` decorator."""
    found = set()
    for group in GROUPS:
        package = importlib.import_module(f"eyefuse.experiments.{group}")
        for info in pkgutil.iter_modules(package.__path__):
            path = Path(package.__path__[0]) / f"{info.name}.py"
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef):
                    for d in node.decorator_list:
                        if isinstance(d, ast.Call) and getattr(d.func, "id", "") == "register":
                            found.add(f"{package.__name__}.{info.name}")
    return found


def _fresh(code: str) -> str:
    """stdout of `code` in a fresh interpreter: only what `load_all` finds is registered
    there (this process may have imported other experiment modules directly)."""
    return subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True
    ).stdout


FOUND = json.loads(
    _fresh(
        "import json; from eyefuse.experiments import EXPERIMENTS, load_all; load_all(); "
        "print(json.dumps({n: [e.group, e.body.__module__] for n, e in EXPERIMENTS.items()}))"
    )
)


def test_every_module_that_registers_is_discovered():
    assert _modules_with_register() <= {module for _, module in FOUND.values()}


def test_every_experiment_found_lives_in_paper_or_beyond():
    for name, (group, module) in FOUND.items():
        assert group in GROUPS, name
        assert module.startswith(f"eyefuse.experiments.{group}."), name


def test_registered_experiments_include_the_paper_and_beyond():
    assert {"table1", "table2", "table3", "fig1", "fig2", "fig3", "fig4", "fit"} <= {
        n for n, (g, _) in FOUND.items() if g == "paper"
    }
    assert {"compare", "faults"} <= {n for n, (g, _) in FOUND.items() if g == "beyond"}


def test_list_shows_every_experiment_under_its_group():
    lines = _fresh("from eyefuse.cli import main; main(['list'])").splitlines()
    group = None
    seen = {}
    for line in lines:
        if not line.startswith(" "):
            group = line.rstrip(":")
        else:
            seen[line.split()[0]] = group
    assert seen == {n: g for n, (g, _) in FOUND.items()}


@pytest.mark.parametrize("name", sorted(EXPERIMENTS))
def test_reproduce_help_works(name, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["reproduce", name, "--help"])
    assert exit_.value.code == 0
    assert "--runs" in capsys.readouterr().out


def test_default_runs_come_from_register(tmp_path):
    """Options(runs=None) gives the body the count declared in `register`."""
    from eyefuse.experiments import Experiment, Options, Report

    seen = []

    def body(options: Options) -> Report:
        seen.append(options.n_runs)
        return Report("", (), {})

    Experiment("x", "", body, 7, "paper").run(Options(out=tmp_path))
    Experiment("x", "", body, 7, "paper").run(Options(runs=3, out=tmp_path))
    assert seen == [7, 3]
