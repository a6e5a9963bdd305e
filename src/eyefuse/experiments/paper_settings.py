"""Every setting of the paper's Section 3 simulation, in one place.

PROVISIONAL: the fitted reading (`REPRODUCED`) is being determined by the sweep in
`scripts/fit_paper.py`; see docs/reproduction.md for the evidence behind each number.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..core.estimators import KalmanSettings
from ..core.termination import StepMeasure, Termination
from ..servo import ServoConfig
from ..sim import SimWorld, paper_cameras, sample_scenario

__all__ = ["AS_PRINTED", "REPRODUCED", "PaperSettings"]


@dataclass(frozen=True)
class PaperSettings:
    """The Section 3 simulation.

    Attributes:
        gain: s, the down-scaling of each correction (the paper: 0 < s < 1, no value).
        step_measure: what d2 measures (the paper: "the projection of the moved distance").
        noise_px: σ of the pixel noise per coordinate (the paper: "a variance of 5").
        travel_mm: start-target distance (the paper: "about 375 mm").
        target_spread_mm: half-width of the cube targets are drawn from.
        camera_distance_mm: camera to scene (the paper: "approximately 2 m").
        kalman: P0, Q, R, ξ0 of eq. (11).
        max_iterations: I_max (the paper: 200).
        test_move_mm: length of each axis-aligned test move (the paper: 50 mm).
    """

    gain: float = 0.3
    step_measure: StepMeasure = StepMeasure.OBSERVED
    noise_px: float = float(np.sqrt(5.0))
    travel_mm: float = 375.0
    target_spread_mm: float = 50.0
    camera_distance_mm: float = 2000.0
    kalman: KalmanSettings = field(default_factory=KalmanSettings)
    max_iterations: int = 200
    test_move_mm: float = 50.0

    def servo_config(self, criterion: str) -> ServoConfig:
        """The servo settings for one termination criterion such as '5p|5mm'."""
        d = self.test_move_mm
        return ServoConfig(
            test_moves_mm=((d, 0.0, 0.0), (0.0, d, 0.0), (0.0, 0.0, d)),
            gain=self.gain,
            termination=Termination.parse(criterion, self.max_iterations, self.step_measure),
        )

    def world(self, n_cameras: int, n_runs: int, rng: np.random.Generator) -> SimWorld:
        """A fresh simulated world of `n_runs` runs with the paper's `n_cameras` cameras."""
        cameras = paper_cameras(n_cameras, distance_mm=self.camera_distance_mm)
        scenario = sample_scenario(n_runs, rng, self.travel_mm, self.target_spread_mm)
        return SimWorld(cameras, scenario, self.noise_px, rng)

    def but(self, **changes: object) -> PaperSettings:
        """A copy with some settings changed."""
        return replace(self, **changes)  # type: ignore[arg-type]


AS_PRINTED = PaperSettings()
"""The paper's stated values; open choices at their most literal reading."""

REPRODUCED = PaperSettings()
"""The reading that best reproduces Tables 1 and 2 (provisional until fitted)."""
