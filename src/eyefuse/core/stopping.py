"""A stopping rule from the estimate's own covariance.

The paper's d2 (image step) and d3 (Cartesian step) criteria watch the moves, which a
down-scaled correction keeps small long before a good estimator has averaged enough
frames; they stop good estimators too early. An estimator that reports the covariance C
of its error estimate d̂_e (`Estimate.covariance_mm2`) predicts the mean squared 3D error
of stopping now,

    η² = ‖d̂_e‖² + tr C      (E‖d_e‖² = ‖E d_e‖² + tr Cov),

and, with C falling like 1/n over n frames (information adds up), what one more frame
can gain: η − √(‖d̂_e‖² + tr C · n/(n + 1)). `CovarianceStop` fires when η < `mm` (the
predicted error is small enough) or when the gain of one more frame is below
`min_gain_mm` while the estimate itself asks for less than `mm` of motion (further moves
cannot improve it). Runs whose estimator reports no covariance never stop by this rule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .status import Status
from .termination import BoolArray, Criterion, Progress

__all__ = ["CovarianceStop"]


@dataclass(frozen=True)
class CovarianceStop(Criterion):
    """Stop when the predicted 3D error η = √(‖d̂_e‖² + tr C) is below `mm`, or when one
    more frame would improve it by less than `min_gain_mm` (0 disables that part)."""

    mm: float
    min_gain_mm: float = 0.0
    status: Status = field(default=Status.COVARIANCE, init=False)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.mm) and self.mm > 0):
            raise ConfigError("termination.covariance_mm", self.mm, "a length in mm > 0")
        if not (np.isfinite(self.min_gain_mm) and self.min_gain_mm >= 0):
            raise ConfigError(
                "termination.covariance_min_gain_mm", self.min_gain_mm, "a length in mm >= 0"
            )

    @property
    def label(self) -> str:
        gain = f"/{self.min_gain_mm:g}mm" if self.min_gain_mm else ""
        return f"cov<{self.mm:g}mm{gain}"

    def predicted_error_mm(self, progress: Progress) -> tuple[np.ndarray, np.ndarray]:
        """(B,) η now and (B,) η after one more frame, mm (inf without a covariance)."""
        B = progress.tool_px.shape[0]
        estimate = progress.estimate
        if estimate is None or estimate.covariance_mm2 is None:
            return np.full(B, np.inf), np.full(B, np.inf)
        bias2 = np.sum(estimate.error_mm**2, axis=1)
        trace = np.trace(estimate.covariance_mm2, axis1=1, axis2=2)
        n = max(progress.iteration, 1)
        now = np.sqrt(bias2 + trace)
        later = np.sqrt(bias2 + trace * n / (n + 1))
        finite = np.isfinite(now)
        return np.where(finite, now, np.inf), np.where(finite, later, np.inf)

    def fired(self, progress: Progress) -> BoolArray:
        now, later = self.predicted_error_mm(progress)
        fired = now < self.mm
        if self.min_gain_mm > 0 and progress.estimate is not None:
            small_move = np.linalg.norm(progress.estimate.error_mm, axis=1) < self.mm
            fired |= small_move & (now - later < self.min_gain_mm)
        return np.asarray(fired, dtype=bool)
