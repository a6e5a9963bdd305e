"""Baseline: the calibrated oracle, triangulation with the TRUE cameras.

Position-based servoing with perfect calibration: every frame, the tool and goal images
are triangulated with the simulator's true pinhole cameras (linear DLT start, then
Gauss–Newton on the reprojection error), giving X̂ (B, 3) mm with information
Λ = Σ_j w_j A_jᵀ A_j / σ² (A_j = ∂π_j/∂X, px/mm). With `accumulate` (the default) the
oracle also uses that the target is static and the robot's moves are known, which makes
it the maximum-likelihood estimate whose limit is the calibrated Cramér–Rao bound:

    ô = Λ_o⁻¹ Σ_k Λ_m(k) (X̂_m(k) − c_k),   ĝ = Λ_g⁻¹ Σ_k Λ_g(k) X̂_g(k),   p̂ = ô + c_n − ĝ.

Without it, p̂ = X̂_m − X̂_g of the current frame (classic PBVS). It needs cameras
without lens distortion (k1 = 0). The only controller in eyefuse that sees true cameras.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..core.estimators.base import Estimate, Estimator, Frame
from ..core.estimators.target_filter import StaticTarget
from ..errors import ConfigError
from ..sim.camera import PinholeCamera

__all__ = ["CalibratedTriangulation", "CameraRig", "triangulate"]


_RIDGE = 1e-9
"""px²/mm² added to normal matrices: runs seen by fewer than two cameras stay solvable
(the unobserved direction simply does not move)."""


class CameraRig:
    """The J true cameras as stacked arrays."""

    def __init__(self, cameras: Sequence[PinholeCamera]) -> None:
        if any(c.k1 for c in cameras):
            raise ConfigError("camera.k1", [c.k1 for c in cameras], "0 for the calibrated oracle")
        self.R = np.stack([np.asarray(c.rotation, float) for c in cameras])  # (J, 3, 3)
        self.C = np.stack([np.asarray(c.centre_mm, float) for c in cameras])  # (J, 3)
        self.f = np.array([c.focal_px for c in cameras])  # (J,)
        self.pp = np.array([c.principal_px for c in cameras], float)  # (J, 2)

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Images (B, J, 2) px of points X (B, 3) and Jacobians (B, J, 2, 3) px/mm."""
        pc = np.einsum("jik,bjk->bji", self.R, X[:, None, :] - self.C[None])
        z = pc[..., 2:3]
        xy = pc[..., :2] / z
        px = self.f[None, :, None] * xy + self.pp[None]
        dn = np.zeros((*pc.shape[:2], 2, 3))
        dn[..., 0, 0] = dn[..., 1, 1] = 1.0
        dn[..., :, 2] = -xy
        A = (self.f[None, :, None, None] / z[..., None]) * dn @ self.R[None]
        return px, A


def triangulate(
    rig: CameraRig,
    points_px: np.ndarray,
    weights: np.ndarray,
    iterations: int = 3,
    start_mm: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Points (B, 3) mm seen at `points_px` (B, J, 2) by the cameras with weights (B, J).

    Gauss–Newton starts from `start_mm` (B, 3) where given (a prediction), else from the
    linear (DLT) solution.

    Returns:
        X̂ (B, 3) mm and Σ_j w_j A_jᵀ A_j (B, 3, 3) px²/mm² at X̂.
    """
    w = np.where(weights > 0, weights, 0.0)
    uv = np.where(w[..., None] > 0, points_px, 0.0)
    X = _linear(rig, uv, w) if start_mm is None else np.array(start_mm, dtype=float)
    for _ in range(iterations):
        px, A = rig.project(X)
        Aw = A * w[..., None, None]
        N = np.einsum("bjui,bjuk->bik", Aw, A) + _RIDGE * np.eye(3)
        g = np.einsum("bjui,bju->bi", Aw, uv - px)
        X = X + _solve(N, g)
    _, A = rig.project(X)
    return X, np.einsum("bjui,bjuk->bik", A * w[..., None, None], A)


def _solve(N: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(B, 3) N⁻¹ g per run; zero where N or g is not finite, least squares where N is
    singular (a camera with zero weight, a point behind one): never an exception."""
    ok = np.all(np.isfinite(N), axis=(1, 2)) & np.all(np.isfinite(g), axis=1)
    step = np.zeros(g.shape)
    if ok.any():
        try:
            step[ok] = np.linalg.solve(N[ok], g[ok][..., None])[..., 0]
        except np.linalg.LinAlgError:
            step[ok] = (np.linalg.pinv(N[ok]) @ g[ok][..., None])[..., 0]
    return step


def _linear(rig: CameraRig, uv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """DLT triangulation (B, 3) mm: the null vector of the stacked x P₃ − P₁, y P₃ − P₂.

    Conditioned as Hartley advises: normalised image coordinates x = (u − u₀)/f and
    world coordinates in units of the mean camera distance, so that all four columns of
    P = [R | −R C] are of order one (unscaled, a noisy frame can give a wild solution).
    """
    B, J = w.shape
    scale = float(np.mean(np.linalg.norm(rig.C, axis=1))) or 1.0
    xy = (uv - rig.pp[None]) / rig.f[None, :, None]
    Rt = np.concatenate([rig.R, -np.einsum("jik,jk->ji", rig.R, rig.C / scale)[..., None]], axis=2)
    rows = xy[..., None] * Rt[None, :, 2:3, :] - Rt[None, :, :2, :]  # (B, J, 2, 4)
    rows = rows / (np.linalg.norm(rows, axis=-1, keepdims=True) + 1e-300) * w[..., None, None]
    _, _, vt = np.linalg.svd(rows.reshape(B, 2 * J, 4))
    h = vt[:, -1]
    return np.asarray(scale * h[:, :3] / h[:, 3:4], dtype=float)


class CalibratedTriangulation(Estimator):
    """Calibrated oracle: position-based servoing with the true cameras.

    Args:
        cameras: the world's true cameras, in the world's order.
        accumulate: fuse all frames using the static target and the known moves.
        prior_noise_px: σ₀ for the covariance before the target scatter tells, px.
    """

    def __init__(
        self, cameras: Sequence[PinholeCamera], accumulate: bool = True, prior_noise_px: float = 2.0
    ) -> None:
        self.rig = CameraRig(cameras)
        self.accumulate = accumulate
        self.prior_noise_px = prior_noise_px

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        B = n_runs
        self.c = np.zeros((B, 3))  # commanded moves since the first frame, mm
        self.info_o = np.zeros((B, 3, 3))
        self.eta_o = np.zeros((B, 3))
        self.info_g = np.zeros((B, 3, 3))
        self.eta_g = np.zeros((B, 3))
        self.target = StaticTarget(B, n_cameras, self.prior_noise_px)
        self._tool_mm: np.ndarray | None = None  # last estimates: the next Gauss-Newton start
        self._goal_mm: np.ndarray | None = None

    def new_test_moves(
        self, H: np.ndarray, D: np.ndarray, moved_mm: np.ndarray, goal_shift_px: np.ndarray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        # the test moves as made (one flipped to fit the box went the other way)
        self.c = self.c + moved_mm
        self.target.shift(goal_shift_px)
        if self._tool_mm is not None:
            self._tool_mm = self._tool_mm + moved_mm

    def update(self, frame: Frame) -> Estimate:
        self.c = self.c + frame.moved_mm
        self.target.add(frame.goal_px, frame.weights)
        tool_start = None if self._tool_mm is None else self._tool_mm + frame.moved_mm
        goal_start = self._goal_mm
        Xm, Im = triangulate(self.rig, frame.tool_px, frame.weights, start_mm=tool_start)
        Xg, Ig = triangulate(self.rig, frame.goal_px, frame.weights, start_mm=goal_start)
        if self.accumulate:
            self.info_o += Im
            self.eta_o += np.einsum("bik,bk->bi", Im, Xm - self.c)
            self.info_g += Ig
            self.eta_g += np.einsum("bik,bk->bi", Ig, Xg)
            Io, Ig = self.info_o, self.info_g
            o = np.linalg.solve(Io + _RIDGE * np.eye(3), self.eta_o[..., None])[..., 0]
            g = np.linalg.solve(Ig + _RIDGE * np.eye(3), self.eta_g[..., None])[..., 0]
            p = o + self.c - g
            self._tool_mm, self._goal_mm = o + self.c, g
        else:
            Io, p = Im, Xm - Xg
            self._tool_mm, self._goal_mm = Xm, Xg
        eye = _RIDGE * np.eye(3)
        cov = (np.linalg.inv(Io + eye) + np.linalg.inv(Ig + eye)) * self.target.noise_var_px2[
            :, None, None
        ]
        return Estimate.from_error(p, self.D, cov)
