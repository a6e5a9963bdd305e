"""Scene configuration: the example file is the defaults; bad files, keys and values are
refused as ConfigError naming the key's path and what is allowed."""

from pathlib import Path

import msgspec
import pytest

from eyefuse.errors import ConfigError
from eyefuse.scene.config import CameraConfig, DemoConfig, SceneConfig, load_demo_config
from eyefuse.scene.procedure import PROCEDURES, ProcedureConfig, stopping_rule, with_method
from eyefuse.vision.template import TrackerConfig

pytestmark = pytest.mark.scene

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "scene.toml"


def test_example_file_holds_the_defaults():
    assert load_demo_config(EXAMPLE) == DemoConfig()


def test_a_partial_file_keeps_the_other_defaults(tmp_path):
    path = tmp_path / "partial.toml"
    path.write_text("[procedure]\ngain = 1\n[tracking]\nsearch_px = 30\n")
    cfg = load_demo_config(path)
    assert cfg.procedure == msgspec.structs.replace(ProcedureConfig(), gain=1.0)
    assert cfg.tracking == TrackerConfig(search_px=30)
    assert cfg.scene == SceneConfig()


@pytest.mark.parametrize(
    ("text", "key", "allowed"),
    [
        ("[scene]\nhole_radius = 8.0\n", "scene.hole_radius", "hole_radius_mm"),
        ("[sceen]\n", "sceen", "scene, tracking, marking, procedure"),
        ("scene = 3\n", "scene", "a table with the keys hole_mm"),
        ("[scene]\npeg_radius_mm = 9.0\n", "scene.peg_radius_mm", "less than hole_radius_mm"),
        ("[scene]\nhole_mm = [1, 2]\n", "scene.hole_mm", "a list of 3 numbers, each in [-1000"),
        ("[scene]\nhole_mm = [1, 2, 3000]\n", "scene.hole_mm", "each in [-1000, 1000]"),
        ("[scene]\nhole_mm = [1, 2, 'x']\n", "scene.hole_mm", "a list of 3 numbers"),
        ("[scene]\nhole_depth_mm = 'deep'\n", "scene.hole_depth_mm", "a number in [10, 50]"),
        ("[scene]\nhole_depth_mm = true\n", "scene.hole_depth_mm", "a number in [10, 50]"),
        ("[scene]\nhole_depth_mm = nan\n", "scene.hole_depth_mm", "a number in [10, 50]"),
        (
            "[[scene.cameras]]\nazimuth_deg = 0\nelevation_deg = 30\nfovy_deg = 1\n"
            "[[scene.cameras]]\nazimuth_deg = 90\nelevation_deg = 30\n",
            "scene.cameras[0].fovy_deg",
            "a number in [5, 90]",
        ),
        (
            "[[scene.cameras]]\nazimuth_deg = 0\nelevation_deg = 30\nzoom = 2\n[[scene.cameras]]\n",
            "scene.cameras[0].zoom",
            "allowed keys are azimuth_deg, elevation_deg, distance_mm",
        ),
        (  # no invented defaults: a camera must say where it is
            "[[scene.cameras]]\nazimuth_deg = 0\n[[scene.cameras]]\nazimuth_deg = 9\n",
            "scene.cameras[0].elevation_deg",
            "required: a number in [5, 85]",
        ),
        (
            "[[scene.cameras]]\nazimuth_deg = 0\nelevation_deg = 30\nwidth = 640.5\n"
            "[[scene.cameras]]\n",
            "scene.cameras[0].width",
            "an integer in [64, 2048]",
        ),
        ("[[scene.cameras]]\n", "scene.cameras", "an array of 2 to 6 tables"),
        # TrackerConfig's own rule, the only one: (0, 1]
        ("[tracking]\nmin_score = 1.5\n", "tracking.min_score", "(0, 1]"),
        ("[tracking]\nmin_score = 0\n", "tracking.min_score", "(0, 1]"),
        ("[tracking]\nsearch = 3\n", "tracking.search", "allowed keys are margin_px"),
        ("[tracking]\nsearch_px = 2.5\n", "tracking.search_px", "an integer"),
        ("[tracking]\nmargin_px = -1\n", "tracking.margin_px", ">= 0"),
        ("[procedure]\nestimator = 'magic'\n", "procedure.estimator", "paper-kf"),
        ("[procedure]\nestimator = 'calibrated'\n", "procedure.estimator", "no true cameras"),
        ("[procedure]\ntermination = '2 pixels'\n", "procedure.termination", "'5p'"),
        ("[procedure]\ngain = 0\n", "procedure.gain", "a number in [0.01, 1]"),
        ("[procedure]\nmax_iterations = 0\n", "procedure.max_iterations", "an integer in [1,"),
        ("[procedure]\ngoal_offset_mm = [0, 0, -500]\n", "procedure.goal_offset_mm", "[-200"),
        ("[procedure]\nworkspace_min_mm = [500, 0, 0]\n", "procedure.workspace_min_mm", "<"),
    ],
)
def test_bad_config_is_refused_with_a_clear_message(tmp_path, text, key, allowed):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_demo_config(path)
    assert info.value.key == key
    assert allowed in str(info.value)


@pytest.mark.parametrize(
    ("content", "allowed"),
    [
        (None, "an existing TOML file"),
        ("directory", "not a directory"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "TOML"),
        ("[scene]\n# hole by J\xfcrgen\n".encode("latin-1"), "a UTF-8 text file"),
        (b"[scene\n", "valid TOML"),
    ],
)
def test_an_unreadable_file_is_a_config_error(tmp_path, content, allowed):
    path = tmp_path / "scene.toml"
    if content == "directory":
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_demo_config(path)
    assert info.value.key == "config" and allowed in str(info.value)


def test_camera_config_has_no_invented_position():
    with pytest.raises(TypeError):
        CameraConfig()  # type: ignore[call-arg]


def test_the_two_procedures_differ_only_in_estimator_gain_and_stop():
    paper, ours = PROCEDURES["paper"], PROCEDURES["km-rls"]
    assert paper == ProcedureConfig()
    assert (ours.estimator, ours.gain, ours.termination) == ("km-rls", 0.7, "cov<0.3mm")
    assert with_method(paper, "km-rls") == ours
    assert with_method(ours, "paper") == paper
    moved = msgspec.structs.replace(paper, retest_after=0, test_move_mm=20.0)
    assert with_method(moved, "km-rls").test_move_mm == 20.0  # the geometry stays the user's
    with pytest.raises(ConfigError, match="one of paper, km-rls"):
        with_method(paper, "magic")


def test_stopping_rule_reads_both_kinds():
    assert stopping_rule("2p|1mm", 60).label == "2p|1mm"
    rule = stopping_rule("cov<0.3mm/0.05mm", 40)
    assert rule.label == "cov<0.3mm/0.05mm" and rule.max_iterations == 40
    with pytest.raises(ConfigError):
        stopping_rule("cov<-1mm", 40)


def test_importing_the_scene_does_not_import_heavy_dependencies():
    import subprocess
    import sys

    code = (
        "import sys, eyefuse.scene, eyefuse.vision, eyefuse.experiments.paper.table4\n"
        "heavy = [m for m in ('mujoco', 'cv2', 'mink', 'matplotlib') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_table4_module_imports_without_msgspec():  # the scene is imported when it runs
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['msgspec'] = None\n"
        "import eyefuse.experiments.paper.table4\n"
        "assert 'eyefuse.scene.config' not in sys.modules\n"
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
