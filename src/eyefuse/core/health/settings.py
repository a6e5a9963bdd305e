"""How the camera monitor judges cameras: `HealthSettings`, its thresholds and windows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError

__all__ = ["HealthSettings"]


@dataclass(frozen=True)
class HealthSettings:
    """How the monitor judges cameras.

    Attributes:
        detect: False: the paper's loop (every valid camera has weight 1, nothing is
            isolated, no noise estimated).
        chi2: threshold on every χ²₂ statistic (13.8: a 0.1 % false alarm per check).
        model_tolerance: α, relative error of the parallel-projection model allowed in
            the checks that use it.
        noise_window: frames of target steps the σ estimate uses.
        noise_floor_px: smallest σ believed, px (a frozen tracker reports no noise).
        prior_steps: weight, in target steps, of the run's pooled σ̂² in each camera's σ̂²;
            the self-check thresholds are also widened by (1 + 8 / steps) while a camera
            has few steps (its σ̂ is uncertain).
        weight_ratio: κ; cameras with σ <= κ σ_best keep weight 1, noisier ones
            (κ σ_best / σ)².
        noise_ratio: a camera with σ̂ above this many times the best camera's is flagged
            NOISE (its test-move images are as noisy, and that error does not average out
            over iterations as its frame noise does).
        isolate_after, isolate_window: isolate after this many flagged frames among the
            last `isolate_window`.
        readmit_after: clean cross-checked frames in a row that re-admit a camera.
        test_snr: a camera whose test-move images F^j have a smaller singular value below
            this many noise σ is BLIND.
        min_test_px: ... and also below this many px.
    """

    detect: bool = True
    chi2: float = 13.8
    model_tolerance: float = 0.25
    noise_window: int = 30
    noise_floor_px: float = 0.5
    prior_steps: float = 3.0
    weight_ratio: float = 2.0
    noise_ratio: float = 3.0
    isolate_after: int = 3
    isolate_window: int = 5
    readmit_after: int = 5
    test_snr: float = 1.0
    min_test_px: float = 2.0

    def __post_init__(self) -> None:
        positive = (
            "chi2",
            "noise_floor_px",
            "prior_steps",
            "min_test_px",
            "test_snr",
        )
        for key in positive:
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"health.{key}", value, "a finite number > 0")
        if not (np.isfinite(self.model_tolerance) and self.model_tolerance >= 0):
            raise ConfigError("health.model_tolerance", self.model_tolerance, "a ratio >= 0")
        if not self.weight_ratio >= 1:
            raise ConfigError("health.weight_ratio", self.weight_ratio, "a factor >= 1")
        if not self.noise_ratio >= self.weight_ratio:
            raise ConfigError("health.noise_ratio", self.noise_ratio, "a factor >= weight_ratio")
        for key in ("noise_window", "isolate_window", "readmit_after"):
            value = getattr(self, key)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"health.{key}", value, "an integer >= 1")
        n = self.isolate_after
        if not (isinstance(n, int) and 1 <= n <= self.isolate_window):
            raise ConfigError(
                "health.isolate_after", self.isolate_after, "an integer in 1..isolate_window"
            )
