"""Import OpenCV for the trackers, or say how to install it."""

from __future__ import annotations

from types import ModuleType

from eyefuse.errors import NotInstalledError

__all__ = ["import_cv2"]


def import_cv2() -> ModuleType:
    """Return the `cv2` module (opencv-python-headless).

    Raises:
        NotInstalledError: OpenCV is missing (install the `scene` extra).
    """
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise NotInstalledError("opencv-python-headless", "scene") from exc
    return cv2
