"""Cramér–Rao lower bounds on the 3D position error after n frames (evaluation only).

Both bounds take the true geometry as arrays (built from the simulator's cameras by the
caller); nothing here is available to a controller. Derivation: docs/estimators.md.

Affine model (what an uncalibrated method can know): image row ρ (one coordinate of one
camera, 2J rows) sees the tool at offset p_k = e + c_k from the target (c_k known moves)
and the target itself, with independent noise N(0, σ²):

    tool:  y_ρk = b_ρ + r_ρᵀ p_k,      target: t_ρk = b_ρ,

unknowns θ = (e ∈ R³ shared; r_ρ ∈ R³, b_ρ per row). The Fisher information of the
Gaussian model is Gᵀ G / σ² with G = ∂(mean)/∂θ. Per row the tool rows of G are
(p_kᵀ, 1, r_ρᵀ) in (r_ρ, b_ρ, e) and the target rows (0, 1, 0); the nuisance (r_ρ, b_ρ) of
different rows is disjoint, so the information on e is the sum over rows of the Schur
complements

    I_e = (1/σ²) Σ_ρ [ n_m r r ᵀ − Cᵀ N⁻¹ C ],
    N = [[Σ p pᵀ, Σ p], [Σ pᵀ, n_m + n_t]],   C = [Σ p rᵀ; n_m rᵀ],

(n_m tool frames, n_t target frames) and Cov(ê) ⪰ I_e⁻¹. The final position error
m_n − g = e + c_n differs from e by a known vector: it has the same bound.

Calibrated cameras (the oracle): the true projections π_j are known; only the tool's
offset o (m_k = o + c_k) and the target g are unknown; they share no frame noise, so

    Cov(m̂_n − ĝ) ⪰ σ² [ (Σ_k Σ_j A_jᵀ(m_k) A_j(m_k))⁻¹ + (n_t Σ_j A_jᵀ(g) A_j(g))⁻¹ ],

A_j(x) = ∂π_j/∂x (2×3, px/mm), the true local Jacobian.

Orientation (issue 11), calibrated cameras: the tool carries K points at known offsets r_k
(tool frame), the target K points s_k (target frame); each frame sees point k of a mark
at x + R r_k. The unknowns are each mark's pose perturbation (δx, δω) (base frame; the
known moves carry the tool's from frame to frame unchanged: rotations about the tool
point and translations commute with a base-frame perturbation of the start pose). A
point's image has the gradient A_j(x_k) [I, −[R r_k]×] (2×6), so

    I_tool = (1/σ²) Σ_frames Σ_j Σ_k Gᵀ G,   Cov(δω̂_tool) ⪰ [I_tool⁻¹]_ωω,

the target likewise over its frames, and the relative rotation δω_tool − δω_target
(the orientation error, to first order) has Cov ⪰ the sum of the two (they share no
frame noise). Knowing the cameras and the marks' layouts only adds information, so the
bound holds for any unbiased estimator that does not know them.

Orientation, affine model (the orientation's equivalent of the position's affine bound:
what an uncalibrated method can know). What such a method observes of a mark is its
K − 1 contrasts per camera (`core.orientation.contrasts`, Helmert: orthonormal rows, so
the noise stays independent N(0, σ²)); each contrast row ρ (one coordinate of one
contrast of one camera, 2J(K − 1) rows) is, to first order about the goal orientation,
affine in the tool's rotation vector ω_k relative to the target (ω_k = e + c_k, c_k the
known turns):

    tool:  y_ρk = b_ρ + r_ρᵀ ω_k,      target: t_ρk = b_ρ,

with (r_ρ, b_ρ) unknown per row: the position's affine model with contrast rows for image
rows and rotation vectors (degrees) for offsets, so `affine_bound` gives it, with
r_ρ = Σ_k C_ik A_j(x_k) (−[l_k]×)/(180/π) the true contrast Jacobian at the goal, px/deg
(the same gradient as `pose_information`; the mark's translation drops out of a contrast
of a parallel projection, and the pinhole's second-order remainder is neglected, as the
position's affine bound neglects the pinhole's curvature). It is larger than the
calibrated bound: the unknown rows are estimated from the same frames (the test turns'
frames mostly), which a calibrated method spends on the pose alone.

Self-calibration (issue 10): the cameras are pinholes with UNKNOWN projections P_j (3 × 4,
11 dof: the scale is a gauge), u = P_1·X̃ / P_3·X̃, v = P_2·X̃ / P_3·X̃ (X̃ = (X, 1), w =
P_3·X̃). The frame is the robot's with the origin at the tool's start: the tool frames sit
at the known positions X_k the servo reports (a shift of the frame is absorbed by the P_j),
the target at the unknown g. The unknowns are θ = (P_1 … P_J, g); the gradients of one
point's image are

    ∂(u, v)/∂vec P_j = (1/w) [[X̃ᵀ, 0, −u X̃ᵀ], [0, X̃ᵀ, −v X̃ᵀ]]      (2 × 12, row-major P),
    ∂(u, v)/∂X = (1/w) [[P_1 − u P_3], [P_2 − v P_3]]_{:, :3}        (the true A_j(X)).

Every row of the first is orthogonal to vec P_j (a scaled P_j projects alike), so the
information on P_j is singular along vec P_j and nowhere else for ≥ 6 points in general
position; the parameters orthogonal to it (an orthonormal basis Q_j, 12 × 11) are a minimal
parametrisation. The P_j of different cameras share no row, so with n_t target frames

    I_PP = Q_jᵀ [Σ_k J_P(X_k)ᵀ J_P(X_k) + n_t J_P(g)ᵀ J_P(g)] Q_j,
    I_Pg = n_t Q_jᵀ J_P(g)ᵀ A_j(g),    I_gg = n_t A_j(g)ᵀ A_j(g),
    Cov(ĝ) ⪰ σ² [Σ_j (I_gg − I_Pgᵀ I_PP⁻¹ I_Pg)]⁻¹.

The final residual m_n − g has m_n known in this frame, so this is its bound, CRB_self.
It is ⪰ the calibrated bound: the calibrated model is the sub-model P_j = P_j^true T(o)
with T(o) the shift by the unknown start o, and a sub-model's bound on the same quantity
is never larger. As the tool frames spread, I_PP grows without bound and CRB_self tends to
the calibrated bound's target term σ² (n_t Σ_j A_jᵀ A_j)⁻¹. The computation runs in
coordinates centred on the tool frames and scaled to unit spread (X' = (X − c)/s, P' =
P T, g' = (g − c)/s: the same images, Cov(ĝ) = s² Cov(ĝ')), P' scaled to unit norm (the
gauge), so I_PP is well conditioned in mm as in m.

Self-calibration with the cameras' usual constraints (issue 10): P_j = K_j R_j [I | −C_j]
with K = [[f, 0, c_x], [0, f, c_y], [0, 0, 1]] is a sub-model of the 11-dof one, θ_j of 9
dof (f, c_x, c_y, R_j's rotation vector, C_j: "square pixels", zero skew and unit aspect),
7 (c_x, c_y known: "known principal point") or 6 (K_j known: the extrinsics alone). The
computation is the one above with the gauge basis Q_j replaced by the tangent basis
∂vec P_j/∂θ_j (12 × n_θ, `pinhole_tangents`): J_θ = J_P ∂vec P/∂θ (the images do not see
a tangent's component along vec P_j, so none is removed). Nested sub-models, so CRB_cal ⪯
CRB_6 ⪯ CRB_7 ⪯ CRB_9 ⪯ CRB_self. The calibrated model is not the 6-dof one: it is the
sub-model of the 6-dof one in which every camera's rotation is known and all centres share
one unknown shift (C_j − o: the unknown start o seen from the cameras), 3 dof in all where
the 6-dof model has 6 per camera, so CRB_cal ⪯ CRB_6, strictly in general.

A covariance bound C becomes a bound on the mean distance through the Gaussian it
implies: E‖x‖ for x ~ N(0, C) (`mean_distance`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .core.orientation.views import skew
from .core.selfcal.batch import pinhole_jacobians
from .errors import ConfigError

__all__ = [
    "affine_bound",
    "calibrated_bound",
    "mean_distance",
    "nominal_offsets",
    "orientation_affine_bound",
    "orientation_bound",
    "pinhole_tangents",
    "pose_information",
    "self_calibration_bound",
]

FloatArray = NDArray[np.float64]


def nominal_offsets(
    after_tests_mm: FloatArray, test_moves: FloatArray, gain: float, n_frames: int
) -> tuple[FloatArray, FloatArray]:
    """Tool offsets from the target along the noise-free approach.

    Args:
        after_tests_mm: (B, 3) m − g when the test moves are done, mm.
        test_moves: (3, 3) D, columns, mm (made one after the other).
        gain: s; the noise-free loop contracts the error by (1 − s) per move.
        n_frames: iteration frames K.

    Returns:
        (B, 4, 3) the offsets at the four test-move frames (tool seen only) and
        (B, K, 3) at the iteration frames p_k = (1 − s)^k p_0 (tool and target seen).
    """
    cumulative = np.cumsum(test_moves.T, axis=0)  # P_1 − P_0, ..., P_3 − P_0
    start = after_tests_mm - cumulative[-1]
    tests = start[:, None, :] + np.concatenate([np.zeros((1, 3)), cumulative])[None]
    decay = (1.0 - gain) ** np.arange(n_frames)
    return tests, after_tests_mm[:, None, :] * decay[None, :, None]


def affine_bound(
    R: FloatArray, test_offsets: FloatArray, offsets: FloatArray, noise_px: float
) -> FloatArray:
    """Affine-model CRB on the position error for every n = 1..K iteration frames.

    Args:
        R: (B, J, 2, 3) the true affine parts (local Jacobians at the target), px/mm.
        test_offsets: (B, T, 3) tool offsets of frames where only the tool is seen, mm.
        offsets: (B, K, 3) tool offsets of the iteration frames (tool and target), mm.
        noise_px: σ, px.

    Returns:
        (B, K, 3, 3) the bound after n = 1..K iteration frames, mm².
    """
    B, K = offsets.shape[:2]
    r = R.reshape(B, -1, 3)  # (B, M, 3) rows
    M = r.shape[1]

    def sums(p: FloatArray) -> tuple[FloatArray, FloatArray]:
        return np.einsum("bki,bkj->bkij", p, p), p

    ppT_t, p_t = sums(test_offsets)
    ppT, p = sums(offsets)
    S_pp = ppT_t.sum(1)[:, None] + np.cumsum(ppT, axis=1)  # (B, K, 3, 3)
    S_p = p_t.sum(1)[:, None] + np.cumsum(p, axis=1)  # (B, K, 3)
    n_t = np.arange(1, K + 1, dtype=float)  # target frames
    n_m = test_offsets.shape[1] + n_t  # tool frames
    N = np.zeros((B, K, 4, 4))
    N[..., :3, :3] = S_pp
    N[..., :3, 3] = S_p
    N[..., 3, :3] = S_p
    N[..., 3, 3] = n_m + n_t
    N = np.broadcast_to(N[:, :, None], (B, K, M, 4, 4))
    C = np.zeros((B, K, M, 4, 3))
    C[..., :3, :] = np.einsum("bki,bmj->bkmij", S_p, r)
    C[..., 3, :] = n_m[None, :, None, None] * r[:, None]
    direct = n_m[None, :, None, None, None] * np.einsum("bmi,bmj->bmij", r, r)[:, None]
    schur = direct - np.swapaxes(C, -1, -2) @ np.linalg.solve(N, C)
    info = schur.sum(axis=2)  # per unit pixel variance
    return np.asarray(np.linalg.inv(info) * noise_px**2, dtype=float)


def calibrated_bound(
    jacobian_at: FloatArray,
    tool_jacobians: FloatArray,
    target_frames: FloatArray,
    noise_px: float,
) -> FloatArray:
    """Calibrated-camera CRB on the position error.

    Args:
        jacobian_at: (B, J, 2, 3) true local Jacobians at the target, px/mm.
        tool_jacobians: (B, T + K, J, 2, 3) true Jacobians at each tool frame (the T
            tool-only frames first), px/mm.
        target_frames: (K,) frame counts n_t of target frames to evaluate at.
        noise_px: σ, px.

    Returns:
        (B, K', 3, 3) mm², for each entry of `target_frames` (K' of them), using the
        first T + n_t tool frames.
    """
    n_targets = np.asarray(target_frames, dtype=int)
    T = tool_jacobians.shape[1] - int(n_targets.max())
    A_g = np.einsum("bjui,bjuk->bik", jacobian_at, jacobian_at)
    per_frame = np.einsum("btjui,btjuk->btik", tool_jacobians, tool_jacobians)
    cumulative = np.cumsum(per_frame, axis=1)
    info_m = cumulative[:, T + n_targets - 1]
    info_g = n_targets[None, :, None, None] * A_g[:, None]
    cov = np.linalg.inv(info_m) + np.linalg.inv(info_g)
    return np.asarray(cov * noise_px**2, dtype=float)


def _pinhole_gradients(P: FloatArray, X: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The gradients of the pinhole images of points X (B, N, 3) under every camera's P
    (B, J, 3, 4) with respect to vec P (row-major, (B, N, J, 2, 12)) and to X ((B, N, J,
    2, 3)), module docstring (`core.selfcal.batch.pinhole_jacobians`)."""
    B, J, N = P.shape[0], P.shape[1], X.shape[1]
    points = np.broadcast_to(X[:, None], (B, J, N, 3)).reshape(B * J, N, 3)
    J_P, J_X = pinhole_jacobians(P.reshape(B * J, 3, 4), points)
    return (
        np.moveaxis(J_P.reshape(B, J, N, 2, 12), 2, 1),
        np.moveaxis(J_X.reshape(B, J, N, 2, 3), 2, 1),
    )


PINHOLE_MODELS = {"square-pixels": 9, "known-principal-point": 7, "known-intrinsics": 6}
"""The constrained pinholes of `pinhole_tangents` and their dof per camera."""


def pinhole_tangents(
    intrinsics: FloatArray, rotation: FloatArray, centre_mm: FloatArray, model: str
) -> FloatArray:
    """∂P/∂θ of P = K R [I | −C] at the true θ, for a constrained pinhole (module docstring).

    θ = (f, c_x, c_y, ω, C) for "square-pixels" (9), (f, ω, C) for "known-principal-point"
    (7), (ω, C) for "known-intrinsics" (6); ω the rotation vector of R → exp([ω]×) R (a
    turn in the camera's frame; any other parametrisation of the rotation spans the same
    tangents and gives the same bound), px per px, px per rad, px per mm.

    Args:
        intrinsics: (..., 3, 3) K with zero skew, unit aspect and K₃₃ = 1, px.
        rotation: (..., 3, 3) world-to-camera R.
        centre_mm: (..., 3) optical centre C, mm.
        model: a key of `PINHOLE_MODELS`.

    Returns:
        (..., 3, 4, n_θ) ∂P/∂θ_i in the last axis.
    """
    if model not in PINHOLE_MODELS:
        raise ConfigError("pinhole model", model, "one of " + ", ".join(PINHOLE_MODELS))
    K, R, C = (np.asarray(a, dtype=float) for a in (intrinsics, rotation, centre_mm))
    if not np.allclose(K[..., [0, 1, 2, 2], [1, 0, 0, 1]], 0.0) or not np.allclose(
        K[..., 0, 0], K[..., 1, 1]
    ):
        raise ConfigError("intrinsics", K.tolist(), "zero skew and unit aspect")
    extrinsic = np.concatenate([R, -(R @ C[..., None])], axis=-1)  # R [I | −C]
    eye = np.eye(3)
    tangents = []
    if model != "known-intrinsics":
        tangents.append(np.diag([1.0, 1.0, 0.0]) @ extrinsic)  # f
    if model == "square-pixels":
        tangents += [np.outer(eye[i], eye[2]) @ extrinsic for i in (0, 1)]  # c_x, c_y
    for i in range(3):  # ω_i: K [e_i]× R [I | −C]
        tangents.append(K @ skew(eye[i]) @ extrinsic)
    for i in range(3):  # C_i: K R [0 | −e_i]
        column = -(K @ R @ eye[i])
        tangents.append(np.concatenate([np.zeros_like(R), column[..., None]], axis=-1))
    return np.stack(np.broadcast_arrays(*tangents), axis=-1)


def self_calibration_bound(
    projections: FloatArray,
    tool_points_mm: FloatArray,
    target_mm: FloatArray,
    target_frames: FloatArray,
    noise_px: float,
    tangents: FloatArray | None = None,
) -> FloatArray:
    """Self-calibration CRB on the position error: the cameras' P_j unknown (module
    docstring), the frames those of `calibrated_bound`.

    Args:
        projections: (B, J, 3, 4) the true projections P_j, px (any scale; any frame the
            points share: the bound does not depend on the frame's origin).
        tool_points_mm: (B, T + K, 3) the tool's true positions in each tool frame (the T
            tool-only frames first), mm.
        target_mm: (B, 3) the target g, mm.
        target_frames: (K',) frame counts n_t of target frames to evaluate at; the tool
            frames used are the first T + n_t (as `calibrated_bound`).
        noise_px: σ, px.
        tangents: (B, J, 3, 4, n_θ) ∂P_j/∂θ_j at `projections` (`pinhole_tangents`) for
            a constrained pinhole; None: P_j free (11 dof).

    Returns:
        (B, K', 3, 3) the bound on Cov(ĝ) = Cov(m_n − ĝ), mm².
    """
    n_targets = np.asarray(target_frames, dtype=int)
    T = tool_points_mm.shape[1] - int(n_targets.max())
    centre = tool_points_mm.mean(axis=1)  # (B, 3)
    spread = np.sqrt(((tool_points_mm - centre[:, None]) ** 2).sum(-1).mean(-1))  # (B,)
    shift = np.zeros((len(centre), 4, 4))
    shift[:, :3, :3] = spread[:, None, None] * np.eye(3)
    shift[:, :3, 3] = centre
    shift[:, 3, 3] = 1.0
    P = np.einsum("bjri,bik->bjrk", projections, shift)
    norm = np.linalg.norm(P, axis=(-2, -1), keepdims=True)
    P = P / norm
    X = (tool_points_mm - centre[:, None]) / spread[:, None, None]
    g = (target_mm - centre) / spread[:, None]
    if tangents is None:  # the 11 directions orthogonal to the gauge vec P_j
        Q = np.swapaxes(np.linalg.svd(P.reshape(*P.shape[:2], 1, 12))[2][..., 1:, :], -1, -2)
    else:  # the same map as P's, then an orthonormal basis of their span (conditioning)
        moved = np.einsum("bjrin,bik->bjrkn", tangents, shift) / norm[..., None]
        Q = np.linalg.svd(moved.reshape(*P.shape[:2], 12, -1), full_matrices=False)[0]
    J_tool, _ = _pinhole_gradients(P, X)  # (B, T + K, J, 2, 12)
    J_tool = J_tool @ Q[:, None]  # (B, T + K, J, 2, n), n = 11 or n_θ
    J_Pg, A = (a[:, 0] for a in _pinhole_gradients(P, g[:, None]))  # (B, J, 2, 12), (B, J, 2, 3)
    J_Pg = J_Pg @ Q
    per_frame = np.einsum("btjui,btjuk->btjik", J_tool, J_tool)
    tool_info = np.cumsum(per_frame, axis=1)[:, T + n_targets - 1]  # (B, K', J, n, n)
    n = n_targets[None, :, None, None, None].astype(float)
    I_PP = tool_info + n * np.einsum("bjui,bjuk->bjik", J_Pg, J_Pg)[:, None]
    I_Pg = n * np.einsum("bjui,bjuk->bjik", J_Pg, A)[:, None]
    I_gg = n * np.einsum("bjui,bjuk->bjik", A, A)[:, None]
    schur = I_gg - np.swapaxes(I_Pg, -1, -2) @ np.linalg.solve(I_PP, I_Pg)
    cov = np.linalg.inv(schur.sum(axis=2))
    return np.asarray(cov * (noise_px * spread[:, None, None, None]) ** 2, dtype=float)


def mean_distance(cov: FloatArray, step: float = 0.5) -> FloatArray:
    """E‖x‖ for x ~ N(0, cov), by a one-dimensional integral (no sampling).

    With λ_i the eigenvalues of cov, ‖x‖² = Q = Σ_i λ_i z_i², z ~ N(0, I₃). From
    √Q = (2√π)⁻¹ ∫₀^∞ (1 − e^{−tQ}) t^{−3/2} dt and the chi-square transform
    E e^{−tQ} = Π_i (1 + 2tλ_i)^{−1/2},

        E‖x‖ = (2√π)⁻¹ ∫ (1 − Π_i (1 + 2λ_i e^u)^{−1/2}) e^{−u/2} du   (t = e^u),

    an analytic integrand in a strip of half-width π around the real axis that decays
    exponentially both ways, so the trapezoid rule on u ∈ [−45, 45] with step h has an
    error of order e^{−2π²/h} (1e-17 for h = 0.5), for eigenvalues from 1e-12 to 1e12.

    Args:
        cov: (..., 3, 3) covariances, mm².
        step: trapezoid step in u.

    Returns:
        (...) mean distances, mm.
    """
    lam = np.clip(np.linalg.eigvalsh(cov), 0.0, None)
    u = np.arange(-45.0, 45.0 + step, step)
    t = np.exp(u)
    log_mgf = -0.5 * np.log1p(2.0 * lam[..., None, :] * t[:, None]).sum(axis=-1)
    integrand = -np.expm1(log_mgf) * np.exp(-u / 2)
    return np.asarray(integrand.sum(axis=-1) * step / (2.0 * np.sqrt(np.pi)), dtype=float)


def pose_information(jacobians: FloatArray, levers_mm: FloatArray) -> FloatArray:
    """Fisher information of one frame about a mark's pose (δx mm, δω rad), per σ² = 1.

    Args:
        jacobians: (..., J, K, 2, 3) true image Jacobians at the K points, px/mm.
        levers_mm: (..., K, 3) the points relative to the mark's origin, base frame, mm.

    Returns:
        (..., 6, 6) Σ_j Σ_k Gᵀ G with G = A_jk [I, −[l_k]×], px² per unit.
    """
    lever = -skew(levers_mm)  # (..., K, 3, 3)
    eye = np.broadcast_to(np.eye(3), lever.shape)
    basis = np.concatenate([eye, lever], axis=-1)  # (..., K, 3, 6)
    G = np.einsum("...jkui,...kil->...jkul", jacobians, basis)
    return np.asarray(np.einsum("...jkui,...jkul->...il", G, G), dtype=float)


def orientation_bound(
    tool_information: FloatArray,
    target_information: FloatArray,
    target_frames: FloatArray,
    noise_px: float,
) -> FloatArray:
    """Calibrated-camera CRB on the orientation error (module docstring), degrees².

    Args:
        tool_information: (B, T + K, 6, 6) `pose_information` of the tool in each tool
            frame (the T test-move frames first).
        target_information: (B, 6, 6) `pose_information` of the target in one frame.
        target_frames: (K',) frame counts n_t to evaluate at; the tool's information of
            the first T + n_t frames is used (as `calibrated_bound`).
        noise_px: σ, px.

    Returns:
        (B, K', 3, 3) the bound on the covariance of the rotation error vector, deg².
    """
    n_targets = np.asarray(target_frames, dtype=int)
    T = tool_information.shape[1] - int(n_targets.max())
    info_tool = np.cumsum(tool_information, axis=1)[:, T + n_targets - 1]
    info_target = n_targets[None, :, None, None] * target_information[:, None]
    cov = np.linalg.inv(info_tool)[..., 3:, 3:] + np.linalg.inv(info_target)[..., 3:, 3:]
    return np.asarray(cov * noise_px**2 * np.rad2deg(1.0) ** 2, dtype=float)


def orientation_affine_bound(
    jacobians: FloatArray,
    levers_mm: FloatArray,
    contrast: FloatArray,
    test_turns_deg: FloatArray,
    turns_deg: FloatArray,
    noise_px: float,
) -> FloatArray:
    """Affine-model CRB on the orientation error (module docstring) for n = 1..K frames.

    Args:
        jacobians: (B, J, K, 2, 3) true image Jacobians at the target mark's K points, px/mm.
        levers_mm: (B, K, 3) those points relative to the mark's origin, base frame, mm.
        contrast: (K − 1, K) the contrasts (orthonormal rows summing to zero).
        test_turns_deg: (B, T, 3) the tool's rotation vector relative to the target (base
            frame, deg) in the T frames where only the tool is seen (the test turns').
        turns_deg: (B, n, 3) the same in the n iteration frames (tool and target seen).
        noise_px: σ, px.

    Returns:
        (B, n, 3, 3) the bound on the covariance of the rotation error vector, deg².
    """
    C = np.asarray(contrast, dtype=float)
    if not np.allclose(C @ C.T, np.eye(C.shape[0]), atol=1e-9):
        raise ConfigError("contrast", C.tolist(), "orthonormal rows (white contrast noise)")
    point_rows = np.einsum("bjkui,bkil->bjkul", jacobians, -skew(levers_mm))  # px/rad
    rows = np.einsum("ik,bjkul->bjiul", C, point_rows) * (np.pi / 180.0)  # px/deg
    B = rows.shape[0]
    return affine_bound(rows.reshape(B, -1, 2, 3), test_turns_deg, turns_deg, noise_px)
