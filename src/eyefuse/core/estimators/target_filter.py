"""Filtering of the static target's image over frames, and the pixel noise it reveals.

The target does not move, so every frame measures the same goal image b^j (px) with
fresh noise: after N_j frames in which camera j saw it, the mean

    b̂^j = (1/N_j) Σ_k f_g^j(k),    Var(b̂^j) = σ² / N_j   (per coordinate),

replaces the single noisy f_g^j(k) the paper's z uses. The scatter around that mean is
also the only honest estimate of the pixel noise σ that an uncalibrated system has:

    σ̂² = (S + ν₀ σ₀²) / (ν + ν₀),   S = Σ_{j,k} w_j ‖f_g^j(k) − b̂^j‖²,  ν = Σ_j 2 (N_j − 1),

the variance of a camera of weight 1 (camera weights are relative precisions σ²/σ_j²;
Welford's update; ν₀ pseudo-observations of the prior guess σ₀ keep the first frames sane).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError

__all__ = ["StaticTarget"]

FloatArray = NDArray[np.float64]


class StaticTarget:
    """Running mean of the goal image and running estimate of σ², for B runs.

    Args:
        n_runs: B.
        n_cameras: J.
        prior_noise_px: σ₀, the guess used before frames have been seen, px.
        prior_dof: ν₀, how many scalar observations that guess is worth.
    """

    def __init__(
        self, n_runs: int, n_cameras: int, prior_noise_px: float = 2.0, prior_dof: float = 2.0
    ) -> None:
        if not (np.isfinite(prior_noise_px) and prior_noise_px > 0):
            raise ConfigError("prior_noise_px", prior_noise_px, "a pixel σ > 0")
        if not prior_dof > 0:
            raise ConfigError("prior_dof", prior_dof, "a number of observations > 0")
        self.count = np.zeros((n_runs, n_cameras))
        self.mean_px = np.zeros((n_runs, n_cameras, 2))
        self._scatter = np.zeros(n_runs)
        self._dof = np.zeros(n_runs)
        self._prior = (prior_noise_px**2, prior_dof)

    def add(self, goal_px: FloatArray, weights: FloatArray) -> None:
        """Fold in one frame: goal image (B, J, 2) px where `weights` (B, J) > 0."""
        seen = weights > 0
        n = self.count + seen
        g = np.where(seen[..., None], goal_px, 0.0)
        delta = np.where(seen[..., None], g - self.mean_px, 0.0)
        self.mean_px = self.mean_px + delta / np.maximum(n, 1)[..., None]
        second = np.where(seen[..., None], g - self.mean_px, 0.0)
        # weighted by w_j: with health weights (σ_ref/σ_j)², σ̂² estimates σ_ref²
        w = np.where(seen, weights, 0.0)
        self._scatter = self._scatter + np.einsum("bj,bjc,bjc->b", w, delta, second)
        self._dof = self._dof + 2.0 * np.sum(seen & (self.count > 0), axis=1)
        self.count = n

    def surprise(self, goal_px: FloatArray, weights: FloatArray) -> FloatArray:
        """(B, J) χ² (2 degrees) of this goal image against the running mean,
        w ‖f_g − b̂‖² / (σ̂² (1 + 1/N)); 0 where the camera is unused or has < 5 frames."""
        seen = (weights > 0) & (self.count >= 5)
        d = np.where(seen[..., None], goal_px - self.mean_px, 0.0)
        scale = self.noise_var_px2[:, None] * (1.0 + 1.0 / np.maximum(self.count, 1))
        return np.asarray(np.where(seen, weights * np.sum(d**2, axis=-1) / scale, 0.0))

    def screen(
        self, goal_px: FloatArray, weights: FloatArray, outlying: NDArray[np.bool_], chi2: float
    ) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.bool_]]:
        """The static-goal test of a frame (`KnownMotionRLS`'s `jump_chi2`, docs/estimators.md).

        A goal image beyond `chi2` (χ², 2 degrees, widened by (1 + 20/ν) because σ̂ from
        ν degrees is itself uncertain: an F rather than a χ² quantile) is an outlier and
        weighs 0 this frame; a second one in a row (`outlying` (B, J): the last frame's)
        means the camera itself moved: its goal mean restarts here.

        Returns:
            The frame's camera weights (B, J), the cameras that moved (B, J) (the caller
            restarts what it keeps of them) and this frame's `outlying` for the next.
        """
        surprise = self.surprise(goal_px, weights)
        threshold = chi2 * (1.0 + 20.0 / np.maximum(self.dof, 1.0))
        outlier = surprise > threshold[:, None]
        moved = outlier & outlying
        outlying = outlier & ~moved
        if moved.any():
            self.restart(moved)
        return np.where(outlying, 0.0, weights), moved, outlying

    def shift(self, shift_px: FloatArray) -> None:
        """Move the running goal means by `shift_px` (B, J, 2) px (the goal image moved
        by a known amount: new test moves re-projected Δc); the frames seen so far and σ̂
        are kept."""
        seen = self.count > 0
        self.mean_px = self.mean_px + np.where(seen[..., None], shift_px, 0.0)

    def restart(self, cameras: NDArray[np.bool_]) -> None:
        """Forget the goal images of `cameras` (B, J) (the camera moved); σ̂ is kept."""
        self.count = np.where(cameras, 0.0, self.count)
        self.mean_px = np.where(cameras[..., None], 0.0, self.mean_px)

    @property
    def noise_var_px2(self) -> FloatArray:
        """(B,) σ̂², px² per image coordinate."""
        prior_var, prior_dof = self._prior
        return (self._scatter + prior_dof * prior_var) / (self._dof + prior_dof)

    @property
    def dof(self) -> FloatArray:
        """(B,) degrees of freedom ν behind σ̂² (without the prior's)."""
        return self._dof.copy()

    @property
    def stacked_mean_px(self) -> FloatArray:
        """(B, 2J) b̂ stacked like z (zero where a camera has never seen the target)."""
        return self.mean_px.reshape(self.mean_px.shape[0], -1)

    @property
    def stacked_inverse_count(self) -> FloatArray:
        """(B, 2J) 1/N_j per row (Var(b̂) = σ²/N_j); inf where a camera saw nothing yet."""
        inv = np.where(self.count > 0, 1.0 / np.maximum(self.count, 1), np.inf)
        return np.repeat(inv, 2, axis=1)
