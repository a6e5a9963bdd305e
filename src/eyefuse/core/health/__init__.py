"""Camera health: turn per-camera evidence into weights, states and logged decisions.

The servo shows a `CameraMonitor` an `Evidence` every iteration (`assess`) and the images
of every set of test moves (`calibrate`); it answers with a `CameraHealth` whose weights go
straight into the fusion. `HealthSettings` holds the thresholds (`detect=False` gives the
paper's loop). Modules: `monitor` (the state machine), `checks` (the χ²₂ statistics),
`settings`, `types` (what goes in and what comes out).
"""

from .monitor import MIN_DETERMINACY, CameraMonitor
from .settings import HealthSettings
from .types import CameraHealth, CameraState, Check, Decision, Evidence, HealthEvents

__all__ = [
    "MIN_DETERMINACY",
    "CameraHealth",
    "CameraMonitor",
    "CameraState",
    "Check",
    "Decision",
    "Evidence",
    "HealthEvents",
    "HealthSettings",
]
