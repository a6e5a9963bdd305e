"""The paper's Kalman filter, eq. (10)-(11): a random-walk state ξ.

    ξ(k+1) = ξ(k) + v,   v ~ N(0, Q)
    z(k)   = H ξ(k) + w, w ~ N(0, R)

Written in information form, so that camera weights (R_j = σ_R² / w_j, w_j = 0 drops the
camera) and the limit R → 0 (which the paper notes turns the filter into least squares)
need no special case:

    P⁻ = P + Q,   P⁺ = (P⁻⁻¹ + Hᵀ W H / σ_R²)⁻¹,   ξ⁺ = ξ + P⁺ Hᵀ W (z - H ξ) / σ_R².
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ..fusion import NormalMatrix
from ..lastaxis import all_last
from ..linalg3 import inv3
from .base import Estimate, Estimator, Frame

__all__ = ["KalmanFilter", "KalmanSettings"]


@dataclass(frozen=True)
class KalmanSettings:
    """Diagonal covariances of eq. (11) and the initial state.

    Attributes:
        p0: σ²_P(0|0), initial state variance (dimensionless, ξ is).
        q: σ²_Q, plant noise variance per iteration.
        r: σ²_R, measurement noise variance, px².
        xi0: ξ(0|0).
    """

    p0: float = 0.1
    q: float = 0.01
    r: float = 5.0
    xi0: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        for key in ("p0", "q", "r"):
            value = getattr(self, key)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"kalman.{key}", value, "a finite variance > 0")
        if len(self.xi0) != 3 or not np.all(np.isfinite(self.xi0)):
            raise ConfigError("kalman.xi0", self.xi0, "three finite numbers")


class KalmanFilter(Estimator):
    """The paper's Kalman filter over ξ with P0, Q, R diagonal (eq. 10-11)."""

    def __init__(self, settings: KalmanSettings | None = None) -> None:
        self.settings = settings or KalmanSettings()

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        s = self.settings
        self.xi = np.tile(np.asarray(s.xi0, dtype=float), (n_runs, 1))
        self.P = np.tile(np.eye(3) * s.p0, (n_runs, 1, 1))
        self._normal = NormalMatrix()
        self._Q = np.eye(3) * s.q
        # runs whose P did not change last update, with the same A = HᵀWH since
        self._settled = np.zeros(n_runs, dtype=bool)
        self._cov_mm2: np.ndarray | None = None  # D P Dᵀ of the current P

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self._normal.new_jacobian(H)
        self._cov_mm2 = None  # P and D P Dᵀ are made anew for every run

    def update(self, frame: Frame) -> Estimate:
        s = self.settings
        innovation = frame.z - np.einsum("bri,bi->br", self.H, self.xi)
        A, b, changed = self._normal(innovation, frame.weights)
        P, redone = self._covariance(A, changed)
        self.xi = self.xi + np.einsum("bik,bk->bi", P, b) / s.r
        D = self.D
        if redone is None or redone.any() or self._cov_mm2 is None:
            self._cov_mm2 = _rows(lambda P_: D @ P_ @ D.T, P, redone, self._cov_mm2)
        self.P = P
        return Estimate.from_xi(self.xi, D, self._cov_mm2)

    def _covariance(
        self, A: np.ndarray, changed: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The new P (B, 3, 3) from the old one and A = HᵀWH, and the runs it was
        computed for (None: all).

        P's update does not depend on the measurements: with the same A it reaches a
        fixed point (to the last bit) after a few dozen iterations in most runs. Runs
        whose P did not change last time, with the same A since (`changed` (B,) False),
        keep it; the others are updated, each exactly as in a full update.
        """
        todo = ~self._settled | changed
        if todo.all():
            P, redone = self._posterior(self.P, A), None
        elif todo.any():
            P, redone = _rows(lambda P_: self._posterior(P_, A[todo]), self.P, todo, self.P), todo
        else:
            return self.P, todo
        self._settled = all_last((P == self.P).reshape(P.shape[0], 9))
        return P, redone

    def _posterior(self, P: np.ndarray, A: np.ndarray) -> np.ndarray:
        """P⁺ = ((P + Q)⁻¹ + A / σ_R²)⁻¹, symmetrised, for (n, 3, 3) P and A."""
        info = inv3(P + self._Q) + A / self.settings.r
        P = inv3(info)
        return np.asarray(0.5 * (P + np.swapaxes(P, 1, 2)), dtype=float)


def _rows(
    f: Callable[[np.ndarray], np.ndarray],
    x: np.ndarray,
    rows: np.ndarray | None,
    previous: np.ndarray | None,
) -> np.ndarray:
    """f(x) for a (B, ...) array x, computed for `rows` (B,) only (None: all rows) and
    the other rows taken from `previous` = an earlier f(x).

    The rows are handed to f in x's memory layout, so that every row comes out to the
    last bit as in f(x) (numpy's small matrix products round differently with other
    strides).
    """
    if rows is None or rows.all() or previous is None:
        return f(x)
    out = previous.copy(order="K")
    if rows.any():
        part = np.empty_like(x[: int(rows.sum())])
        part[...] = x[rows]
        out[rows] = f(part)
    return out
