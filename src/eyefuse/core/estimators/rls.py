"""Known motion, a filtered target and an image Jacobian refined by every correction move.

Each image row (one coordinate u or v of one camera, 2J rows) is a linear function of
the commanded tool position c near the current pose: f(c) = f + rᵀ (c − c_k). Its state
x = (f, r) (px, px/mm) is tracked by a small Kalman filter with the known move Δm as
the plant input:

    predict:  f ← f + rᵀ Δm,   r ← r,   Q = diag((½ κ ‖Δm‖²)², (κ ‖Δm‖)² I₃)
    measure:  y = f_m(k) = f + n,   n ~ N(0, σ²/w_j)   (w_j the camera's weight)

(κ, px/mm², is how fast the true local Jacobian changes along the path: the pinhole's
curvature that the affine model ignores). Every correction move is thus a measurement of
r along Δm — recursive least squares on the Jacobian, started from the test moves'
R̂ = H D⁻¹ with its covariance σ² C_r (`jacobian_prior`), so no new test moves are
needed. The goal rows b are the static target's running mean (`StaticTarget`).

The Cartesian error p = m − g follows from f − b = R p (eq. 4) by errors-in-variables
weighted least squares, iterated (IRLS) because the weights depend on p:

    ρ_row(p) = (f̂ − b̂) − r̂ᵀ p,   v_row(p) = [1, −pᵀ] P [1, −pᵀ]ᵀ + 1/(w N_row) + (½κ‖p‖²)²/σ²,
    p̂ = (Σ r̂ r̂ᵀ / v)⁻¹ Σ r̂ (f̂ − b̂) / v,    Cov(p̂) ≈ σ̂² (Σ r̂ r̂ᵀ / v)⁻¹,

over the rows of cameras with weight w > 0.

With κ = 0 this is the maximum-likelihood estimate of the affine model (the rows' (f, r)
profiled out exactly), i.e. the estimator the affine Cramér–Rao bound is written for.
P is kept in units of σ² and rescaled by the target-scatter estimate σ̂².
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...errors import ConfigError
from ..fusion import row_weights
from ..linalg3 import inv3
from .base import Estimate, Estimator, Frame
from .jacobian_prior import jacobian_prior
from .target_filter import StaticTarget

__all__ = ["KnownMotionRLS", "RLSSettings"]


@dataclass(frozen=True)
class RLSSettings:
    """Settings of `KnownMotionRLS`.

    Attributes:
        curvature_px_per_mm2: κ, px/mm² (a pinhole at distance Z whose Jacobian has
            scale ‖r‖ has second derivatives of order ‖r‖/Z: 0.7 px/mm at 2 m gives 3.5e-4).
        prior_noise_px: σ₀, the pixel noise assumed before the target scatter tells, px.
        irls_iterations: re-weightings of the errors-in-variables solve for p.
        jump_chi2: a goal image this far (χ², 2 degrees) from its running mean is an
            outlier and left out; two in a row mean the camera moved, and its rows
            start again (goal mean and tool image forgotten, Jacobian widened by
            `jump_jacobian_change`). inf switches the test off.
        jump_jacobian_change: relative change of a moved camera's Jacobian allowed for.
    """

    curvature_px_per_mm2: float = 3e-4
    prior_noise_px: float = 2.0
    irls_iterations: int = 3
    jump_chi2: float = 30.0
    jump_jacobian_change: float = 0.2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.curvature_px_per_mm2) and self.curvature_px_per_mm2 >= 0):
            raise ConfigError(
                "rls.curvature_px_per_mm2", self.curvature_px_per_mm2, "a number >= 0"
            )
        if not (np.isfinite(self.prior_noise_px) and self.prior_noise_px > 0):
            raise ConfigError("rls.prior_noise_px", self.prior_noise_px, "a pixel σ > 0")
        if not (isinstance(self.irls_iterations, int) and self.irls_iterations >= 1):
            raise ConfigError("rls.irls_iterations", self.irls_iterations, "an integer >= 1")
        if not self.jump_chi2 > 0:
            raise ConfigError("rls.jump_chi2", self.jump_chi2, "a χ² threshold > 0 (inf: off)")
        if not (np.isfinite(self.jump_jacobian_change) and self.jump_jacobian_change >= 0):
            raise ConfigError("rls.jump_jacobian_change", self.jump_jacobian_change, "a ratio >= 0")


class KnownMotionRLS(Estimator):
    """Per-row Kalman filters on (f, r) with known motion, a filtered target and EIV fusion."""

    x: np.ndarray
    """(B, 2J, 4) per image row (f px, r px/mm)."""
    P: np.ndarray
    """(B, 2J, 4, 4) covariance of x in units of σ²."""

    def __init__(self, settings: RLSSettings | None = None) -> None:
        self.settings = settings or RLSSettings()

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        self.x = np.zeros((n_runs, 2 * n_cameras, 4))
        self.P = np.zeros((n_runs, 2 * n_cameras, 4, 4))
        self.P[..., 0, 0] = 1e8  # the tool image at the first pose is not yet known
        self.target = StaticTarget(n_runs, n_cameras, self.settings.prior_noise_px)
        self.p = np.zeros((n_runs, 3))
        self._outlying = np.zeros((n_runs, n_cameras), dtype=bool)  # last goal an outlier
        self.innovation_chi2 = np.zeros((n_runs, 2 * n_cameras))
        """(B, 2J) the last frame's tool images against km-rls's prediction, χ² (1 degree
        per row; 0 where the row was not used): how well its own model holds."""

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        self._predict(moved_mm)  # the test moves, unseen by `Frame.moved_mm`
        self.target.shift(goal_shift_px)  # else the static-goal screening sees a jump
        # take the new R̂ where H changed (every run after the first test moves: H is NaN)
        changed = np.any(H != self.H, axis=(1, 2))
        R, C_r = jacobian_prior(H, D)
        self.x[..., 1:] = np.where(changed[:, None, None], R, self.x[..., 1:])
        keep = self.P.copy()
        keep[..., 1:, :] = 0.0
        keep[..., :, 1:] = 0.0
        keep[..., 1:, 1:] = self._prior_cov(C_r, D)
        self.P = np.where(changed[:, None, None, None], keep, self.P)
        super().new_test_moves(H, D, moved_mm, goal_shift_px)

    def refit_jacobian(
        self, offsets_mm: np.ndarray, tool_px: np.ndarray, valid: np.ndarray
    ) -> None:
        """R̂ from the tool's images at more poses than the test moves' four (a calibration
        tour): per image row the least-squares plane f = f̄ + rᵀ (X − X̄) through them, its
        covariance (Σ (X − X̄)(X − X̄)ᵀ)⁻¹ per σ² (inflated like the test moves' prior).
        Taken per camera where it has at least five poses spanning 3-D; else R̂ stays.

        Args:
            offsets_mm: (L, B, 3) the poses (any common origin), mm.
            tool_px: (L, B, J, 2) the tool's images there, px.
            valid: (L, B, J) seen.
        """
        w = np.where(valid & np.isfinite(tool_px).all(axis=-1), 1.0, 0.0)  # (L, B, J)
        X = np.where(np.isfinite(offsets_mm), offsets_mm, 0.0)[:, :, None, :]  # (L, B, 1, 3)
        y = np.where(w[..., None] > 0, tool_px, 0.0)
        n = w.sum(axis=0)  # (B, J)
        safe_n = np.maximum(n, 1.0)[..., None]
        Xc = X - (w[..., None] * X).sum(axis=0) / safe_n
        yc = y - (w[..., None] * y).sum(axis=0) / safe_n
        S = np.einsum("lbj,lbji,lbjk->bjik", w, Xc, Xc)  # (B, J, 3, 3)
        ev = np.linalg.eigvalsh(S)
        ok = (n >= 5) & (ev[..., 0] > 1e-6 * np.maximum(ev[..., -1], 1e-300))
        if not ok.any():
            return
        S_inv = np.linalg.inv(np.where(ok[..., None, None], S, np.eye(3)))
        cross = np.einsum("lbj,lbji,lbju->bjiu", w, Xc, yc)
        R = np.swapaxes(S_inv @ cross, -1, -2)  # (B, J, 2, 3)
        B, J = n.shape
        rows = np.repeat(ok, 2, axis=1)  # (B, 2J)
        self.x[..., 1:] = np.where(rows[..., None], R.reshape(B, 2 * J, 3), self.x[..., 1:])
        D = self.D if np.isfinite(self.D).all() else np.eye(3)
        prior = self._prior_cov(np.repeat(S_inv, 2, axis=1), D)  # (B, 2J, 3, 3)
        fresh = self.P.copy()
        fresh[..., 1:, :] = 0.0
        fresh[..., :, 1:] = 0.0
        fresh[..., 1:, 1:] = prior
        self.P = np.where(rows[..., None, None], fresh, self.P)

    def _prior_cov(self, C_r: np.ndarray, test_moves: np.ndarray) -> np.ndarray:
        """C_r inflated by the Jacobian change between the test moves' centre and here."""
        positions = np.cumsum(np.concatenate([np.zeros((3, 1)), test_moves], axis=1), axis=1)
        offset = np.linalg.norm(positions[:, -1] - positions.mean(axis=1))
        drift = (self.settings.curvature_px_per_mm2 * offset) ** 2 / self.settings.prior_noise_px**2
        return C_r + drift * np.eye(3)

    def _predict(self, move: np.ndarray) -> None:
        """Carry every row's (f, r) along the known move (B, 3) mm."""
        kappa = self.settings.curvature_px_per_mm2
        var = self.target.noise_var_px2[:, None]
        step = np.linalg.norm(move, axis=1)[:, None]
        self.x[..., 0] += np.einsum("bri,bi->br", self.x[..., 1:], move)
        F = np.broadcast_to(np.eye(4), (*self.x.shape[:2], 4, 4)).copy()
        F[..., 0, 1:] = move[:, None, :]
        self.P = F @ self.P @ np.swapaxes(F, -1, -2)
        q_r = (kappa * step) ** 2 / var
        q_f = (0.5 * kappa * step**2) ** 2 / var
        self.P[..., 0, 0] += q_f
        for i in range(1, 4):
            self.P[..., i, i] += q_r

    def update(self, frame: Frame) -> Estimate:
        B = frame.weights.shape[0]
        weights = self._screen(frame)
        self.target.add(frame.goal_px, weights)
        self._predict(frame.moved_mm)
        self.p = self.p + frame.moved_mm
        w = row_weights(weights)
        y = np.where(w > 0, frame.tool_px.reshape(B, -1), 0.0)
        Pf = self.P[..., :, 0]  # (B, 2J, 4)
        # a camera of weight w has pixel variance σ²/w (health weights are (σ_ref/σ_j)²)
        noise = 1.0 / np.maximum(w, 1e-12)
        gain = np.where(w[..., None] > 0, Pf / (Pf[..., :1] + noise[..., None]), 0.0)
        innovation = y - self.x[..., 0]
        # the tool image against its prediction, in units of the predicted variance
        # (χ², 1 degree per row used under km-rls's own model; 0 where unused)
        predicted = (Pf[..., 0] + noise) * self.target.noise_var_px2[:, None]
        self.innovation_chi2 = np.where(w > 0, innovation**2 / predicted, 0.0)
        self.x = self.x + gain * innovation[..., None]
        self.P = self.P - gain[..., :, None] * Pf[..., None, :]
        self.P = 0.5 * (self.P + np.swapaxes(self.P, -1, -2))
        return self._fuse(w)

    def _screen(self, frame: Frame) -> np.ndarray:
        """Camera weights (B, J) for this frame after the static-goal test.

        The goal must not move: a goal image beyond `jump_chi2` is an outlier (weight 0
        this frame); a second one in a row means the camera itself moved, so its goal
        mean and its rows' tool images restart and their Jacobian rows widen.
        """
        weights, moved, self._outlying = self.target.screen(
            frame.goal_px, frame.weights, self._outlying, self.settings.jump_chi2
        )
        if moved.any():
            rows = np.repeat(moved, 2, axis=1)  # (B, 2J)
            r = self.x[..., 1:]
            change = (self.settings.jump_jacobian_change * np.linalg.norm(r, axis=-1)) ** 2
            fresh = np.zeros_like(self.P)
            fresh[..., 0, 0] = 1e8
            fresh[..., 1:, 1:] = self.P[..., 1:, 1:] + (
                change / self.target.noise_var_px2[:, None]
            )[..., None, None] * np.eye(3)
            self.P = np.where(rows[..., None, None], fresh, self.P)
        return weights

    def _fuse(self, w: np.ndarray) -> Estimate:
        """Errors-in-variables solve of f − b = R p over the rows in use."""
        var = self.target.noise_var_px2
        kappa = self.settings.curvature_px_per_mm2
        r = self.x[..., 1:]
        lhs = self.x[..., 0] - self.target.stacked_mean_px
        inv_n = self.target.stacked_inverse_count
        seen = (w > 0) & np.isfinite(inv_n)
        lhs = np.where(seen, lhs, 0.0)
        inv_n = np.where(seen, inv_n, 0.0)
        p = np.where(np.isfinite(self.p), self.p, 0.0)  # restart after an undetermined frame
        for _ in range(self.settings.irls_iterations):
            a = np.concatenate([np.ones((*p.shape[:1], 1)), -p], axis=1)  # (B, 4)
            v = np.einsum("bi,brij,bj->br", a, self.P, a) + inv_n / np.maximum(w, 1e-12)
            v = v + ((0.5 * kappa * np.sum(p**2, axis=1)) ** 2 / var)[:, None]
            weight = np.where(seen, 1.0 / v, 0.0)
            A = np.einsum("br,bri,brk->bik", weight, r, r)
            c = np.einsum("br,bri,br->bi", weight, r, lhs)
            A_inv = inv3(A)  # singular (cameras lost): inf/NaN, the servo holds such runs
            p = np.einsum("bik,bk->bi", A_inv, c)
        self.p = p
        return Estimate.from_error(p.copy(), self.D, A_inv * var[:, None, None])

    @property
    def jacobian_px_per_mm(self) -> np.ndarray:
        """(B, 2J, 3) the refined image Jacobian R̂ at the current pose, px/mm."""
        return self.x[..., 1:].copy()
