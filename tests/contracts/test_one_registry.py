"""`eyefuse.methods` is the only place that turns a name into an estimator."""

import ast
from pathlib import Path

import eyefuse
from eyefuse.methods import ESTIMATORS, estimator_names, method_spec

SRC = Path(eyefuse.__file__).parent
CLASSES = {
    "LeastSquares", "KalmanFilter", "KnownMotionKalman", "KnownMotionRLS",
    "BroydenBaseline", "KalmanJacobianBaseline", "CalibratedTriangulation",
}  # fmt: skip
HOMES = {"methods.py", "core/estimators", "baselines"}


def _constructions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return [
        node.func.id if isinstance(node.func, ast.Name) else node.func.attr
        for node in ast.walk(tree)
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Name | ast.Attribute)
        and (node.func.id if isinstance(node.func, ast.Name) else node.func.attr) in CLASSES
    ]


def test_no_estimator_is_built_outside_the_registry_and_the_estimator_modules():
    outside = {}
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC).as_posix()
        if rel in HOMES or any(rel.startswith(home + "/") for home in HOMES):
            continue
        built = _constructions(path)
        if built:
            outside[rel] = built
    assert outside == {}, f"estimators built outside eyefuse.methods: {outside}"


def test_every_old_name_resolves_to_one_canonical_estimator():
    assert method_spec("KF").name == method_spec("kalman").name == "paper-kf"
    assert method_spec("paper").name == "paper-kf"
    assert method_spec("LS").name == method_spec("least_squares").name == "paper-ls"
    assert set(estimator_names()) == set(ESTIMATORS)
    assert len(estimator_names(aliases=True)) == len(set(estimator_names(aliases=True)))
