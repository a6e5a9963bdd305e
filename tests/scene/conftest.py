"""Scene tests: headless MuJoCo (EGL) and OpenCV; skipped where the extra is missing."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("cv2")

from eyefuse.scene.config import SceneConfig
from eyefuse.scene.world import SceneWorld


@pytest.fixture(scope="module")
def world():
    """The default scene, shared by the tests of one module (each must leave it usable)."""
    with SceneWorld(SceneConfig(), np.random.default_rng(7)) as w:
        yield w
