"""The README, the docs and the examples use only the public API, and name only what exists.

The rule. A name is public if it is in `eyefuse.__all__`, or in the `__all__` of one of
the sub-packages that keep an API of their own (`PUBLIC_SUBMODULES`, listed in the
package docstring and in docs/layout.md). The Python blocks of README.md and docs/*.md and
every examples/*.py may import and use only such names: `import eyefuse` and
`eyefuse.NAME`, `from eyefuse import NAME`, `from eyefuse.SUB import NAME`,
`eyefuse.SUB.NAME`. Tests may reach deeper: they test the modules themselves.

Every `src/eyefuse/...py`, `tests/...py` and `examples/...` path, every module path such
as `core/fusion.py` and every dotted `eyefuse.x.y` (or
`core.x.y` in backticks) name in README.md and docs/*.md must
exist (a ```diff block shows a change, not the tree: it is skipped).
"""

from __future__ import annotations

import ast
import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "eyefuse"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))

PUBLIC_SUBMODULES = (
    "methods",
    "sim",
    "sim.robot_faults",
    "baselines",
    "scene",
    "vision",
    "experiments",
    "experiments.paper.settings",
)
"""Sub-packages with an API of their own, each with an explicit `__all__`."""


def _python_blocks(path: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", path.read_text(), flags=re.DOTALL)


def _sources() -> list[tuple[str, str]]:
    out = [(f"{p.name} block {i}", b) for p in DOCS for i, b in enumerate(_python_blocks(p))]
    return out + [(f"examples/{p.name}", p.read_text()) for p in EXAMPLES]


def _exports(module: str) -> set[str]:
    """Public names of `eyefuse.<module>` ("" the top level): its `__all__`, public children."""
    prefix = f"{module}." if module else ""
    children = {s[len(prefix) :].split(".")[0] for s in PUBLIC_SUBMODULES if s.startswith(prefix)}
    if module and module not in PUBLIC_SUBMODULES:  # a namespace on the way, e.g. .paper
        return children
    mod = importlib.import_module(f"eyefuse.{module}" if module else "eyefuse")
    return set(mod.__all__) | children


def _check_chain(parts: list[str]) -> str | None:
    """None if `eyefuse.` + ".".join(parts) names a public thing, else the offending name."""
    module = ""
    for part in parts:
        if part not in _exports(module):
            return f"eyefuse.{module}.{part}" if module else f"eyefuse.{part}"
        module = f"{module}.{part}" if module else part
        if not any(s == module or s.startswith(f"{module}.") for s in PUBLIC_SUBMODULES):
            return None  # a public object: what follows is its own attribute
    return None


def _chain(node: ast.expr) -> list[str] | None:
    parts: list[str] = []
    while isinstance(node, ast.Attribute):
        parts.append(node.attr)
        node = node.value
    if isinstance(node, ast.Name):
        return [node.id, *reversed(parts)]
    return None


def _violations(source: str) -> list[str]:
    tree = ast.parse(source)
    aliases: dict[str, list[str]] = {}  # local name -> path below eyefuse
    bad: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name == "eyefuse" or a.name.startswith("eyefuse."):
                    path = a.name.split(".")[1:]
                    if (v := _check_chain(path)) is not None:
                        bad.append(v)
                    aliases[a.asname or "eyefuse"] = path if a.asname else []
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "eyefuse" or node.module.startswith("eyefuse."):
                path = node.module.split(".")[1:]
                for a in node.names:
                    if (v := _check_chain([*path, a.name])) is not None:
                        bad.append(v)
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):  # inner chains are prefixes: checked alike
            chain = _chain(node)
            if chain and chain[0] in aliases:
                if (v := _check_chain([*aliases[chain[0]], *chain[1:]])) is not None:
                    bad.append(v)
    return sorted(set(bad))


def test_public_submodules_declare_their_api():
    for sub in PUBLIC_SUBMODULES:
        assert isinstance(importlib.import_module(f"eyefuse.{sub}").__all__, list), sub


def test_the_rule_refuses_a_deep_import():
    assert _violations("from eyefuse.core.status import Status") == ["eyefuse.core"]
    assert _violations("import eyefuse\neyefuse.servo_result.x") == ["eyefuse.servo_result"]
    assert _violations("import eyefuse as ef\nef.sim.camera.PinholeCamera") == [
        "eyefuse.sim.camera"
    ]
    assert _violations("import eyefuse\neyefuse.Status.IMAGE_STEP.name") == []
    assert _violations("from eyefuse.experiments.paper.settings import REPRODUCED") == []


def test_docs_and_examples_have_python_to_check():
    names = [name for name, _ in _sources()]
    assert any(n.startswith("README.md") for n in names)
    assert any(n.startswith("examples/") for n in names)


@pytest.mark.parametrize(("name", "source"), _sources(), ids=[n for n, _ in _sources()])
def test_docs_and_examples_import_only_public_names(name, source):
    assert _violations(source) == [], f"{name} uses non-public names"


# --- every path and dotted name the docs give exists ---------------------------------

_PACKAGES = "|".join(p.name for p in SRC.iterdir() if p.is_dir() and p.name[0] != "_")
_ROOTS = "src/eyefuse|tests|examples|scripts|benchmarks"
_SRC_PATH = re.compile(rf"(?:{_ROOTS})/[\w/.-]+\.(?:py|sh|toml)")
_MODULE_PATH = re.compile(rf"(?<![\w/.])(?:{_PACKAGES})/[\w/]+\.py")
_DOTTED = re.compile(r"(?<![\w/.`-])eyefuse(?:\.[A-Za-z_]\w*)+")
_SUB_DOTTED = re.compile(rf"`((?:{_PACKAGES}|methods|errors)(?:\.[A-Za-z_]\w*)+)(?<!\.py)`")


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


@pytest.mark.parametrize("doc", DOCS, ids=[d.name for d in DOCS])
def test_every_module_path_and_dotted_name_in_the_docs_exists(doc):
    text = re.sub(r"```diff\n.*?```", "", doc.read_text(), flags=re.DOTALL)  # proposals
    missing = [p for p in _SRC_PATH.findall(text) if not (ROOT / p).is_file()]
    missing += [
        p
        for p in _MODULE_PATH.findall(text)
        if not (SRC / p).is_file() and not (ROOT / "tests" / p).is_file()
    ]
    missing += [d for d in _DOTTED.findall(text) if not _resolves(d)]
    missing += [d for d in _SUB_DOTTED.findall(text) if not _resolves(f"eyefuse.{d}")]
    assert missing == [], f"{doc.name} names what does not exist"


def test_the_path_check_refuses_what_does_not_exist():
    assert _resolves("eyefuse.servo.loop.observe")
    assert _resolves("eyefuse.scene.run_peg_in_hole")
    assert not _resolves("eyefuse.servo.loop.no_such_phase")
    assert not _resolves("eyefuse.experiments.paper_settings")
    assert _MODULE_PATH.findall("see `core/health.py` and `servo/loop.py`") == [
        "core/health.py",
        "servo/loop.py",
    ]
    assert not (SRC / "core/health.py").is_file()
