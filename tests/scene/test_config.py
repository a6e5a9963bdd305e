"""Scene configuration: the example file is the defaults; bad keys and values are refused."""

from pathlib import Path

import pytest

from eyefuse.errors import ConfigError
from eyefuse.experiments.demo import DemoConfig, load_demo_config

pytestmark = pytest.mark.scene

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "scene.toml"


def test_example_file_holds_the_defaults():
    assert load_demo_config(EXAMPLE) == DemoConfig()


@pytest.mark.parametrize(
    ("text", "key", "allowed"),
    [
        ("[scene]\nhole_radius = 8.0\n", "scene.hole_radius", "hole_radius_mm"),
        ("[sceen]\n", "sceen", "procedure, scene, tracking"),
        ("[scene]\npeg_radius_mm = 9.0\n", "scene.peg_radius_mm", "less than hole_radius_mm"),
        ("[scene]\nhole_mm = [1, 2]\n", "scene.hole_mm", "a list of 3 numbers"),
        (
            "[[scene.cameras]]\nfovy_deg = 1\n[[scene.cameras]]\n",
            "scene.cameras[0].fovy_deg",
            "[5, 90]",
        ),
        ("[[scene.cameras]]\nzoom = 2\n[[scene.cameras]]\n", "scene.cameras[0].zoom", "k1"),
        ("[[scene.cameras]]\n", "scene.cameras", "an array of 2 to 6 tables"),
        ("[tracking]\nmin_score = 1.5\n", "tracking.min_score", "[0.05, 1]"),
        ("[procedure]\nestimator = 'magic'\n", "procedure.estimator", "kalman"),
        ("[procedure]\ntermination = '2 pixels'\n", "termination", "'5p'"),
    ],
)
def test_bad_config_is_refused_with_a_clear_message(tmp_path, text, key, allowed):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_demo_config(path)
    assert info.value.key == key
    assert allowed in str(info.value)


def test_missing_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="existing TOML file"):
        load_demo_config(tmp_path / "nope.toml")


def test_importing_the_scene_does_not_import_heavy_dependencies():
    import subprocess
    import sys

    code = (
        "import sys, eyefuse.scene, eyefuse.vision, eyefuse.experiments.table4\n"
        "heavy = [m for m in ('mujoco', 'cv2', 'mink', 'matplotlib') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize(
    ("module", "function", "package"),
    [
        ("eyefuse._optional", "import_mujoco", "mujoco"),
        ("eyefuse._optional", "import_cv2", "cv2"),
    ],
)
def test_a_missing_extra_names_the_install_command(monkeypatch, module, function, package):
    import importlib
    import sys

    from eyefuse.errors import NotInstalledError

    monkeypatch.setitem(sys.modules, package, None)  # makes `import package` fail
    with pytest.raises(NotInstalledError, match=r"eyefuse\[scene\]"):
        getattr(importlib.import_module(module), function)()
