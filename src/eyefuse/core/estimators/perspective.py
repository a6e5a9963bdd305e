"""The perspective mode: affine fusion until the cameras have calibrated themselves, then
the pinhole model (issue 10, docs/selfcal.md).

Frames and unknowns. All positions are in the robot's base frame relative to the pose
before the first test move (the sum of the known moves). The tool is at c_k, known; the
target at t, unknown; the goal is g = t + Δc with Δc (`Frame.goal_offset_mm`) applied in
3-D; the error is p = c_k − g.

1. Until then, and in every run or frame where the pinhole model is not usable, the
   estimate is `KnownMotionRLS`'s (the best affine estimator, `km-rls`; registered to run
   at s = 1 like `km-rls-s1`), which sees every frame either way; its R̂ is the plane
   through the tool's images at all test and calibration-tour poses
   (`KnownMotionRLS.refit_jacobian`) instead of H D⁻¹ from four.
2. Every frame adds the tool's image at c_k (and the test moves add their poses,
   `test_poses`) to `OnlineCalibration`, which calibrates each camera once its points
   determine it and refines it every frame after.
3. Pinhole mode, in a run with at least two calibrated cameras in use where km-rls's own
   model has been rejected by its innovations (`_judge_affine`: the χ² of the tool images
   it predicted, summed over its rows and frames, beyond the 1 − `consistency_p` quantile;
   where its model holds, km-rls is the better estimator; no geometry constant), or where
   a goal offset Δc ≠ 0 is given (km-rls can apply it only through R̂): the target is
   static, so the Kalman filter over the error p (state p, plant p ← p + Δm with zero
   process noise: known moves, static target) reduces to the running means b̂_j of the
   target's images (`StaticTarget`, Var σ²/(w_j N_j)) and a Gauss–Newton triangulation
   of t from them with the current calibration, every camera weighted by its noise
   plus its calibration's uncertainty there:

       t̂ = argmin Σ_j (b̂_j − π̂_j(t))ᵀ S_j⁻¹ (b̂_j − π̂_j(t)),
       S_j = σ̂²/(w_j N_j) I + G_j Σ_cal,j G_jᵀ,   Cov(p̂) = (Σ_j A_jᵀ S_j⁻¹ A_j)⁻¹

   (A_j = ∂π̂_j/∂t, G_j the model's parameter Jacobian; re-solved every frame, so a
   calibration refined by the latest frame is used for all the frames' information).
4. Cameras are judged like the health monitor does: a camera whose own points do not
   fit its calibration, or whose target image disagrees with the others' triangulation
   (χ² of the residuals beyond the 1 − `consistency_p` quantile; with three or more
   cameras the worst is left out and the rest solved again), is flagged
   (`Check.CALIBRATION` in `Estimate.flags`); with two cameras left that disagree the
   run stays affine for that frame.

The switch is logged: `Estimate.mode` (0 affine, 1 pinhole) every frame (the servo's
`IterationLog.mode`) and `switched_at` (B,) the first iteration in pinhole mode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from ...errors import ConfigError
from ..health.types import Check
from ..selfcal.online import OnlineCalibration, OnlineSettings
from .base import Estimate, Estimator, FloatArray, Frame
from .rls import KnownMotionRLS, RLSSettings
from .target_filter import StaticTarget

__all__ = ["PerspectiveSettings", "SelfCalibrating", "judge_affine"]

_CALIBRATION = np.int8(int(Check.CALIBRATION))


def judge_affine(
    affine: KnownMotionRLS, chi2_sum: FloatArray, dof_sum: FloatArray, p: float
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """km-rls's innovation test after its latest update: the χ² (B,) and degrees (B,) so
    far with this frame's added, and where they are beyond the 1 − p quantile (B,)."""
    used = affine.innovation_chi2 > 0
    chi2_sum = chi2_sum + affine.innovation_chi2.sum(axis=1)
    dof_sum = dof_sum + used.sum(axis=1)
    beyond = (chi2_sum > chi2.isf(p, np.maximum(dof_sum, 1))) & (dof_sum > 0)
    return chi2_sum, dof_sum, np.asarray(beyond)


@dataclass(frozen=True)
class PerspectiveSettings:
    """Settings of `SelfCalibrating`.

    Attributes:
        online: the self-calibration (`OnlineSettings`).
        affine: the affine estimator used before the switch (`RLSSettings`).
        consistency_p: tail probability below which the cameras' target images disagree.
        iterations: Gauss–Newton steps of the triangulation per frame.
        prior_noise_px: σ₀ before the target's scatter tells, px.
    """

    online: OnlineSettings = field(default_factory=OnlineSettings)
    affine: RLSSettings = field(default_factory=RLSSettings)
    consistency_p: float = 1e-4
    iterations: int = 3
    prior_noise_px: float = 2.0

    def __post_init__(self) -> None:
        if not 0 < self.consistency_p < 1:
            raise ConfigError("perspective.consistency_p", self.consistency_p, "0 < p < 1")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ConfigError("perspective.iterations", self.iterations, "an integer >= 1")
        if not (np.isfinite(self.prior_noise_px) and self.prior_noise_px > 0):
            raise ConfigError("perspective.prior_noise_px", self.prior_noise_px, "a σ > 0 px")


class SelfCalibrating(Estimator):
    """Affine (`km-rls`) until the cameras are calibrated, then the pinhole model."""

    def __init__(self, settings: PerspectiveSettings | None = None) -> None:
        self.settings = settings or PerspectiveSettings()

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        B, J = n_runs, n_cameras
        self.affine = KnownMotionRLS(self.settings.affine)
        self.affine.reset(B, J)
        self.calibration = OnlineCalibration(B, J, self.settings.online)
        self.target = StaticTarget(B, J, self.settings.prior_noise_px)
        self.c = np.zeros((B, 3))  # the tool, relative to the pose before the test moves
        self.t = np.full((B, 3), np.nan)  # the target, same frame
        self.switched_at = np.full(B, -1, dtype=np.int64)
        self.affine_chi2 = np.zeros(B)  # Σ of km-rls's innovation χ² over its rows and frames
        self.affine_dof = np.zeros(B)  # their degrees of freedom (rows used)
        self.affine_rejected = np.zeros(B, dtype=bool)  # km-rls's own model failed its test
        self._frames = 0
        self._origin_set = False

    def new_test_moves(
        self, H: FloatArray, D: FloatArray, moved_mm: FloatArray, goal_shift_px: FloatArray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self.affine.new_test_moves(H, D, moved_mm, goal_shift_px)
        self.c = self.c + moved_mm  # the raw target images do not shift: Δc is in 3-D

    def test_poses(
        self, offsets_mm: FloatArray, tool_px: FloatArray, valid: NDArray[np.bool_]
    ) -> None:
        if not self._origin_set and len(offsets_mm):
            self.c = -offsets_mm[0]  # the first pose of the first test moves is the origin
            self._origin_set = True
        for offset, px, seen in zip(offsets_mm, tool_px, valid, strict=True):
            self.calibration.add(self.c + offset, px, np.asarray(seen, dtype=float))
        if len(offsets_mm) > 4:  # more than the test moves' poses: a better R̂ for km-rls
            self.affine.refit_jacobian(offsets_mm, tool_px, valid)

    def update(self, frame: Frame) -> Estimate:
        weights = np.where(np.isfinite(frame.tool_px).all(axis=-1), frame.weights, 0.0)
        self.c = self.c + frame.moved_mm
        self.calibration.add(self.c, frame.tool_px, weights)
        target_px = frame.goal_px if frame.target_px is None else frame.target_px
        offset = np.zeros(3) if frame.goal_offset_mm is None else np.asarray(frame.goal_offset_mm)
        seen_target = (frame.weights > 0) & np.isfinite(target_px).all(axis=-1)
        self.target.add(np.where(seen_target[..., None], target_px, 0.0),
                        np.where(seen_target, frame.weights, 0.0))  # fmt: skip
        affine = self.affine.update(frame)
        self._judge_affine()
        sigma = np.sqrt(self.target.noise_var_px2)
        self.calibration.update(sigma)
        use = self.calibration.determined & seen_target & (self.target.count > 0)
        flags = np.where(self.calibration.inconsistent, _CALIBRATION, np.int8(0)).astype(np.int8)
        guess = self.c - affine.error_mm - offset  # where the affine estimate puts t
        t, cov, ok, disagree = self._triangulate(use, frame.weights, sigma, guess)
        flags |= np.where(disagree, _CALIBRATION, np.int8(0)).astype(np.int8)
        p = self.c - t - offset
        # km-rls can apply a goal offset only through R̂ (its error grows with ‖Δc‖ and R̂'s
        # error, which its innovations do not test); the pinhole applies it in 3-D
        ok = ok & (self.affine_rejected | bool(np.any(offset != 0.0)))
        mode = ok.astype(np.int8)
        newly = ok & (self.switched_at < 0)
        self.switched_at[newly] = self._frames
        self._frames += 1
        error = np.where(ok[:, None], p, affine.error_mm)
        if affine.covariance_mm2 is None:
            covariance = cov
        else:
            covariance = np.where(ok[:, None, None], cov, affine.covariance_mm2)
        est = Estimate.from_error(error, self.D, covariance)
        return Estimate(est.xi, est.error_mm, est.covariance_mm2, mode, flags)

    def _judge_affine(self) -> None:
        """Test km-rls's own model against its innovations: the tool images it predicted
        (f + rᵀ Δm, with its covariance, its curvature allowance included) against the
        ones seen, χ² summed over its rows and frames; beyond the 1 − `consistency_p`
        quantile the affine model is rejected for the run (and stays so)."""
        self.affine_chi2, self.affine_dof, beyond = judge_affine(
            self.affine, self.affine_chi2, self.affine_dof, self.settings.consistency_p
        )
        self.affine_rejected |= beyond

    def _triangulate(
        self, use: np.ndarray, weights: FloatArray, sigma: FloatArray, guess: FloatArray
    ) -> tuple[FloatArray, FloatArray, np.ndarray, np.ndarray]:
        """t̂ (B, 3), Cov (B, 3, 3), usable (B,), cameras that disagree (B, J).

        Starts from the last t̂ where there is one, else from `guess` (B, 3) (the affine
        estimate's target); a camera is used only where its calibration predicts the
        target's image within `max_prediction_ratio` σ̂ at the start."""
        B, J = use.shape
        disagree = np.zeros((B, J), dtype=bool)
        cov = np.full((B, 3, 3), np.nan)
        b = self.target.mean_px
        t = np.where(np.isfinite(self.t).all(axis=1)[:, None], self.t, guess)
        t = np.where(np.isfinite(t), t, 0.0)
        _, _, S_cal = self.calibration.predict(t)
        spread_px = np.sqrt(np.max(np.linalg.eigvalsh(np.nan_to_num(S_cal, nan=np.inf)), -1))
        limit = self.settings.online.calibration.max_prediction_ratio * sigma[:, None]
        use = use & (spread_px <= limit)
        for _ in range(J):  # at most one camera left out per pass
            candidates = use.sum(axis=1) >= 2
            if not candidates.any():
                break
            t, info, chi2_j, r_total = self._solve(t, use, weights, sigma, b)
            dof = np.maximum(2 * use.sum(axis=1) - 3, 1)
            bad = candidates & (r_total > chi2.isf(self.settings.consistency_p, dof))
            drop = bad & (use.sum(axis=1) >= 3)
            if not drop.any():
                break
            worst = np.argmax(np.where(use, chi2_j, -np.inf), axis=1)
            rows = np.flatnonzero(drop)
            use[rows, worst[rows]] = False
            disagree[rows, worst[rows]] = True
        if not (use.sum(axis=1) >= 2).any():
            return t, cov, np.zeros(B, dtype=bool), disagree
        t, info, chi2_j, r_total = self._solve(t, use, weights, sigma, b)
        dof = np.maximum(2 * use.sum(axis=1) - 3, 1)
        consistent = r_total <= chi2.isf(self.settings.consistency_p, dof)
        two_disagree = (use.sum(axis=1) == 2) & ~consistent
        disagree |= two_disagree[:, None] & use
        ev = np.linalg.eigvalsh(info)
        conditioned = (ev[:, 0] > 1e-9 * np.maximum(ev[:, -1], 1e-300)) & np.isfinite(ev).all(1)
        ok = (use.sum(axis=1) >= 2) & consistent & conditioned & np.isfinite(t).all(axis=1)
        safe = np.where(ok[:, None, None], info, np.eye(3))
        cov = np.where(ok[:, None, None], np.linalg.inv(safe), np.nan)
        self.t = np.where(ok[:, None], t, self.t)
        return np.where(ok[:, None], t, np.nan), cov, ok, disagree

    def _solve(
        self, t: FloatArray, use: np.ndarray, weights: FloatArray, sigma: FloatArray,
        b: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:  # fmt: skip
        """Gauss–Newton on t: t (B, 3), information (B, 3, 3) mm⁻², per-camera χ² (B, J)
        and their sum (B,), at the solution."""
        count = np.maximum(self.target.count, 1)
        wj = np.where(use, np.maximum(weights, 1e-12), 1.0)
        noise = (sigma[:, None] ** 2 / (wj * count))[..., None, None] * np.eye(2)
        t = np.where(np.isfinite(t), t, 0.0)
        for step in range(self.settings.iterations + 1):
            px, A, S_cal = self.calibration.predict(t)
            S = noise + np.where(np.isfinite(S_cal), S_cal, 0.0)
            S = np.where(use[..., None, None], S, np.eye(2))
            W = np.linalg.inv(S) * use[..., None, None]
            r = np.where(use[..., None], b - px, 0.0)
            r = np.where(np.isfinite(r), r, 0.0)
            A = np.where(use[..., None, None] & np.isfinite(A), A, 0.0)
            info = np.einsum("bjui,bjuv,bjvk->bik", A, W, A)
            if step == self.settings.iterations:
                break
            g = np.einsum("bjui,bjuv,bjv->bi", A, W, r)
            safe = info + 1e-12 * np.eye(3) * np.trace(info, axis1=1, axis2=2)[:, None, None]
            ok = np.isfinite(safe).all(axis=(1, 2)) & (np.trace(safe, axis1=1, axis2=2) > 0)
            delta = np.zeros_like(t)
            if ok.any():
                delta[ok] = np.linalg.solve(safe[ok], g[ok][..., None])[..., 0]
            t = t + delta
        chi2_j = np.einsum("bju,bjuv,bjv->bj", r, W, r)
        return t, info, chi2_j, chi2_j.sum(axis=1)
