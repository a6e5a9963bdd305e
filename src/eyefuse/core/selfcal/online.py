"""Self-calibration while the servo works: B runs × J cameras, refined every frame.

`OnlineCalibration` keeps, per run, the tool's known positions X_k (relative to the pose
before the first test move, the sum of the known moves) and per camera its image there,
and after every frame

- starts a camera at its normalised DLT once it has `min_points` points spread in 3-D,
  then refines it (`BatchCameras.refine`, the robust Gauss–Newton form of `calibrate`:
  `start_steps` steps at the start, `steps` per frame after, warm-started);
- judges it with `calibrate`'s tests (points, spread, all points in front) but one, and
  one more: its own points must fit it, χ² of the residuals (2n − 13 degrees of
  freedom) not beyond the 1 − `consistency_p` quantile (a camera that moved, or a tool
  image that was wrong, fails it and is flagged). The test left out is the predicted
  image uncertainty at `calibrate`'s probes: the estimator asks it where it needs the
  camera, at the target (`predict` gives the image covariance there), because along a
  servo path the camera is often determined near the path and the target long before
  it is determined everywhere around it (weak perspective: cameras far away).

numpy + scipy (the χ² quantile) only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from ...errors import ConfigError
from .batch import BatchCameras, spread_ratios
from .calibrate import CalibrationSettings

__all__ = ["OnlineCalibration", "OnlineSettings"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class OnlineSettings:
    """Settings of `OnlineCalibration`.

    Attributes:
        calibration: the determinacy tests and the robust loss (`CalibrationSettings`).
        start_steps: Gauss–Newton steps when a camera is first calibrated.
        steps: Gauss–Newton steps per frame after that (warm start).
        consistency_p: a camera whose own points fit it worse than this tail
            probability of the χ² distribution is flagged (0 < p < 1).
        distortion_p: radial distortion is used only where it fits the points
            significantly better: the likelihood ratio against the camera without it
            beyond the 1 − p quantile of χ² with 2 degrees (0 < p < 1).
    """

    calibration: CalibrationSettings = field(default_factory=CalibrationSettings)
    start_steps: int = 10
    steps: int = 1
    consistency_p: float = 1e-4
    distortion_p: float = 1e-3

    def __post_init__(self) -> None:
        for key, value in (("start_steps", self.start_steps), ("steps", self.steps)):
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"selfcal.{key}", value, "an integer >= 1")
        for key, p in (("consistency_p", self.consistency_p), ("distortion_p", self.distortion_p)):
            if not 0 < p < 1:
                raise ConfigError(f"selfcal.{key}", p, "0 < p < 1")


class OnlineCalibration:
    """The cameras of B runs, calibrated from the tool's images at known positions.

    Attributes:
        determined: (B, J) the camera passed every test at the last `update` (the
            prediction at the target is the user's to judge, `predict`).
        inconsistent: (B, J) its own points did not fit it (flag it).
        cov: (B, J, 16, 16) covariance of (vec P, k, c) (NaN where none).
        n: (B,) points stored per run (a slot per frame; a camera that did not see the
            tool has weight 0 there).
    """

    def __init__(self, n_runs: int, n_cameras: int, settings: OnlineSettings | None = None) -> None:
        self.settings = settings or OnlineSettings()
        B, J = self.B, self.J = n_runs, n_cameras
        self._cap = 16
        self.X = np.zeros((B, self._cap, 3))
        self.px = np.zeros((B, J, self._cap, 2))
        self.w = np.zeros((B, J, self._cap))
        self.n = np.zeros(B, dtype=np.int64)
        M = B * J

        def blank() -> BatchCameras:
            return BatchCameras(
                np.tile(np.eye(3, 4), (M, 1, 1)), np.zeros((M, 2)), np.zeros((M, 2)),
                np.ones(M), np.zeros((M, 2)),
            )  # fmt: skip

        self.fits = {True: blank(), False: blank()}  # with and without distortion
        self.cams = blank()  # the one chosen per camera
        self.with_distortion = np.zeros((B, J), dtype=bool)
        self.started = np.zeros((B, J), dtype=bool)
        self.restarted = np.zeros((B, J), dtype=bool)
        self.determined = np.zeros((B, J), dtype=bool)
        self.inconsistent = np.zeros((B, J), dtype=bool)
        self.cov = np.full((B, J, 16, 16), np.nan)

    def add(self, X: FloatArray, px: FloatArray, weights: FloatArray) -> None:
        """One point per run: positions X (B, 3) mm, images px (B, J, 2), weights (B, J)
        (relative precision; 0 = not seen)."""
        finite = np.isfinite(px).all(axis=-1) & np.asarray(np.isfinite(X).all(axis=-1))[:, None]
        w = np.where(finite, weights, 0.0)
        if self.n.max(initial=0) >= self._cap:
            self._grow()
        idx = self.n
        rows = np.arange(self.B)
        self.X[rows, idx] = np.where(np.isfinite(X), X, 0.0)
        self.px[rows, :, idx] = np.where(w[..., None] > 0, px, 0.0)
        self.w[rows, :, idx] = w
        self.n = self.n + 1

    def _grow(self) -> None:
        self._cap *= 2
        pad = self._cap - self.X.shape[1]
        self.X = np.concatenate([self.X, np.zeros((self.B, pad, 3))], axis=1)
        self.px = np.concatenate([self.px, np.zeros((self.B, self.J, pad, 2))], axis=2)
        self.w = np.concatenate([self.w, np.zeros((self.B, self.J, pad))], axis=2)

    def update(self, sigma_px: FloatArray) -> None:
        """Start, refine and judge every camera with enough points; σ (B,) px the pixel
        noise of a camera of weight 1."""
        cfg = self.settings.calibration
        N = int(self.n.max(initial=0))
        if N == 0:
            return
        X = np.broadcast_to(self.X[:, None, :N], (self.B, self.J, N, 3)).reshape(-1, N, 3)
        px = self.px[:, :, :N].reshape(-1, N, 2)
        w = self.w[:, :, :N].reshape(-1, N)
        sigma = np.repeat(np.asarray(sigma_px, float), self.J)
        count = (w > 0).sum(axis=1)
        ratios = spread_ratios(X, w)
        ready = (count >= cfg.min_points) & np.all(ratios >= cfg.min_spread, axis=1)
        started = self.started.reshape(-1)
        new = np.flatnonzero(ready & ~started)
        old = np.flatnonzero(ready & started)
        retry = self.inconsistent.reshape(-1) & ~self.restarted.reshape(-1)
        self.restarted |= retry.reshape(self.B, self.J)
        costs = {}
        for distortion, cams in self.fits.items():
            if new.size:
                fresh = BatchCameras.start(
                    X[new],
                    px[new],
                    w[new],
                    sigma[new],
                    self.settings.start_steps,
                    cfg.huber,
                    cfg.k_prior,
                    distortion,
                )
                cams.put(new, fresh)
            if old.size:
                part = cams.select(old)
                part.refine(
                    X[old],
                    px[old],
                    w[old],
                    sigma[old],
                    self.settings.steps,
                    cfg.huber,
                    cfg.k_prior,
                    distortion,
                )
                cams.put(old, part)
            # a camera whose points stopped fitting it may sit in a wrong minimum: start
            # it afresh (once) and keep the better of the two
            again = np.flatnonzero(ready & started & retry)
            if again.size:
                kept = cams.select(again)
                fresh = BatchCameras.start(
                    X[again],
                    px[again],
                    w[again],
                    sigma[again],
                    self.settings.start_steps,
                    cfg.huber,
                    cfg.k_prior,
                    distortion,
                )
                args = (X[again], px[again], w[again], sigma[again], cfg.huber, cfg.k_prior)
                better = fresh.cost(*args) < kept.cost(*args)
                cams.put(again[better], fresh.select(better))
            costs[distortion] = cams.cost(X, px, w, sigma, cfg.huber, cfg.k_prior)
        gain = 2.0 * (costs[False] - costs[True])
        with_k = ready & (gain > chi2.isf(self.settings.distortion_p, 2))
        self.with_distortion = with_k.reshape(self.B, self.J)
        self.cams = self.fits[False].select(np.arange(self.B * self.J))
        self.cams.put(with_k, self.fits[True].select(with_k))
        started[new] = True
        self.started = started.reshape(self.B, self.J)
        judged = np.flatnonzero(ready)
        determined = np.zeros(self.B * self.J, dtype=bool)
        inconsistent = np.zeros(self.B * self.J, dtype=bool)
        cov = np.full((self.B * self.J, 16, 16), np.nan)
        if judged.size:
            ok, bad, c = self._judge(judged, X[judged], px[judged], w[judged], sigma[judged])
            determined[judged], inconsistent[judged], cov[judged] = ok, bad, c
        self.determined = determined.reshape(self.B, self.J)
        self.inconsistent = inconsistent.reshape(self.B, self.J)
        self.cov = cov.reshape(self.B, self.J, 16, 16)

    def _judge(
        self, rows: NDArray[np.intp], X: FloatArray, px: FloatArray, w: FloatArray,
        sigma: FloatArray,
    ) -> tuple[BoolArray, BoolArray, FloatArray]:  # fmt: skip
        cfg = self.settings.calibration
        cams = self.cams.select(rows)
        with_k = self.with_distortion.reshape(-1)[rows]
        cov = np.zeros((rows.size, 16, 16))
        for distortion in (True, False):
            part = with_k == distortion
            if part.any():
                cov[part] = cams.select(part).covariance(
                    X[part], w[part], sigma[part], cfg.k_prior, distortion
                )
        on = w > 0
        depth = np.einsum("mnj,mj->mn", X, cams.P[:, 2, :3]) + cams.P[:, 2, 3:4]
        in_front = np.all(~on | (depth > 0), axis=1)
        r = (cams.project(X) - px) / sigma[:, None, None]
        stat = np.sum(np.where(on[..., None], w[..., None] * r**2, 0.0), axis=(1, 2))
        dof = np.maximum(2 * on.sum(axis=1) - 13, 1)
        inconsistent = stat > chi2.isf(self.settings.consistency_p, dof)
        return in_front & ~inconsistent, inconsistent, cov

    def predict(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """At points t (B, 3) mm: images (B, J, 2) px, Jacobians (B, J, 2, 3) px/mm and the
        calibration's image covariance (B, J, 2, 2) px² (NaN where not calibrated)."""
        T = np.repeat(t, self.J, axis=0)[:, None]  # (M, 1, 3)
        px = self.cams.project(T)[:, 0]
        A = self.cams.point_jacobian(T)[:, 0]
        cov = np.where(np.isfinite(self.cov), self.cov, 0.0).reshape(-1, 16, 16)
        S = self.cams.image_covariance(cov, T)[:, 0]
        S = np.where(self.started.reshape(-1)[:, None, None], S, np.nan)
        return (
            px.reshape(self.B, self.J, 2),
            A.reshape(self.B, self.J, 2, 3),
            S.reshape(self.B, self.J, 2, 2),
        )

    def linear_triangulation(self, px: FloatArray, use: BoolArray) -> FloatArray:
        """(B, 3) mm: the DLT point of images px (B, J, 2) through the cameras `use`
        (B, J) (distortion ignored: a start for Gauss–Newton)."""
        P = self.cams.P.reshape(self.B, self.J, 3, 4)
        rows = px[..., :, None] * P[:, :, 2:3, :] - P[:, :, :2, :]  # (B, J, 2, 4)
        rows = rows / (np.linalg.norm(rows, axis=-1, keepdims=True) + 1e-300)
        rows = np.where(use[..., None, None], rows, 0.0).reshape(self.B, -1, 4)
        _, vecs = np.linalg.eigh(np.swapaxes(rows, 1, 2) @ rows)
        h = vecs[:, :, 0]
        return np.asarray(h[:, :3] / h[:, 3:4], dtype=float)
