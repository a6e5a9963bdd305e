"""The MuJoCo peg-in-hole scene: PUMA 560, rendered cameras, contact (extra ``scene``).

Importing this package does not import MuJoCo or OpenCV; building a `SceneWorld` does
(and raises `NotInstalledError` naming the extra if they are missing). The settings are
msgspec Structs (`config`, `procedure`), read from TOML by `load_demo_config`.
"""

from .arm import Arm, GuardedMoveResult, IKError
from .config import (
    CameraConfig,
    DemoConfig,
    SceneConfig,
    default_cameras,
    load_demo_config,
)
from .procedure import (
    PROCEDURES,
    PegInHoleResult,
    ProcedureConfig,
    run_peg_in_hole,
    with_method,
)
from .puma import PUMA560, DHTable, dh_fk
from .world import InsertionResult, MarkingError, SceneWorld, StageTimes

__all__ = [
    "PROCEDURES",
    "PUMA560",
    "Arm",
    "CameraConfig",
    "DHTable",
    "DemoConfig",
    "GuardedMoveResult",
    "IKError",
    "InsertionResult",
    "MarkingError",
    "PegInHoleResult",
    "ProcedureConfig",
    "SceneConfig",
    "SceneWorld",
    "StageTimes",
    "default_cameras",
    "dh_fk",
    "load_demo_config",
    "run_peg_in_hole",
    "with_method",
]
