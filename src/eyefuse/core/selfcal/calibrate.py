"""Self-calibration of one camera from the tool's images at known robot positions.

Every robot move is known, so the tool's positions relative to where it started, X_k =
Σ moves (mm, robot base frame), and its images x_k (px) are a calibration set without a
calibration target. `calibrate` estimates the camera in three steps:

1. **Normalised DLT** (Hartley & Zisserman, alg. 7.1): points and pixels are centred and
   scaled (mean distance √3 and √2), P is the null vector of the stacked 2N × 12 system.
2. **Robust refinement** of P (11 degrees of freedom: the tangent space of the scale
   constraint ‖P₃[:3]‖ = 1) and the radial distortion k = (k₁, k₂) about the DLT's
   principal point c (radius unit: the DLT's focal length), by
   `scipy.optimize.least_squares` with the Huber loss on residuals in units of the pixel
   noise. k has a weak Gaussian prior N(0, `k_prior`²) in normalised units: with the
   tool's few images in a small part of the image, distortion is nearly a projective warp
   there, and the prior keeps it from running off where the data do not constrain it (it
   changes nothing where they do). c is not refined: in a small image region the centre
   trades off against P and k along a nearly flat valley (tried: it wandered by hundreds
   of px for no gain in the fit), and a centre off by δ leaves only an error of order
   k δ ρ² where the tool is seen.
3. **Uncertainty and determinacy**: the covariance of (vec P, k) from the Gauss–Newton
   information at the solution (σ̂ from the residuals with 2N − 11 degrees of freedom,
   or the given `noise_px`), and the tests of `CalibrationSettings`.

Whether a point set determines the camera (the tests, all dimensionless):

- at least `min_points` valid points (11 unknowns of P and the distortion, 2 equations each;
  degrees of freedom for σ̂);
- the points span 3-D: singular values s₁ ≥ s₂ ≥ s₃ of the centred positions, s₂/s₁ and
  s₃/s₁ ≥ `min_spread` (collinear points fail the first, coplanar ones the second: a
  plane's images fix only a homography, never P);
- the camera predicts where the work is: at the six probes centroid ± r e_i (r the RMS
  radius of the points, e_i their principal axes, so a flat set is probed off its
  plane), the image standard deviation implied by the covariance is at most
  `max_prediction_ratio` × σ̂ (the model must predict no worse than one measurement).

The three test moves visit only four positions (P₀ and the three partial sums, there and
back), which the first test refuses; the correction moves that follow run nearly along one
line towards the target, so the third test usually fails as well until the set has depth
off that line. `spread_moves` gives the moves that make a set determined: the remaining
corners of the parallelepiped the test moves span (see its docstring).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from . import batch
from .camera import CameraModel, check_points

__all__ = ["Calibration", "CalibrationSettings", "calibrate", "dlt", "parameter_jacobian", "spread"]

FloatArray = NDArray[np.float64]
N_PARAMETERS = batch.N_PARAMETERS


@dataclass(frozen=True)
class CalibrationSettings:
    """The determinacy tests and the robust loss (all dimensionless).

    Attributes:
        min_points: fewest valid points (>= 7).
        min_spread: least s₂/s₁ and s₃/s₁ of the centred positions (0 < · < 1).
        max_prediction_ratio: largest predicted image std at the probes, in units of σ̂.
        huber: the Huber loss's threshold, in units of the pixel noise.
        k_prior: standard deviation of the prior on k₁, k₂ (normalised radius units).
    """

    min_points: int = 8
    min_spread: float = 0.02
    max_prediction_ratio: float = 2.0
    huber: float = 1.5
    k_prior: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.min_points, int) and self.min_points >= 7):
            raise ConfigError("CalibrationSettings.min_points", self.min_points, "an int >= 7")
        for key, value in (("min_spread", self.min_spread),):
            if not 0 < value < 1:
                raise ConfigError(f"CalibrationSettings.{key}", value, "0 < value < 1")
        for key, value in (
            ("max_prediction_ratio", self.max_prediction_ratio),
            ("huber", self.huber),
            ("k_prior", self.k_prior),
        ):
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"CalibrationSettings.{key}", value, "a finite value > 0")


@dataclass(frozen=True)
class Calibration:
    """The outcome of `calibrate`.

    Attributes:
        model: the estimated camera (None when there were too few points for a DLT).
        covariance: (16, 16) of (vec P row-major, k₁, k₂, c) in the model's units (P rows
            1-2: px/mm and px, row 3: 1 and mm; c px, zero: not estimated); NaN when not
            estimable.
        rms_px: root-mean-square reprojection error over the valid points, px.
        noise_px: σ used for the covariance (given, or estimated from the residuals).
        n_points: valid points used.
        n_outliers: points with a residual beyond 3σ (down-weighted by the Huber loss).
        spread: (s₂/s₁, s₃/s₁) of the centred positions.
        prediction_ratio: largest predicted image std at the probes / σ.
        determined: True when every test of `CalibrationSettings` passed.
        reason: why not (empty when determined).
    """

    model: CameraModel | None
    covariance: FloatArray
    rms_px: float
    noise_px: float
    n_points: int
    n_outliers: int
    spread: tuple[float, float]
    prediction_ratio: float
    determined: bool
    reason: str = ""

    def image_covariance(self, X: FloatArray) -> FloatArray:
        """(..., 2, 2) px²: covariance of the predicted image of points X (..., 3) mm that
        the calibration's own uncertainty implies (NaN without a model)."""
        X = np.asarray(X, dtype=float)
        if self.model is None:
            return np.full((*X.shape[:-1], 2, 2), np.nan)
        G = self.model.parameter_jacobian(X)
        return np.asarray(G @ self.covariance @ np.swapaxes(G, -1, -2), dtype=float)


def spread(X: FloatArray) -> tuple[float, float]:
    """(s₂/s₁, s₃/s₁) of the centred points X (N, 3): 0 for collinear / coplanar sets."""
    r = batch.spread_ratios(np.asarray(X, float)[None], np.ones((1, len(X))))[0]
    return float(r[0]), float(r[1])


def parameter_jacobian(model: CameraModel, X: FloatArray) -> FloatArray:
    """(..., 2, 16) ∂(recorded px)/∂(vec P row-major, k₁, k₂, c) at points X (..., 3)
    (kept from the first API; `CameraModel.parameter_jacobian` is the same)."""
    return model.parameter_jacobian(X)


def dlt(X: FloatArray, px: FloatArray) -> FloatArray:
    """Normalised DLT: P (3, 4), scaled to ‖P₃[:3]‖ = 1 with positive mean depth.

    Args:
        X: (N, 3) positions, mm (N >= 6, not coplanar).
        px: (N, 2) images, px.
    """
    return batch.dlt(X[None], px[None], np.ones((1, len(X))))[0]


def _robust_sigma(residuals: FloatArray, dof: int) -> float:
    """σ from (N, 2) residuals: 1.4826 × median |r|, widened by the lost degrees."""
    r = np.abs(residuals).ravel()
    n = r.size
    return float(1.4826 * np.median(r) * np.sqrt(n / max(dof, 1)))


def calibrate(
    positions_mm: FloatArray,
    image_px: FloatArray,
    valid: NDArray[np.bool_] | None = None,
    noise_px: float | None = None,
    settings: CalibrationSettings | None = None,
    centre_px: FloatArray | None = None,
) -> Calibration:
    """Self-calibrate one camera from the tool's images at known positions.

    Args:
        positions_mm: (N, 3) the tool's positions relative to its start, robot frame, mm.
        image_px: (N, 2) the tool's recorded images, px.
        valid: (N,) which points to use (None: all finite ones).
        noise_px: the pixel noise σ, px (None: estimated from the residuals).
        settings: the determinacy tests (None: `CalibrationSettings()`).
        centre_px: (2,) the distortion centre, px, where it is known (the image's centre:
            the lens's axis); None: the DLT's principal point (step 2 of the module
            docstring). Either way it is not refined.

    Returns:
        The `Calibration`; `determined` says whether to use it, `reason` why not.

    Raises:
        MeasurementError: arrays of the wrong shape.
        ConfigError: a `noise_px` that is not finite and > 0, a `centre_px` not 2 finite px.
    """
    cfg = settings or CalibrationSettings()
    if noise_px is not None and not (np.isfinite(noise_px) and noise_px > 0):
        raise ConfigError("noise_px", noise_px, "None or a finite value > 0 px")
    if centre_px is not None and not (
        np.shape(centre_px) == (2,) and np.all(np.isfinite(np.asarray(centre_px, float)))
    ):
        raise ConfigError("centre_px", np.asarray(centre_px).tolist(), "None or 2 finite px")
    X_all, x_all, ok = check_points(positions_mm, image_px, valid)
    X, x = X_all[ok], x_all[ok]
    n = len(X)
    s21, s31 = spread(X)
    nan_cov = np.full((N_PARAMETERS, N_PARAMETERS), np.nan)

    def refused(model: CameraModel | None, reason: str, fit: _Fit | None = None) -> Calibration:
        f = fit or _Fit(nan_cov, np.nan, np.nan, 0, np.nan)
        return Calibration(
            model, f.cov, f.rms, f.sigma, n, f.outliers, (s21, s31), f.ratio, False, reason
        )

    if n < 6:
        return refused(None, f"{n} valid points; a projection matrix needs at least 6")
    if s21 < cfg.min_spread:
        return refused(None, f"the points are collinear (s2/s1 = {s21:.3g} < {cfg.min_spread})")
    if s31 < cfg.min_spread:
        return refused(None, f"the points are coplanar (s3/s1 = {s31:.3g} < {cfg.min_spread})")
    ones = np.ones((1, n))
    P0 = dlt(X, x)
    cs, fs = batch.intrinsics(P0[None])
    if not (np.all(np.isfinite(cs)) and np.isfinite(fs[0]) and fs[0] > 0):
        return refused(None, "the linear estimate has no finite focal length")
    residual0 = CameraModel(P0, np.zeros(2), cs[0], float(fs[0])).project(X) - x
    sigma0 = noise_px if noise_px is not None else _robust_sigma(residual0, 2 * n - 11)
    sigma0 = max(sigma0, 1e-9 * float(fs[0]))
    first = batch.BatchCameras.start(
        X[None], x[None], ones, np.array([sigma0]), 10, cfg.huber, cfg.k_prior
    )
    c, focal, k = first.c[0], float(first.s[0]), first.k[0]
    if centre_px is not None:  # k was found about the DLT's centre: start it again at 0
        c, k = np.asarray(centre_px, dtype=float), np.zeros(2)
    start = CameraModel(first.P[0], k, c, focal)
    basis = batch.tangent_basis(start.P[None])[0]
    theta0 = np.concatenate([start.P.ravel(), start.k, start.c])

    def model_at(delta: FloatArray) -> CameraModel:
        theta = theta0 + basis @ delta
        return CameraModel(theta[:12].reshape(3, 4), theta[12:14], theta[14:], focal)

    def fun(delta: FloatArray) -> FloatArray:
        m = model_at(delta)
        r = (m.project(X) - x).ravel() / sigma0
        return np.concatenate([r, m.k / cfg.k_prior])

    def jac(delta: FloatArray) -> FloatArray:
        m = model_at(delta)
        G = m.parameter_jacobian(X).reshape(2 * n, N_PARAMETERS) / sigma0
        prior = np.zeros((2, N_PARAMETERS))
        prior[:, 12:14] = np.eye(2) / cfg.k_prior
        return np.asarray(np.vstack([G, prior]) @ basis, dtype=float)

    tol = dict(ftol=1e-12, xtol=1e-12, gtol=1e-12)
    from scipy.optimize import least_squares  # on use: scipy.optimize costs 0.3 s to import

    fit = least_squares(
        fun, np.zeros(basis.shape[1]), jac, loss="huber", f_scale=cfg.huber, x_scale="jac",
        max_nfev=200, **tol,
    )  # fmt: skip
    model = model_at(fit.x)
    residual = model.project(X) - x
    rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
    sigma = (
        noise_px
        if noise_px is not None
        else float(np.sqrt(np.sum(residual**2) / max(2 * n - 11, 1)))
    )
    sigma = max(sigma, 1e-9 * focal)
    # information in the tangent space: data in units of σ², the prior in its own
    G = model.parameter_jacobian(X).reshape(2 * n, N_PARAMETERS) @ basis
    prior = np.zeros((N_PARAMETERS, N_PARAMETERS))
    prior[12:14, 12:14] = np.eye(2) / cfg.k_prior**2
    info = G.T @ G / sigma**2 + basis.T @ prior @ basis
    scale = np.sqrt(np.maximum(np.diag(info), 1e-300))  # Jacobi: the units differ wildly
    cov_t = np.linalg.pinv(info / np.outer(scale, scale), hermitian=True) / np.outer(scale, scale)
    cov = basis @ cov_t @ basis.T
    outliers = int(np.sum(np.linalg.norm(residual, axis=1) > 3 * sigma))
    result = _Fit(cov, rms, sigma, outliers, np.nan)
    if np.any(model.depth(X) <= 0):
        return refused(model, "some points are behind the estimated camera", result)
    probes = batch.probes(X[None], np.ones((1, n)))[0]
    G_probe = model.parameter_jacobian(probes)
    probe_cov = G_probe @ cov @ np.swapaxes(G_probe, -1, -2)
    ratio = float(np.sqrt(np.max(np.linalg.eigvalsh(probe_cov))) / sigma)
    result = _Fit(cov, rms, sigma, outliers, ratio)
    if n < cfg.min_points:
        return refused(
            model,
            f"{n} valid points; need {cfg.min_points} (11 unknowns of P and the distortion)",
            result,
        )
    if not ratio <= cfg.max_prediction_ratio:
        return refused(
            model,
            f"too little depth: the image predicted off the points is uncertain by {ratio:.3g} σ "
            f"(> {cfg.max_prediction_ratio} σ); add moves off the path (spread_moves)",
            result,
        )
    return Calibration(model, cov, rms, sigma, n, outliers, (s21, s31), ratio, True, "")


@dataclass(frozen=True)
class _Fit:
    """What a refinement gave, for a refusal that still reports it."""

    cov: FloatArray
    rms: float
    sigma: float
    outliers: int
    ratio: float
