"""A self-calibrated camera: a 3×4 projection matrix and radial distortion, in mm and px.

The projection matrix P maps a point X (mm) given in the robot's base frame *relative to
the tool's start position* (where the tool was when the first test move began) to
undistorted pixels, x̃ ∝ P [X; 1]. P is scaled so that its third row's first three entries
have unit length and the points in front of the camera have positive depth: then
w = P₃ · [X; 1] is the point's depth along the optical axis in mm, and P₁, P₂ are in px.

Radial distortion acts about the centre c (px) on the radius measured in units of
`scale_px` (the focal length, so k is in the usual normalised units and does not depend
on the image size):

    x_d = c + (x_u − c)(1 + k₁ ρ² + k₂ ρ⁴),   ρ = ‖x_u − c‖ / scale_px.

This is the simulator's model (k₁ on normalised coordinates, c the principal point) and
OpenCV's radial part. The arithmetic lives in `batch` (shared with the estimator, which
works on many cameras at once); it is hand-written numpy because it is the method itself
(the analytic Jacobians feed the calibration's least squares and the triangulation).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError, MeasurementError
from . import batch

__all__ = ["CameraModel", "cross_matrix"]

FloatArray = NDArray[np.float64]

_UNDISTORT_ITERATIONS = 8
"""Newton steps on the radius when inverting the distortion: quadratic convergence from
ρ_u = ρ_d, so 8 steps reach machine precision for any monotonic distortion."""


def cross_matrix(v: FloatArray) -> FloatArray:
    """[v]ₓ (3, 3): [v]ₓ w = v × w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera with radial distortion, as estimated by `calibrate`.

    Attributes:
        P: (3, 4) projection matrix, px per mm (rows 1-2) and unit-length P₃[:3] (row 3:
            depth in mm), on points relative to the tool's start position.
        k: (2,) radial distortion k₁, k₂ on radii in units of `scale_px`.
        c: (2,) distortion centre, px.
        scale_px: radius unit of the distortion, px (> 0; the focal length).
    """

    P: FloatArray
    k: FloatArray = field(default_factory=lambda: np.zeros(2))
    c: FloatArray = field(default_factory=lambda: np.zeros(2))
    scale_px: float = 1.0

    def __post_init__(self) -> None:
        P = np.asarray(self.P, dtype=float)
        if P.shape != (3, 4) or not np.all(np.isfinite(P)):
            raise ConfigError("CameraModel.P", np.asarray(self.P).tolist(), "a finite 3x4 matrix")
        norm = float(np.linalg.norm(P[2, :3]))
        if not norm > 0:
            raise ConfigError("CameraModel.P", P.tolist(), "a third row with P[2, :3] != 0")
        k, c = np.asarray(self.k, dtype=float), np.asarray(self.c, dtype=float)
        if (
            k.shape != (2,)
            or c.shape != (2,)
            or not (np.all(np.isfinite(k)) and np.all(np.isfinite(c)))
        ):
            raise ConfigError("CameraModel.k/c", (k.tolist(), c.tolist()), "finite, 2 values each")
        if not (np.isfinite(self.scale_px) and self.scale_px > 0):
            raise ConfigError("CameraModel.scale_px", self.scale_px, "a finite value > 0 px")
        object.__setattr__(self, "P", P / norm)
        object.__setattr__(self, "k", k)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "scale_px", float(self.scale_px))

    # -- geometry -------------------------------------------------------------------------

    def _arrays(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        return self.P[None], self.k[None], self.c[None], np.array([self.scale_px])

    def depth(self, X: FloatArray) -> FloatArray:
        """(...) depth along the optical axis of points X (..., 3) mm, mm (sign: the
        camera's own; positive in front as calibrated)."""
        X = np.asarray(X, dtype=float)
        return np.asarray(X @ self.P[2, :3] + self.P[2, 3], dtype=float)

    def project_undistorted(self, X: FloatArray) -> FloatArray:
        """(..., 2) px: the pinhole image of X (..., 3) mm, before distortion."""
        X = np.asarray(X, dtype=float)
        return batch.pinhole(self.P[None], X.reshape(1, -1, 3)).reshape(*X.shape[:-1], 2)

    def distort(self, px_u: FloatArray) -> FloatArray:
        """(..., 2) px: undistorted pixels → distorted (what the camera records)."""
        x = np.asarray(px_u, dtype=float)
        _, k, c, s = self._arrays()
        return batch.distort(k, c, s, x.reshape(1, -1, 2)).reshape(x.shape)

    def project(self, X: FloatArray) -> FloatArray:
        """(..., 2) px: the (distorted) image of points X (..., 3) mm."""
        return self.distort(self.project_undistorted(X))

    def undistort(self, px: FloatArray) -> FloatArray:
        """(..., 2) px: recorded pixels → where the pinhole P would put them.

        Inverts ρ_d = ρ_u (1 + k₁ρ_u² + k₂ρ_u⁴) by Newton's method on the radius; where the
        distortion folds over (no inverse), the result is NaN rather than a wrong point.
        """
        d = np.asarray(px, dtype=float) - self.c
        if not np.any(self.k):
            return np.asarray(d + self.c, dtype=float)
        rd = np.linalg.norm(d, axis=-1) / self.scale_px
        k1, k2 = self.k
        ru = rd.copy()
        for _ in range(_UNDISTORT_ITERATIONS):
            f = ru * (1 + k1 * ru**2 + k2 * ru**4) - rd
            df = 1 + 3 * k1 * ru**2 + 5 * k2 * ru**4
            ru = ru - f / np.where(np.abs(df) > 1e-12, df, 1e-12)
        ok = (1 + 3 * k1 * ru**2 + 5 * k2 * ru**4 > 0) & (ru >= 0)
        ok &= np.abs(ru * (1 + k1 * ru**2 + k2 * ru**4) - rd) < 1e-9 * (1 + rd)
        ratio = np.where(rd > 0, ru / np.where(rd > 0, rd, 1.0), 1.0)
        out = self.c + d * ratio[..., None]
        return np.asarray(np.where(ok[..., None], out, np.nan), dtype=float)

    def jacobian(self, X: FloatArray) -> FloatArray:
        """(..., 2, 3) ∂(recorded px)/∂X at points X (..., 3), px/mm."""
        X = np.asarray(X, dtype=float)
        J = batch.point_jacobian(*self._arrays(), X.reshape(1, -1, 3))
        return J.reshape(*X.shape[:-1], 2, 3)

    def distortion_jacobian(self, px_u: FloatArray) -> FloatArray:
        """(..., 2, 2) ∂x_d/∂x_u at undistorted pixels."""
        x = np.asarray(px_u, dtype=float)
        _, k, c, s = self._arrays()
        return batch.distortion_jacobian(k, c, s, x.reshape(1, -1, 2)).reshape(*x.shape, 2)

    def parameter_jacobian(self, X: FloatArray) -> FloatArray:
        """(..., 2, 16) ∂(recorded px)/∂(vec P row-major, k₁, k₂, c) at points X (..., 3)."""
        X = np.asarray(X, dtype=float)
        G = batch.parameter_jacobian(*self._arrays(), X.reshape(1, -1, 3))
        return G.reshape(*X.shape[:-1], 2, batch.N_PARAMETERS)

    def centre(self) -> FloatArray:
        """(3,) the camera centre C (mm, relative to the tool's start): P [C; 1] = 0."""
        M = self.P[:, :3]
        return np.asarray(-np.linalg.solve(M, self.P[:, 3]), dtype=float)

    def fundamental(self, other: CameraModel) -> FloatArray:
        """F (3, 3) with x_otherᵀ F x_self = 0 for homogeneous UNDISTORTED pixels.

        x_self = [u, v, 1] in this camera and x_other in `other` seeing the same point
        (`undistort` the recorded pixels first). F = [e']ₓ P' P⁺ with e' = P' [C; 1] the
        epipole of this camera's centre C in the other; scaled to unit Frobenius norm.
        The epipolar line in `other` of a point x_self is l' = F x_self (l'ᵀ x' = 0).
        """
        C = np.append(self.centre(), 1.0)
        e = other.P @ C
        F = cross_matrix(e) @ other.P @ np.linalg.pinv(self.P)
        return np.asarray(F / np.linalg.norm(F), dtype=float)


def check_points(
    X: object, px: object, valid: object | None = None
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Validated (N, 3) mm, (N, 2) px and (N,) bool; non-finite points become invalid."""
    Xa, pa = np.asarray(X, dtype=float), np.asarray(px, dtype=float)
    if Xa.ndim != 2 or Xa.shape[1] != 3:
        raise MeasurementError(f"positions_mm has shape {Xa.shape}; expected (N, 3) mm")
    if pa.shape != (Xa.shape[0], 2):
        raise MeasurementError(f"image_px has shape {pa.shape}; expected ({Xa.shape[0]}, 2) px")
    if valid is None:
        va = np.ones(Xa.shape[0], dtype=bool)
    else:
        va = np.asarray(valid)
        if va.shape != (Xa.shape[0],):
            raise MeasurementError(f"valid has shape {va.shape}; expected ({Xa.shape[0]},)")
        va = va.astype(bool)
    va = va & np.all(np.isfinite(Xa), axis=1) & np.all(np.isfinite(pa), axis=1)
    return Xa, pa, va
