"""Import MuJoCo for the scene, headless, or say how to install it.

`MUJOCO_GL` must be set before `mujoco` is first imported; the scene renders offscreen
through EGL unless the user chose another backend (e.g. `osmesa`).
"""

from __future__ import annotations

import os
from types import ModuleType

from eyefuse.errors import NotInstalledError

__all__ = ["import_mujoco"]


def import_mujoco() -> ModuleType:
    """Return the `mujoco` module, configured for offscreen rendering.

    Raises:
        NotInstalledError: mujoco is missing (install the `scene` extra).
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise NotInstalledError("mujoco", "scene") from exc
    return mujoco
