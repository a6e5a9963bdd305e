"""The MuJoCo peg-in-hole scene: PUMA 560, rendered cameras, contact (extra ``scene``).

Importing this package does not import MuJoCo or OpenCV; building a `SceneWorld` does
(and raises `NotInstalledError` naming the extra if they are missing).
"""

from eyefuse.scene.arm import Arm, GuardedMoveResult, IKError
from eyefuse.scene.config import CameraConfig, SceneConfig, default_cameras
from eyefuse.scene.puma import PUMA560, DHTable, dh_fk
from eyefuse.scene.world import InsertionResult, MarkingError, SceneWorld, StageTimes

__all__ = [
    "PUMA560",
    "Arm",
    "CameraConfig",
    "DHTable",
    "GuardedMoveResult",
    "IKError",
    "InsertionResult",
    "MarkingError",
    "SceneConfig",
    "SceneWorld",
    "StageTimes",
    "default_cameras",
    "dh_fk",
]
