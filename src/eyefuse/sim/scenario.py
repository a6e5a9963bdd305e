"""Where runs start and where their targets lie."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError

__all__ = ["Scenario", "sample_scenario"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Scenario:
    """Start and target of B runs, robot base frame, mm: `start` (B, 3), `target` (B, 3)."""

    start: FloatArray
    target: FloatArray

    def __post_init__(self) -> None:
        for key in ("start", "target"):
            value = np.asarray(getattr(self, key))
            ok = value.ndim == 2 and value.shape[0] >= 1 and value.shape[1] == 3
            if not ok or not np.issubdtype(value.dtype, np.number):
                raise ConfigError(
                    f"scenario.{key}",
                    f"an array of shape {value.shape}",
                    "(B, 3) mm with B >= 1 runs",
                )
            if not np.all(np.isfinite(value)):
                raise ConfigError(f"scenario.{key}", "non-finite values", "finite positions in mm")
        if np.shape(self.start) != np.shape(self.target):
            raise ConfigError(
                "scenario.target",
                f"shape {np.shape(self.target)}",
                f"the shape of start, {np.shape(self.start)} (one target per run)",
            )


def sample_scenario(
    n_runs: int,
    rng: np.random.Generator,
    travel_mm: float = 375.0,
    target_spread_mm: float = 50.0,
    centre_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> Scenario:
    """Targets uniform in a cube of half-width `target_spread_mm` around the centre; each
    start `travel_mm` away from its target in a uniformly random direction.

    The paper gives only "the distance to be moved is about 375 mm".
    """
    if isinstance(n_runs, bool) or not isinstance(n_runs, int | np.integer) or n_runs < 1:
        raise ConfigError("runs", n_runs, "an integer >= 1")
    if not travel_mm >= 0 or not target_spread_mm >= 0:
        raise ConfigError(
            "travel_mm/target_spread_mm", (travel_mm, target_spread_mm), "lengths >= 0"
        )
    target = np.asarray(centre_mm, float) + rng.uniform(-1, 1, (n_runs, 3)) * target_spread_mm
    direction = rng.normal(size=(n_runs, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return Scenario(start=target + travel_mm * direction, target=target)
