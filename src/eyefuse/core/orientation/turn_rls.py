"""`km-rls-turn`: known turns, a filtered target, and each contrast row linear in the tool's
rotation matrix, carried exactly by every known turn (the orientation stage's estimator).

Why not `km-rls` with a curvature κ: a contrast is the image of one 3D vector of the mark,
and under a parallel projection (eq. 2) contrast row ρ (coordinate u of contrast i in
camera j) is

    c_ρ = a_ρᵀ R v_i = q_ρᵀ v_i = tr(M_ρ),    q_ρ = Rᵀ a_ρ,   M_ρ = q_ρ v_iᵀ (3 × 3),

a_ρ the camera's row (px/mm), R the tool's orientation, v_i the contrast of the mark's
layout in the tool frame (both unknown to an uncalibrated method). A known body turn Δ
(R ← R Δ) maps q ← Δᵀ q, hence exactly

    M ← Δᵀ M   (linear in M: a Kalman prediction with no plant noise),

and the target's contrast is c*_ρ = a_ρᵀ R_g v_i = ⟨E, M_ρ⟩ (Frobenius) with E = Rᵀ R_g the
turn that puts the tool's frame on the target's. `km-rls`'s affine model in the rotation
vector is the first order of this (its f = tr M, its Jacobian row the antisymmetric part
of M); the symmetric traceless part of M (5 numbers per row) is the curvature it can only
forget (κ), and here it is estimated. Measured (docs/orientation.md, the study's 1000
runs, σ = √5 px): 1.16× (J = 2) and 1.17× (J = 3) the calibrated bound after 50 turns
against `km-rls`'s 1.25× and 1.26×; `km-rls` comes near its affine bound (1.03-1.05×) only
in a world whose contrasts are affine in the turn. Not everywhere better: with nine
unknowns a row, four test poses and a zero-mean curvature prior, its first Jacobians
are poorer than `km-rls`'s when the test poses are noisy relative to the turn (5°-10°
test turns at σ = √5 px, or σ = 4.5 px), and there it ends worse and diverges more often.

Per row a 9-state Kalman filter tracks vec(M) at the current orientation (covariance in
units of σ², as `KnownMotionRLS`):

- prior (after every set of test moves, `test_poses`): the images c̄_l at the L test
  poses measure ⟨Δ_l, M⟩ with Δ_l the known turn from where the test moves ended back to
  pose l (composed from the robot's reports, one frame's noise σ² each: conservative,
  the poses average `frames_per_pose` frames); the trace and antisymmetric parts start
  uninformative, the symmetric traceless part S with zero mean and the variance that
  M = q vᵀ implies: ‖S‖² = ‖A‖² + ⅔ c² (A the antisymmetric part, c = tr M, from a first
  fit with S = 0), spread over its 5 dimensions;
- predict: M ← Δᵀ M with the commanded turn Δ (`Frame.moved_mm`, a rotation vector in the
  tool frame, degrees);
- measure: y = c_ρ(k) = tr M + n, n ~ N(0, σ²/w_j).

The goal rows are the static target's running mean b̂ (`StaticTarget`, with its
static-goal screen: a wrong match is left out, a bumped camera's rows restart). E
follows by Gauss–Newton on the rotation, E ← E exp([δ]×), minimising

    Σ_ρ w_ρ (b̂_ρ − ⟨E, M̂_ρ⟩)² / v_ρ,   v_ρ = vec(E)ᵀ P_ρ vec(E) + 1/N_ρ,

(errors in variables, as `km-rls`), from the last estimate carried by the turn made. The
error reported is −log(E) (degrees, tool frame: the servo turns by s·log E) with the
covariance σ̂² (Σ g gᵀ/v)⁻¹. Under a pinhole the contrasts are linear in M only to first
order in mark size over distance (100 mm at 2.2 m); measured, the same runs with exact
parallel cameras end within sampling error of the pinhole's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ..estimators.base import Estimate, Estimator, Frame
from ..estimators.target_filter import StaticTarget
from ..fusion import row_weights
from ..linalg3 import inv3
from .views import relative_turn_deg, skew, turn_matrix

__all__ = ["TurnRLS", "TurnRLSSettings"]

FloatArray = NDArray[np.float64]

_TRACE = np.eye(3).ravel()  # tr M = ⟨I, M⟩
_SWAP = np.eye(9)[[3 * b + a for a in range(3) for b in range(3)]]  # vec(M) -> vec(Mᵀ)
_SYMMETRIC_TRACELESS = 0.5 * (np.eye(9) + _SWAP) - np.outer(_TRACE, _TRACE) / 3.0
_UNKNOWN = 1e8  # the prior variance of what nothing has measured yet, σ² units
_GENERATORS = skew(np.eye(3))  # [e_k]×


@dataclass(frozen=True)
class TurnRLSSettings:
    """Settings of `TurnRLS`.

    Attributes:
        prior_noise_px: σ₀, the pixel noise assumed before the target scatter tells, px.
        iterations: Gauss–Newton steps on E per frame (from the last estimate).
        max_step_deg: the largest Gauss–Newton step, deg (far from the goal the first
            steps of a fresh estimate are cut to it).
        jump_chi2: the static-goal screen's threshold (`StaticTarget.screen`).
        jump_change: relative change of a moved camera's M allowed for.
    """

    prior_noise_px: float = 2.0
    iterations: int = 5
    max_step_deg: float = 30.0
    jump_chi2: float = 30.0
    jump_change: float = 0.2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.prior_noise_px) and self.prior_noise_px > 0):
            raise ConfigError("turn_rls.prior_noise_px", self.prior_noise_px, "a pixel σ > 0")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ConfigError("turn_rls.iterations", self.iterations, "an integer >= 1")
        if not (np.isfinite(self.max_step_deg) and 0 < self.max_step_deg <= 90):
            raise ConfigError("turn_rls.max_step_deg", self.max_step_deg, "a turn in (0, 90]")
        if not self.jump_chi2 > 0:
            raise ConfigError("turn_rls.jump_chi2", self.jump_chi2, "a χ² threshold > 0")
        if not (np.isfinite(self.jump_change) and self.jump_change >= 0):
            raise ConfigError("turn_rls.jump_change", self.jump_change, "a ratio >= 0")


def _carry(turn: FloatArray) -> FloatArray:
    """(B, 3, 3) turns Δ -> (B, 9, 9) F with vec(Δᵀ M) = F vec(M) (row-major vec)."""
    return np.einsum("bca,ij->baicj", turn, np.eye(3)).reshape(-1, 9, 9)


class TurnRLS(Estimator):
    """Per-row 9-state filters on M with known turns, a filtered target, and a
    Gauss–Newton fusion on the rotation (the module docstring)."""

    m: FloatArray
    """(B, 2M, 9) vec(M) per contrast row at the current orientation, px."""
    P: FloatArray
    """(B, 2M, 9, 9) covariance of m in units of σ²."""

    def __init__(self, settings: TurnRLSSettings | None = None) -> None:
        self.settings = settings or TurnRLSSettings()

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        rows = 2 * n_cameras
        self.m = np.zeros((n_runs, rows, 9))
        self.P = np.broadcast_to(_UNKNOWN * np.eye(9), (n_runs, rows, 9, 9)).copy()
        self.target = StaticTarget(n_runs, n_cameras, self.settings.prior_noise_px)
        self.E = np.broadcast_to(np.eye(3), (n_runs, 3, 3)).copy()
        self._outlying = np.zeros((n_runs, n_cameras), dtype=bool)

    def new_test_moves(
        self, H: FloatArray, D: FloatArray, moved_mm: FloatArray, goal_shift_px: FloatArray
    ) -> None:
        # the state of the runs that made test moves is made anew from their poses
        # (`test_poses`); the others made none and moved by nothing
        self.target.shift(goal_shift_px)
        super().new_test_moves(H, D, moved_mm, goal_shift_px)

    def test_poses(
        self, offsets_mm: FloatArray, tool_px: FloatArray, valid: NDArray[np.bool_]
    ) -> None:
        L, B = offsets_mm.shape[:2]
        made = np.any(valid, axis=(0, 2))  # (B,) runs that made these test moves
        if L == 0 or not made.any():
            return
        # Δ_l = R_lastᵀ R_l: pose l + 1 is pose l turned by the step between them
        back = [np.broadcast_to(np.eye(3), (B, 3, 3))]
        for pose in range(L - 2, -1, -1):
            step = offsets_mm[pose + 1] - offsets_mm[pose]
            back.insert(0, back[0] @ np.swapaxes(turn_matrix(step), 1, 2))
        regressors = np.stack([t.reshape(B, 9) for t in back], axis=1)  # (B, L, 9)
        seen = np.repeat(valid, 2, axis=-1).transpose(1, 0, 2)
        y = np.where(seen, tool_px.reshape(L, B, -1).transpose(1, 0, 2), 0.0)  # (B, L, 2M)
        flat = np.eye(9) - _SYMMETRIC_TRACELESS
        m, P = self._fit(regressors, y, seen, _UNKNOWN * flat)  # S = 0: sizes S's prior
        M = m.reshape(*m.shape[:2], 3, 3)
        antisymmetric = 0.5 * (M - np.swapaxes(M, -1, -2))
        c = np.trace(M, axis1=-2, axis2=-1)
        var = self.target.noise_var_px2[:, None]
        s2 = (np.sum(antisymmetric**2, axis=(-2, -1)) + 2.0 * c**2 / 3.0) / 5.0 / var
        prior = _UNKNOWN * flat + s2[..., None, None] * _SYMMETRIC_TRACELESS
        m, P = self._fit(regressors, y, seen, prior)
        self.m = np.where(made[:, None, None], m, self.m)
        self.P = np.where(made[:, None, None, None], P, self.P)
        self.E = np.where(made[:, None, None], np.eye(3), self.E)

    @staticmethod
    def _fit(
        regressors: FloatArray, y: FloatArray, seen: NDArray[np.bool_], prior: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Kalman updates of a zero-mean prior (B, 2M, 9, 9) or (9, 9) by y_l = ⟨Δ_l, M⟩."""
        B, L, rows = y.shape
        m = np.zeros((B, rows, 9))
        P = np.broadcast_to(prior, (B, rows, 9, 9)).copy()
        for pose in range(L):
            h = regressors[:, pose]  # (B, 9)
            Ph = np.einsum("brij,bj->bri", P, h)
            gain = Ph / (np.einsum("bi,bri->br", h, Ph) + 1.0)[..., None]
            gain = np.where(seen[:, pose, :, None], gain, 0.0)
            m = m + gain * (y[:, pose] - np.einsum("bi,bri->br", h, m))[..., None]
            P = P - gain[..., :, None] * Ph[..., None, :]
        return m, 0.5 * (P + np.swapaxes(P, -1, -2))

    def _predict(self, turn_deg: FloatArray) -> None:
        """Carry every row's M (and E) along the known turn (B, 3), tool frame, deg."""
        turn = turn_matrix(turn_deg)
        F = _carry(turn)
        self.m = np.einsum("bij,brj->bri", F, self.m)
        self.P = np.einsum("bij,brjk,blk->bril", F, self.P, F)
        self.E = np.swapaxes(turn, 1, 2) @ self.E

    def update(self, frame: Frame) -> Estimate:
        B = frame.weights.shape[0]
        weights, moved, self._outlying = self.target.screen(
            frame.goal_px, frame.weights, self._outlying, self.settings.jump_chi2
        )
        if moved.any():  # the camera moved: its rows' images forgotten, M widened
            rows = np.repeat(moved, 2, axis=1)
            change = (self.settings.jump_change * np.linalg.norm(self.m, axis=-1)) ** 2
            change = change / self.target.noise_var_px2[:, None]
            wider = self.P + change[..., None, None] * np.eye(9)
            wider = wider + _UNKNOWN * np.outer(_TRACE, _TRACE) / 3.0
            self.P = np.where(rows[..., None, None], wider, self.P)
        self.target.add(frame.goal_px, weights)
        self._predict(frame.moved_mm)
        w = row_weights(weights)
        y = np.where(w > 0, frame.tool_px.reshape(B, -1), 0.0)
        Ph = self.P @ _TRACE  # (B, 2M, 9)
        noise = 1.0 / np.maximum(w, 1e-12)
        gain = np.where(w[..., None] > 0, Ph / (Ph @ _TRACE + noise)[..., None], 0.0)
        self.m = self.m + gain * (y - self.m @ _TRACE)[..., None]
        self.P = self.P - gain[..., :, None] * Ph[..., None, :]
        self.P = 0.5 * (self.P + np.swapaxes(self.P, -1, -2))
        return self._fuse(w)

    def _fuse(self, w: FloatArray) -> Estimate:
        """Gauss–Newton on E over the rows in use (the module docstring)."""
        var = self.target.noise_var_px2
        goal = self.target.stacked_mean_px
        inv_n = self.target.stacked_inverse_count
        seen = (w > 0) & np.isfinite(inv_n)
        goal = np.where(seen, goal, 0.0)
        inv_n = np.where(seen, inv_n, 0.0)
        M = self.m.reshape(*self.m.shape[:2], 3, 3)
        E = np.where(np.isfinite(self.E), self.E, np.eye(3))  # after a lost frame
        cap = np.deg2rad(self.settings.max_step_deg)
        for _ in range(self.settings.iterations):
            e = E.reshape(-1, 9)
            v = np.einsum("bi,brij,bj->br", e, self.P, e) + inv_n / np.maximum(w, 1e-12)
            weight = np.where(seen, 1.0 / v, 0.0)
            residual = goal - np.einsum("bij,brij->br", E, M)
            g = np.einsum("bij,kjl,bril->brk", E, _GENERATORS, M)  # ∂⟨E exp[δ]×, M⟩/∂δ
            A_inv = inv3(np.einsum("br,bri,brk->bik", weight, g, g))  # singular: inf/NaN
            delta = np.einsum("bik,br,brk,br->bi", A_inv, weight, g, residual)
            delta = np.where(np.isfinite(delta), delta, 0.0)
            size = np.linalg.norm(delta, axis=1, keepdims=True)
            delta = delta * np.minimum(1.0, cap / np.maximum(size, 1e-300))
            E = E @ turn_matrix(np.rad2deg(delta))
        self.E = E
        determined = np.all(np.isfinite(A_inv), axis=(1, 2))
        error = -relative_turn_deg(np.broadcast_to(np.eye(3), E.shape), E)
        error = np.where(determined[:, None], error, np.nan)  # the servo holds such runs
        cov = A_inv * (var * np.rad2deg(1.0) ** 2)[:, None, None]
        return Estimate.from_error(error, self.D, cov)
