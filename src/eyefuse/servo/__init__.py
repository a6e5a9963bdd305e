"""The servo loop (paper Section 2.2) as a package.

- `config`: `ServoConfig`, the settings of one approach.
- `test_moves`: the test-move measurement (eq. 7) and the servo's side of a world.
- `loop`: `servo()`, the loop itself, one function per phase.
- `result`: `ServoResult` and its per-iteration `IterationLog`.
"""

from .config import ServoConfig
from .loop import servo
from .result import IterationLog, ServoResult

__all__ = ["IterationLog", "ServoConfig", "ServoResult", "servo"]
