"""The camera model's arithmetic for M cameras at once, and their batched refinement.

`CameraModel` (one camera) and the perspective estimator (B runs × J cameras, a few
hundred to thousands of cameras refined every frame) share these functions, so the
projection, its Jacobians and the refinement have one home. Shapes: P (M, 3, 4), k (M, 2),
c (M, 2), s (M,) the distortion's radius unit, points X (M, N, 3) mm, pixels (M, N, 2).

`refine` is the Gauss–Newton form of `calibrate`'s robust least squares (the same
residuals, Huber weights by IRLS, the same priors, Jacobi-scaled normal equations with a
step halved where it raised the cost), hand-written because `scipy.optimize.least_squares`
takes one camera per call: the estimator refines every camera of every run every frame
(`benchmarks/bench_selfcal.py`, figures in docs/selfcal.md). Tested to reach
`calibrate`'s solution (tests/core/selfcal/test_calibrate.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "BatchCameras",
    "distort",
    "distortion_jacobian",
    "dlt",
    "intrinsics",
    "parameter_jacobian",
    "pinhole",
    "pinhole_jacobians",
    "point_jacobian",
    "tangent_basis",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
N_PARAMETERS = 16
"""vec(P) row-major (12, one degree fixed by the scale constraint), k₁, k₂ and c (2)."""


AFFINE_DEPTHS = (3.0, 10.0, 30.0, 100.0)
"""Starts from the affine camera: pinholes this many RMS radii of the points away."""
SCREEN_STEPS = 3
"""Gauss–Newton steps every start gets before the best is refined further."""


def _homogeneous(P: FloatArray, X: FloatArray) -> FloatArray:
    """(M, N, 3) P [X; 1]."""
    return np.matmul(X, np.swapaxes(P[:, :, :3], 1, 2)) + P[:, None, :, 3]


def pinhole(P: FloatArray, X: FloatArray) -> FloatArray:
    """(M, N, 2) undistorted images of X (M, N, 3) through P (M, 3, 4), px (inf/NaN for a
    point at depth 0: unused padding, or a camera not started; callers mask them)."""
    h = _homogeneous(P, X)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.asarray(h[..., :2] / h[..., 2:3], dtype=float)


def distort(k: FloatArray, c: FloatArray, s: FloatArray, xu: FloatArray) -> FloatArray:
    """(M, N, 2) x_d = c + (x_u − c)(1 + k₁ρ² + k₂ρ⁴), ρ = ‖x_u − c‖/s."""
    d = xu - c[:, None]
    rho2 = np.sum(d**2, axis=-1, keepdims=True) / s[:, None, None] ** 2
    radial = 1.0 + k[:, None, 0:1] * rho2 + k[:, None, 1:2] * rho2**2
    return np.asarray(c[:, None] + d * radial, dtype=float)


def distortion_jacobian(k: FloatArray, c: FloatArray, s: FloatArray, xu: FloatArray) -> FloatArray:
    """(M, N, 2, 2) ∂x_d/∂x_u."""
    d = xu - c[:, None]
    s2 = s[:, None, None, None] ** 2
    rho2 = np.sum(d**2, axis=-1)[..., None, None] / s2
    k1, k2 = k[:, None, None, None, 0], k[:, None, None, None, 1]
    radial = 1 + k1 * rho2 + k2 * rho2**2
    slope = (2 * k1 + 4 * k2 * rho2) / s2
    return np.asarray(radial * np.eye(2) + slope * d[..., :, None] * d[..., None, :], dtype=float)


def point_jacobian(
    P: FloatArray, k: FloatArray, c: FloatArray, s: FloatArray, X: FloatArray
) -> FloatArray:
    """(M, N, 2, 3) ∂(recorded px)/∂X, px/mm."""
    h = _homogeneous(P, X)
    w = h[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        xu = h[..., :2] / w
        A = (P[:, None, :2, :3] - xu[..., :, None] * P[:, None, None, 2, :3]) / w[..., None]
        return np.asarray(distortion_jacobian(k, c, s, xu) @ A, dtype=float)


def parameter_jacobian(
    P: FloatArray, k: FloatArray, c: FloatArray, s: FloatArray, X: FloatArray
) -> FloatArray:
    """(M, N, 2, 16) ∂(recorded px)/∂(vec P row-major, k₁, k₂, c) at X (M, N, 3)."""
    Xh = np.concatenate([X, np.ones((*X.shape[:-1], 1))], axis=-1)
    h = np.matmul(Xh, np.swapaxes(P, 1, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        return _parameter_jacobian(k, c, s, Xh, h)


def _parameter_jacobian(
    k: FloatArray, c: FloatArray, s: FloatArray, Xh: FloatArray, h: FloatArray
) -> FloatArray:
    w = h[..., 2:3]
    xu = h[..., :2] / w
    G = np.zeros((*Xh.shape[:-1], 2, N_PARAMETERS))
    G[..., 0, 0:4] = Xh / w
    G[..., 1, 4:8] = Xh / w
    G[..., :, 8:12] = -xu[..., :, None] * (Xh / w)[..., None, :]
    Jd = distortion_jacobian(k, c, s, xu)
    G[..., :, :12] = Jd @ G[..., :, :12]
    G[..., :, 14:16] = np.eye(2) - Jd
    d = xu - c[:, None]
    rho2 = np.sum(d**2, axis=-1, keepdims=True) / s[:, None, None] ** 2
    G[..., :, 12] = d * rho2
    G[..., :, 13] = d * rho2**2
    return G


def pinhole_jacobians(P: FloatArray, X: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(M, N, 2, 12) ∂px/∂vec P (row-major) and (M, N, 2, 3) ∂px/∂X of the undistorted
    images of X (M, N, 3) through P (M, 3, 4): `parameter_jacobian` and `point_jacobian`
    of a camera without distortion."""
    M = P.shape[0]
    k, c, s = np.zeros((M, 2)), np.zeros((M, 2)), np.ones(M)
    return parameter_jacobian(P, k, c, s, X)[..., :12], point_jacobian(P, k, c, s, X)


def tangent_basis(P: FloatArray, distortion: bool = True) -> FloatArray:
    """(M, 16, 13): the directions refined, in (vec P, k, c): the 11 of P keeping
    ‖P₃[:3]‖ = 1 to first order, and k₁, k₂ (c stays where the start put it); (M, 16, 11)
    without `distortion` (k stays 0)."""
    g = np.zeros((P.shape[0], 1, 12))
    g[:, 0, 8:11] = P[:, 2, :3]
    _, _, vt = np.linalg.svd(g, full_matrices=True)
    basis = np.zeros((P.shape[0], N_PARAMETERS, 13))
    basis[:, :12, :11] = np.swapaxes(vt[:, 1:], 1, 2)
    basis[:, 12, 11] = basis[:, 13, 12] = 1.0
    return basis if distortion else basis[:, :, :11]


def normalise(
    P: FloatArray, X: FloatArray | None = None, w: FloatArray | None = None
) -> FloatArray:
    """P (M, 3, 4) scaled to ‖P₃[:3]‖ = 1, sign so the (weighted) points have positive depth."""
    P = P / np.linalg.norm(P[:, 2, :3], axis=-1)[:, None, None]
    if X is not None and w is not None:
        depth = np.einsum("mnj,mj->mn", X, P[:, 2, :3]) + P[:, 2, 3:4]
        sign = np.where(np.sum(w * depth, axis=1) < 0, -1.0, 1.0)
        P = P * sign[:, None, None]
    return np.asarray(P, dtype=float)


def _normaliser(points: FloatArray, w: FloatArray, target: float) -> FloatArray:
    """(M, d+1, d+1) similarity: weighted centroid to 0, mean distance `target`."""
    total = np.maximum(w.sum(axis=1), 1e-300)
    centroid = np.einsum("mn,mnd->md", w, points) / total[:, None]
    dist = np.einsum("mn,mn->m", w, np.linalg.norm(points - centroid[:, None], axis=-1)) / total
    scale = target / np.where(dist > 0, dist, 1.0)
    d = points.shape[-1]
    T = np.tile(np.eye(d + 1), (points.shape[0], 1, 1))
    T[:, :d, :d] *= scale[:, None, None]
    T[:, :d, d] = -centroid * scale[:, None]
    return T


def dlt(X: FloatArray, px: FloatArray, w: FloatArray) -> FloatArray:
    """Normalised DLT of M cameras: P (M, 3, 4) from points (M, N, 3), images (M, N, 2)
    and weights (M, N) (0 = unused); the null vector from the 12 × 12 normal matrix."""
    TX, Tx = _normaliser(X, w, np.sqrt(3.0)), _normaliser(px, w, np.sqrt(2.0))
    ones = np.ones((*X.shape[:-1], 1))
    Xn = np.einsum("mij,mnj->mni", TX, np.concatenate([X, ones], axis=-1))
    xn = np.einsum("mij,mnj->mni", Tx, np.concatenate([px, ones], axis=-1))[..., :2]
    zero = np.zeros_like(Xn)
    rows = np.concatenate(
        [
            np.concatenate([Xn, zero, -xn[..., :1] * Xn], axis=-1),
            np.concatenate([zero, Xn, -xn[..., 1:] * Xn], axis=-1),
        ],
        axis=1,
    )  # (M, 2N, 12)
    rw = np.concatenate([w, w], axis=1)
    A = np.einsum("mri,mr,mrj->mij", rows, rw, rows)
    _, vecs = np.linalg.eigh(A)
    Pn = vecs[:, :, 0].reshape(-1, 3, 4)
    P = np.linalg.solve(Tx, Pn) @ TX
    return normalise(P, X, w)


def intrinsics(P: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(M, 2) principal points, px, and (M,) focal lengths (√(f_x f_y)), px, of P."""
    M = P[:, :, :3]
    scale = np.linalg.norm(M[:, 2], axis=-1)
    m3 = M[:, 2] / scale[:, None]
    u0 = np.einsum("mi,mi->m", M[:, 0], m3) / scale
    v0 = np.einsum("mi,mi->m", M[:, 1], m3) / scale
    fx = np.linalg.norm(np.cross(M[:, 0], m3), axis=-1) / scale
    fy = np.linalg.norm(np.cross(M[:, 1], m3), axis=-1) / scale
    return np.stack([u0, v0], axis=-1), np.sqrt(fx * fy)


def huber_weights(r: FloatArray, threshold: float) -> FloatArray:
    """IRLS weights of the Huber loss on residuals r in units of σ: min(1, h/|r|)."""
    a = np.abs(r)
    return np.asarray(np.where(a > threshold, threshold / np.maximum(a, 1e-300), 1.0))


def huber_cost(r: FloatArray, threshold: float) -> FloatArray:
    """The Huber loss of each residual (units of σ), summed over the last two axes."""
    a = np.abs(r)
    rho = np.where(a <= threshold, 0.5 * a**2, threshold * a - 0.5 * threshold**2)
    return np.asarray(rho.sum(axis=(-1, -2)), dtype=float)


@dataclass
class BatchCameras:
    """M cameras being refined: the model's arrays and the priors' centres.

    Attributes:
        P: (M, 3, 4); k: (M, 2); c: (M, 2) px; s: (M,) px (see `CameraModel`).
        c0: (M, 2) the DLT's principal point, px (where c was put).
    """

    P: FloatArray
    k: FloatArray
    c: FloatArray
    s: FloatArray
    c0: FloatArray

    @classmethod
    def start(
        cls, X: FloatArray, px: FloatArray, w: FloatArray, sigma: FloatArray, steps: int,
        huber: float = 1.5, k_prior: float = 1.0, distortion: bool = True,
    ) -> BatchCameras:  # fmt: skip
        """M cameras refined from several starts, each keeping the one of least cost.

        The starts: the normalised DLT, and the affine camera fitted by linear least
        squares turned into pinholes looking along ±(its rows' cross product) from
        depths of `AFFINE_DEPTHS` × the points' RMS radius. Under weak perspective and
        pixel noise the DLT's algebraic error can land far from the reprojection
        optimum (a camera 0.4 m away for one 2 m away, points behind it); the affine
        starts cover that case. Every start is refined `SCREEN_STEPS` Gauss–Newton steps,
        the best (least robust cost, every point in front) `steps` more.
        """
        candidates = [cls.from_dlt(X, px, w)]
        candidates += [cls.from_affine(X, px, w, depth, sign)
                       for depth in AFFINE_DEPTHS for sign in (1.0, -1.0)]  # fmt: skip
        best, best_cost = candidates[0], np.full(X.shape[0], np.inf)
        for cams in candidates:
            cams.refine(X, px, w, sigma, SCREEN_STEPS, huber, k_prior, distortion)
            cost = cams.cost(X, px, w, sigma, huber, k_prior)
            cost = np.where(cams.in_front(X, w), cost, np.inf)
            better = np.isfinite(cost) & (cost < best_cost)
            best = best._where(better, cams)
            best.s = np.where(better, cams.s, best.s)
            best.c0 = np.where(better[:, None], cams.c0, best.c0)
            best_cost = np.where(better, cost, best_cost)
        best.refine(X, px, w, sigma, steps, huber, k_prior, distortion)
        return best

    @classmethod
    def from_affine(
        cls, X: FloatArray, px: FloatArray, w: FloatArray, depth: float, sign: float
    ) -> BatchCameras:
        """The least-squares affine camera x = A [X; 1] as a pinhole at `depth` × the
        points' RMS radius in front of their centroid, looking along ±(A₁ × A₂)."""
        M = X.shape[0]
        Xh = np.concatenate([X, np.ones((*X.shape[:-1], 1))], axis=-1)
        N = np.swapaxes(Xh * w[..., None], 1, 2) @ Xh + 1e-9 * np.eye(4)
        A = np.swapaxes(np.linalg.solve(N, np.swapaxes(Xh * w[..., None], 1, 2) @ px), 1, 2)
        n = np.cross(A[:, 0, :3], A[:, 1, :3])
        n = sign * n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-300)
        on = (w > 0).astype(float)
        total = np.maximum(on.sum(axis=1), 1.0)
        centroid = np.einsum("mn,mnd->md", on, X) / total[:, None]
        radius = np.sqrt(
            np.einsum("mn,mn->m", on, np.sum((X - centroid[:, None]) ** 2, -1)) / total
        )
        D0 = depth * np.maximum(radius, 1e-9)
        P = np.zeros((M, 3, 4))
        # depth = n·(X − X̄) + D0; x = (D0 A X̃ + x̄ n·(X − X̄)) / depth keeps x(X̄) = A X̄
        xbar = np.einsum("mij,mj->mi", A, np.concatenate([centroid, np.ones((M, 1))], axis=1))
        P[:, 2, :3] = n
        P[:, 2, 3] = D0 - np.einsum("mi,mi->m", n, centroid)
        P[:, :2] = D0[:, None, None] * A
        P[:, :2, :3] += xbar[:, :, None] * n[:, None, :]
        P[:, :2, 3] -= xbar * np.einsum("mi,mi->m", n, centroid)[:, None]
        c, s = intrinsics(P)
        ok = np.all(np.isfinite(c), axis=1) & np.isfinite(s) & (s > 0)
        c = np.where(ok[:, None], c, 0.0)
        s = np.where(ok, s, 1.0)
        return cls(normalise(P), np.zeros((M, 2)), c, s, c.copy())

    def in_front(self, X: FloatArray, w: FloatArray) -> BoolArray:
        """(M,) every point of weight > 0 has positive depth."""
        depth = np.einsum("mnj,mj->mn", X, self.P[:, 2, :3]) + self.P[:, 2, 3:4]
        return np.asarray(np.all((w <= 0) | (depth > 0), axis=1))

    @classmethod
    def from_dlt(cls, X: FloatArray, px: FloatArray, w: FloatArray) -> BatchCameras:
        """Start M cameras at their normalised DLT (k = 0, c = the principal point)."""
        P = dlt(X, px, w)
        c, s = intrinsics(P)
        bad = ~(np.all(np.isfinite(c), axis=1) & np.isfinite(s) & (s > 0))
        c = np.where(bad[:, None], 0.0, c)
        s = np.where(bad, 1.0, s)
        return cls(P, np.zeros((P.shape[0], 2)), c, s, c.copy())

    def select(self, rows: NDArray[np.intp] | BoolArray) -> BatchCameras:
        """The cameras `rows` (a copy)."""
        return BatchCameras(self.P[rows], self.k[rows], self.c[rows], self.s[rows], self.c0[rows])

    def put(self, rows: NDArray[np.intp] | BoolArray, other: BatchCameras) -> None:
        """Overwrite cameras `rows` with `other`'s."""
        self.P[rows], self.k[rows], self.c[rows] = other.P, other.k, other.c
        self.s[rows], self.c0[rows] = other.s, other.c0

    def project(self, X: FloatArray) -> FloatArray:
        """(M, N, 2) recorded images of X (M, N, 3)."""
        return distort(self.k, self.c, self.s, pinhole(self.P, X))

    def point_jacobian(self, X: FloatArray) -> FloatArray:
        """(M, N, 2, 3) px/mm."""
        return point_jacobian(self.P, self.k, self.c, self.s, X)

    def parameter_jacobian(self, X: FloatArray) -> FloatArray:
        """(M, N, 2, 16)."""
        return parameter_jacobian(self.P, self.k, self.c, self.s, X)

    def cost(self, X: FloatArray, px: FloatArray, w: FloatArray, sigma: FloatArray,
              huber: float, k_prior: float) -> FloatArray:  # fmt: skip
        """(M,) the robust cost: Huber on the residuals in units of σ, plus the prior."""
        r = (self.project(X) - px) / sigma[:, None, None] * (w > 0)[..., None]
        r = np.where(np.isfinite(r), r, 0.0)
        prior = self.k / k_prior
        return np.asarray(huber_cost(r, huber) + 0.5 * np.sum(prior**2, axis=1), dtype=float)

    def refine(
        self,
        X: FloatArray,
        px: FloatArray,
        w: FloatArray,
        sigma: FloatArray,
        steps: int = 1,
        huber: float = 1.5,
        k_prior: float = 1.0,
        distortion: bool = True,
    ) -> None:
        """Robust Gauss–Newton steps on every camera, in place.

        Args:
            X: (M, N, 3) points, mm; px: (M, N, 2) their images, px; w: (M, N) weights
                (0 = unused; a relative precision, 1 for a single frame).
            sigma: (M,) the pixel noise that scales the residuals, px.
            steps: Gauss–Newton steps.
            huber, k_prior: as `CalibrationSettings`.
            distortion: refine k too (else it stays where it is, 0 from a start).
        """
        used = (w > 0)[..., None] & np.isfinite(px)
        px0 = np.where(used, px, 0.0)
        for _ in range(steps):
            basis = tangent_basis(self.P, distortion)
            r = np.where(used, (self.project(X) - px0) / sigma[:, None, None], 0.0)
            omega = huber_weights(r, huber) * used * w[..., None]
            G = self.parameter_jacobian(X) / sigma[:, None, None, None]
            G = np.where(np.isfinite(G), G, 0.0)
            G2 = G.reshape(G.shape[0], -1, N_PARAMETERS)  # (M, 2N, 16)
            Gw = G2 * omega.reshape(G.shape[0], -1, 1)
            A16 = np.swapaxes(Gw, 1, 2) @ G2
            b16 = -(np.swapaxes(Gw, 1, 2) @ r.reshape(G.shape[0], -1, 1))[..., 0]
            A16[:, 12:14, 12:14] += np.eye(2) / k_prior**2
            b16[:, 12:14] -= self.k / k_prior**2
            A = np.swapaxes(basis, 1, 2) @ A16 @ basis
            b = np.einsum("mpi,mp->mi", basis, b16)
            scale = np.sqrt(np.maximum(np.einsum("mii->mi", A), 1e-300))
            An = A / scale[:, :, None] / scale[:, None, :] + 1e-10 * np.eye(A.shape[-1])
            delta = np.linalg.solve(An, (b / scale)[..., None])[..., 0] / scale
            step16 = np.einsum("mpi,mi->mp", basis, delta)
            before = self.cost(X, px0, w * used[..., 0], sigma, huber, k_prior)
            best, best_cost = self, before
            for fraction in (1.0, 0.5, 0.25):
                trial = self._moved(step16 * fraction)
                cost = trial.cost(X, px0, w * used[..., 0], sigma, huber, k_prior)
                better = np.isfinite(cost) & (cost < best_cost)
                best = best._where(better, trial)
                best_cost = np.where(better, cost, best_cost)
                if better.all():  # every camera improved: no shorter step needed
                    break
            self.P, self.k, self.c = best.P, best.k, best.c

    def _moved(self, step16: FloatArray) -> BatchCameras:
        P = normalise(self.P + step16[:, :12].reshape(-1, 3, 4))
        return BatchCameras(P, self.k + step16[:, 12:14], self.c + step16[:, 14:], self.s, self.c0)

    def _where(self, rows: BoolArray, other: BatchCameras) -> BatchCameras:
        r2, r3 = rows[:, None], rows[:, None, None]
        return BatchCameras(
            np.where(r3, other.P, self.P), np.where(r2, other.k, self.k),
            np.where(r2, other.c, self.c), self.s, self.c0,
        )  # fmt: skip

    def covariance(
        self, X: FloatArray, w: FloatArray, sigma: FloatArray, k_prior: float = 1.0,
        distortion: bool = True,
    ) -> FloatArray:  # fmt: skip
        """(M, 16, 16) covariance of (vec P, k, c) (c's rows zero: it is not estimated):
        the Gauss–Newton information of the points with weight w (M, N) at noise σ
        (M,), and the prior on k."""
        basis = tangent_basis(self.P, distortion)
        G = self.parameter_jacobian(X)
        G = np.where(np.isfinite(G), G, 0.0)
        G2 = G.reshape(G.shape[0], -1, N_PARAMETERS)
        Gw = G2 * np.repeat(w, 2, axis=1)[..., None]
        info16 = np.swapaxes(Gw, 1, 2) @ G2 / sigma[:, None, None] ** 2
        info16[:, 12:14, 12:14] += np.eye(2) / k_prior**2
        info = np.swapaxes(basis, 1, 2) @ info16 @ basis
        scale = np.sqrt(np.maximum(np.einsum("mii->mi", info), 1e-300))
        inv = np.linalg.pinv(info / scale[:, :, None] / scale[:, None, :], hermitian=True)
        cov_t = inv / scale[:, :, None] / scale[:, None, :]
        return np.asarray(basis @ cov_t @ np.swapaxes(basis, 1, 2), dtype=float)

    def image_covariance(self, cov: FloatArray, X: FloatArray) -> FloatArray:
        """(M, N, 2, 2) px²: the calibration's uncertainty seen at points X (M, N, 3)."""
        G = self.parameter_jacobian(X)
        return np.asarray(G @ cov[:, None] @ np.swapaxes(G, -1, -2), dtype=float)


def spread_ratios(X: FloatArray, w: FloatArray) -> FloatArray:
    """(M, 2) s₂/s₁ and s₃/s₁ of the weighted, centred points X (M, N, 3) (0 if none)."""
    total = np.maximum(w.sum(axis=1), 1e-300)
    centroid = np.einsum("mn,mnd->md", w, X) / total[:, None]
    d = X - centroid[:, None]
    S = np.einsum("mn,mni,mnj->mij", (w > 0).astype(float), d, d)
    ev = np.sqrt(np.clip(np.linalg.eigvalsh(S), 0.0, None))[:, ::-1]
    top = np.where(ev[:, 0] > 0, ev[:, 0], 1.0)
    return np.asarray(ev[:, 1:] / top[:, None] * (ev[:, :1] > 0), dtype=float)


def probes(X: FloatArray, w: FloatArray) -> FloatArray:
    """(M, 6, 3) centroid ± 2 s_i e_i of each camera's points (e_i their principal axes,
    s_i the standard deviation along e_i): where the tool has been, on each side of its
    path, the region `calibrate` asks the model to predict well."""
    on = (w > 0).astype(float)
    total = np.maximum(on.sum(axis=1), 1.0)
    centroid = np.einsum("mn,mnd->md", on, X) / total[:, None]
    d = X - centroid[:, None]
    S = np.einsum("mn,mni,mnj->mij", on, d, d) / total[:, None, None]
    var, axes = np.linalg.eigh(S)  # columns
    ax = np.swapaxes(axes, 1, 2) * 2.0 * np.sqrt(np.clip(var, 0.0, None))[:, :, None]
    return np.asarray(centroid[:, None] + np.concatenate([ax, -ax], axis=1), dtype=float)
