"""Every experiment module registers itself, and the command line shows them all."""

import ast
import importlib
import pkgutil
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


def test_every_module_that_registers_is_discovered():
    registered = {e.body.__module__ for e in EXPERIMENTS.values()}
    assert _modules_with_register() <= registered


def test_every_experiment_lives_in_paper_or_beyond():
    for e in EXPERIMENTS.values():
        assert e.group in GROUPS, e.name
        assert e.body.__module__.startswith(f"eyefuse.experiments.{e.group}."), e.name


def test_registered_experiments_include_the_paper_and_beyond():
    assert {"table1", "table2", "table3", "fig1", "fig2", "fig3", "fig4", "fit"} <= {
        n for n, e in EXPERIMENTS.items() if e.group == "paper"
    }
    assert {"compare", "faults"} <= {n for n, e in EXPERIMENTS.items() if e.group == "beyond"}


def test_list_shows_every_experiment_under_its_group(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    group = None
    seen = {}
    for line in lines:
        if not line.startswith(" "):
            group = line.rstrip(":")
        else:
            seen[line.split()[0]] = group
    assert seen == {n: e.group for n, e in EXPERIMENTS.items()}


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
