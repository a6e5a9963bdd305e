"""Baseline: the calibrated oracle, triangulation with the TRUE cameras.

Position-based servoing with perfect calibration. With `accumulate` (the default) the
oracle uses that the target is static and the robot's moves are known, and is the
maximum-likelihood estimate, whose limit is the calibrated Cramér–Rao bound
(`bounds.calibrated_bound`, for the same frames):

- the tool is at o + c_k in frame k (c_k the known moves, o unknown), also at every
  test-move (and calibration-tour) pose `test_poses` hands over, so
      ô = argmin Σ_k Σ_j w_j ‖x_kj − π_j(ô + c_k)‖²,
  Gauss–Newton over all the tool's frames every frame (from the last ô);
- the target is the same point every frame, so the mean of its images per camera
  (`StaticTarget`) is a sufficient statistic: ĝ triangulates b̂_j with weights w_j N_j;
- p̂ = ô + c_n − ĝ, Cov = σ̂² (Λ_o⁻¹ + Λ_g⁻¹), Λ = Σ w Aᵀ A at the solutions.

Without it, p̂ = X̂_m − X̂_g of the current frame (classic PBVS), each triangulated (linear
DLT start, then Gauss–Newton on the reprojection error). It needs cameras without lens
distortion (k1 = 0). The only controller in eyefuse that sees true cameras.

(Until 2026-12-24 the accumulating oracle fused each frame's triangulations weighted by
their information at the noisy estimates and ignored the test-move poses; docs/selfcal.md
says what the change did in `reproduce selfcal`.)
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
        accumulate: the maximum-likelihood fusion of all frames (module docstring).
        prior_noise_px: σ₀ for the covariance before the target scatter tells, px.
        iterations: Gauss–Newton steps per frame.
    """

    def __init__(
        self,
        cameras: Sequence[PinholeCamera],
        accumulate: bool = True,
        prior_noise_px: float = 2.0,
        iterations: int = 3,
    ) -> None:
        self.rig = CameraRig(cameras)
        self.accumulate = accumulate
        self.prior_noise_px = prior_noise_px
        self.iterations = iterations

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        B = n_runs
        self.c = np.zeros((B, 3))  # commanded moves since the first frame, mm
        self.target = StaticTarget(B, n_cameras, self.prior_noise_px)
        self._at: list[np.ndarray] = []  # the tool's frames: c_k (B, 3),
        self._px: list[np.ndarray] = []  # its images (B, J, 2) (0 where unseen),
        self._w: list[np.ndarray] = []  # and their weights (B, J)
        self._offset_mm: np.ndarray | None = None  # ô: the tool at c = 0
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

    def test_poses(self, offsets_mm: np.ndarray, tool_px: np.ndarray, valid: np.ndarray) -> None:
        for offset, px, seen in zip(offsets_mm, tool_px, valid, strict=True):
            self._add_tool(self.c + offset, px, np.asarray(seen, dtype=float))

    def _add_tool(self, at_mm: np.ndarray, px: np.ndarray, weights: np.ndarray) -> None:
        ok = (weights > 0) & np.isfinite(px).all(axis=-1) & np.isfinite(at_mm).all(-1)[:, None]
        self._at.append(np.where(np.isfinite(at_mm), at_mm, 0.0))
        self._px.append(np.where(ok[..., None], px, 0.0))
        self._w.append(np.where(ok, weights, 0.0))

    def update(self, frame: Frame) -> Estimate:
        self.c = self.c + frame.moved_mm
        self.target.add(frame.goal_px, frame.weights)
        if not self.accumulate:
            tool_start = None if self._tool_mm is None else self._tool_mm + frame.moved_mm
            Xm, Io = triangulate(self.rig, frame.tool_px, frame.weights, start_mm=tool_start)
            Xg, Ig = triangulate(self.rig, frame.goal_px, frame.weights, start_mm=self._goal_mm)
            p = Xm - Xg
            self._tool_mm, self._goal_mm = Xm, Xg
        else:
            self._add_tool(self.c, frame.tool_px, frame.weights)
            o, Io = self._tool_offset(frame)
            seen = (frame.weights > 0) & (self.target.count > 0)
            weights = np.where(seen, frame.weights * self.target.count, 0.0)
            Xg, Ig = triangulate(
                self.rig, self.target.mean_px, weights, self.iterations, self._goal_mm
            )
            self._offset_mm, self._goal_mm = o, Xg
            self._tool_mm = o + self.c
            p = self._tool_mm - Xg
        eye = _RIDGE * np.eye(3)
        cov = (np.linalg.inv(Io + eye) + np.linalg.inv(Ig + eye)) * self.target.noise_var_px2[
            :, None, None
        ]
        return Estimate.from_error(p, self.D, cov)

    def _tool_offset(self, frame: Frame) -> tuple[np.ndarray, np.ndarray]:
        """ô (B, 3) by Gauss–Newton over every tool frame kept, and its Λ_o (B, 3, 3)."""
        at, x, w = np.stack(self._at, 1), np.stack(self._px, 1), np.stack(self._w, 1)
        if self._offset_mm is None:  # start: this frame's triangulation
            Xm, _ = triangulate(self.rig, frame.tool_px, frame.weights)
            o = np.where(np.isfinite(Xm), Xm, 0.0) - self.c
        else:
            o = self._offset_mm
        info, g = self._normal_equations(o, at, x, w)
        for _ in range(self.iterations):
            o = o + _solve(info + _RIDGE * np.eye(3), g)
            info, g = self._normal_equations(o, at, x, w)
        return o, info

    def _normal_equations(
        self, o: np.ndarray, at: np.ndarray, x: np.ndarray, w: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Σ w AᵀA (B, 3, 3) and Σ w Aᵀ r (B, 3) of the tool at o + c_k, frames (B, K)."""
        B, K = at.shape[:2]
        px, A = self.rig.project((o[:, None] + at).reshape(-1, 3))
        px, A = px.reshape(B, K, -1, 2), A.reshape(B, K, -1, 2, 3)
        good = np.isfinite(px).all(-1) & np.isfinite(A).all((-1, -2))
        A = np.where(good[..., None, None], A, 0.0)
        Aw = A * np.where(good, w, 0.0)[..., None, None]
        r = np.where(good[..., None], x - np.nan_to_num(px), 0.0)
        return np.einsum("bkjui,bkjuv->biv", Aw, A), np.einsum("bkjui,bkju->bi", Aw, r)
