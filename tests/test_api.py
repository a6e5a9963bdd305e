"""The public API resolves, imports without the heavy extras, and its doc example runs."""

import doctest
import subprocess
import sys

import eyefuse


def test_every_public_name_resolves():
    for name in eyefuse.__all__:
        assert getattr(eyefuse, name) is not None, name


def test_core_imports_without_matplotlib_mujoco_or_opencv():
    code = (
        "import sys; sys.modules.update({m: None for m in ('matplotlib', 'mujoco', 'cv2', "
        "'mink', 'tqdm', 'msgspec')}); "
        "import eyefuse, eyefuse.experiments; eyefuse.experiments.load_all()"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_docstring_example_runs():
    failures, _ = doctest.testmod(eyefuse, verbose=False)
    assert failures == 0
