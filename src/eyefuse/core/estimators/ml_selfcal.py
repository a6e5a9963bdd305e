"""The maximum-likelihood self-calibrating estimator (`ml-selfcal`, issue 10, docs/selfcal.md).

It is to CRB_self (`bounds.self_calibration_bound`) what the calibrated oracle
(`baselines.calibrated`) is to CRB_cal: the maximum-likelihood estimate for that bound's
model. θ = (P_1 … P_J, g): every camera's 3 × 4 projection unknown (11 dof: ‖P₃[:3]‖ = 1
is the gauge, `selfcal.batch.tangent_basis`), the target g unknown, the tool at the known
positions X_k (the moves the servo reports and the test-move and tour poses `test_poses`
hands over, relative to the start exactly as the oracle uses them), no distortion:

    θ̂ = argmin Σ_k Σ_j w_kj ‖x_kj − π(P_j, X_k)‖² + Σ_j N_j ‖b̄_j − π(P_j, g)‖²,

b̄_j the target's mean image over its N_j frames (`StaticTarget`: a sufficient statistic
for a static target), p̂ = X_n − ĝ. Levenberg–Marquardt over all the tool's frames every
frame: the cameras couple only through g, so the normal equations are an arrow (one
11 × 11 block per camera, 3 × 3 for g) solved by eliminating the cameras (a Schur
complement per camera, as the bound does), vectorised over runs and cameras. Each camera
starts from its normalised DLT (`selfcal.batch.dlt`), g from km-rls's estimate; every
later frame starts from the last solution. The positions are centred on the first
solve's centroid (the P_j absorb the shift) so that the normal matrices stay well
conditioned.

Where the solve is not determined (a run with fewer than two cameras that have
`CalibrationSettings.min_points` points spread in 3-D, or a singular Schur complement),
the estimate is km-rls's (s = 1, R̂ from the tour's poses, as in `selfcal`), which sees
every frame either way.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from ..selfcal.batch import (
    dlt,
    normalise,
    pinhole,
    pinhole_jacobians,
    spread_ratios,
    tangent_basis,
)
from ..selfcal.calibrate import CalibrationSettings
from .base import Estimate, Estimator, FloatArray, Frame
from .perspective import judge_affine
from .rls import KnownMotionRLS
from .target_filter import StaticTarget

__all__ = ["MaximumLikelihoodSelfCalibration"]


def _project(P: FloatArray, X: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Images (M, N, 2), parameter Jacobians (M, N, 2, 12) and point Jacobians (M, N, 2, 3)
    of points X (M, N, 3) through P (M, 3, 4), no distortion."""
    G, A = pinhole_jacobians(P, X)
    return pinhole(P, X), G, A


class MaximumLikelihoodSelfCalibration(Estimator):
    """ML estimate of the target with the cameras unknown (module docstring).

    Args:
        start_iterations: Levenberg–Marquardt steps the first time a run is solved.
        iterations: steps per frame after that (warm start).
        prior_noise_px: σ₀ for the covariance before the target's scatter tells, px.
        consistency_p: tail probability of the fit's χ² below which a warm start is taken
            as stuck and the run solved again from the DLT (as `selfcal`'s).
    """

    def __init__(
        self,
        start_iterations: int = 20,
        iterations: int = 3,
        prior_noise_px: float = 2.0,
        consistency_p: float = 1e-4,
    ) -> None:
        self.start_iterations = start_iterations
        self.consistency_p = consistency_p
        self.iterations = iterations
        self.prior_noise_px = prior_noise_px
        self.determinacy = CalibrationSettings()

    def reset(self, n_runs: int, n_cameras: int) -> None:
        super().reset(n_runs, n_cameras)
        B, J = n_runs, n_cameras
        self.affine = KnownMotionRLS()
        self.affine.reset(B, J)
        self.target = StaticTarget(B, J, self.prior_noise_px)
        self.c = np.zeros((B, 3))  # the known moves since the first frame, mm
        self._at: list[FloatArray] = []  # the tool's positions (B, 3),
        self._px: list[FloatArray] = []  # its images (B, J, 2) (0 where unseen),
        self._w: list[FloatArray] = []  # and their weights (B, J)
        self.P = np.full((B, J, 3, 4), np.nan)  # the last solution, centred frame
        self.g = np.full((B, 3), np.nan)  # (the target, centred frame)
        self.centre = np.full((B, 3), np.nan)
        self.solved = np.zeros(B, dtype=bool)  # runs with a solution to warm-start from
        self.used = np.zeros(B, dtype=bool)  # this frame's estimate is the ML one
        self.affine_chi2, self.affine_dof = np.zeros(B), np.zeros(B)  # km-rls's innovations
        self.affine_rejected = np.zeros(B, dtype=bool)
        self.trusted = np.zeros(B, dtype=bool)  # the ML estimate has been as determined as km-rls's
        self.spread_ratio = np.full(B, np.nan)  # tr Cov(ML) / tr Cov(km-rls), this frame
        self._lambda = np.full(B, 1e-3)
        self.restarts = 0  # warm starts found stuck and solved again from the DLT

    def new_test_moves(
        self, H: FloatArray, D: FloatArray, moved_mm: FloatArray, goal_shift_px: FloatArray
    ) -> None:
        super().new_test_moves(H, D, moved_mm, goal_shift_px)
        self.affine.new_test_moves(H, D, moved_mm, goal_shift_px)
        self.c = self.c + moved_mm

    def test_poses(
        self, offsets_mm: FloatArray, tool_px: FloatArray, valid: NDArray[np.bool_]
    ) -> None:
        for offset, px, seen in zip(offsets_mm, tool_px, valid, strict=True):
            self._add_tool(self.c + offset, px, np.asarray(seen, dtype=float))
        if len(offsets_mm) > 4:  # more than the test moves' poses: a better R̂ for km-rls
            self.affine.refit_jacobian(offsets_mm, tool_px, valid)

    def _add_tool(self, at_mm: FloatArray, px: FloatArray, weights: FloatArray) -> None:
        placed: NDArray[np.bool_] = np.asarray(np.isfinite(at_mm).all(axis=-1))
        ok = (weights > 0) & np.isfinite(px).all(axis=-1) & placed[:, None]
        self._at.append(np.where(np.isfinite(at_mm), at_mm, 0.0))
        self._px.append(np.where(ok[..., None], px, 0.0))
        self._w.append(np.where(ok, weights, 0.0))

    def update(self, frame: Frame) -> Estimate:
        self.c = self.c + frame.moved_mm
        self._add_tool(self.c, frame.tool_px, frame.weights)
        target_px = frame.goal_px if frame.target_px is None else frame.target_px
        offset = np.zeros(3) if frame.goal_offset_mm is None else np.asarray(frame.goal_offset_mm)
        seen = (frame.weights > 0) & np.isfinite(target_px).all(axis=-1)
        self.target.add(np.where(seen[..., None], target_px, 0.0), np.where(seen, 1.0, 0.0))
        affine = self.affine.update(frame)
        self.affine_chi2, self.affine_dof, beyond = judge_affine(
            self.affine, self.affine_chi2, self.affine_dof, self.consistency_p
        )
        self.affine_rejected |= beyond
        guess = self.c - affine.error_mm - offset  # where km-rls puts the target
        g, info, ok = self._solve(guess)
        self.used = ok
        p = self.c - g - offset
        safe = np.where(ok[:, None, None], info, np.eye(3))
        cov = np.linalg.inv(safe) * self.target.noise_var_px2[:, None, None]
        if affine.covariance_mm2 is not None:
            # the better determined of the two estimates of the same p: early on the
            # perspective is barely determined (11 poses for 11 unknowns a camera) and
            # the ML estimate can be metres off; km-rls's is not
            spread_ml = np.trace(cov, axis1=1, axis2=2)
            spread_affine = np.trace(affine.covariance_mm2, axis1=1, axis2=2)
            self.spread_ratio = spread_ml / spread_affine
            # once it is, it stays the ML's: the information only grows with the frames,
            # and km-rls's stated covariance leaves out its model's error (at the end of
            # 3 m 30° runs it was 0.6-1.8 x the ML's); so does a run where km-rls's own
            # model is rejected by its innovations (`perspective.judge_affine`, as
            # `selfcal`): there its covariance says nothing of its bias
            determined = np.nan_to_num(spread_ml, nan=np.inf) <= np.nan_to_num(
                spread_affine, nan=np.inf
            )
            determined |= self.affine_rejected
            self.trusted |= ok & determined
            ok = ok & self.trusted
            cov = np.where(ok[:, None, None], cov, affine.covariance_mm2)
        self.used = ok
        error = np.where(ok[:, None], p, affine.error_mm)
        est = Estimate.from_error(error, self.D, cov)
        return Estimate(est.xi, est.error_mm, est.covariance_mm2, ok.astype(np.int8), None)

    def _solve(self, guess: FloatArray) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
        """ĝ (B, 3) in the robot's frame, the Schur complement (B, 3, 3) px²/mm² (its
        information per σ²) and where the ML solution is used (B,)."""
        B, J = self.n_runs, self.n_cameras
        X = np.stack(self._at, 1)  # (B, K, 3)
        x, w = np.stack(self._px, 1), np.stack(self._w, 1)  # (B, K, J, 2), (B, K, J)
        K = X.shape[1]
        new = ~self.solved
        if new.any():
            self.centre[new] = np.einsum("bk,bki->bi", np.ones((B, K)), X)[new] / K
        Xc = X - self.centre[:, None]
        # per camera, (B·J, K, ...)
        Xm = np.repeat(Xc[:, None], J, axis=1).reshape(B * J, K, 3)
        xm = np.swapaxes(x, 1, 2).reshape(B * J, K, 2)
        wm = np.swapaxes(w, 1, 2).reshape(B * J, K)
        enough = (wm > 0).sum(axis=1) >= self.determinacy.min_points
        spread_ok = np.all(spread_ratios(Xm, wm) >= self.determinacy.min_spread, axis=1)
        camera_ok = (enough & spread_ok).reshape(B, J) & (self.target.count > 0)
        runs_ok = camera_ok.sum(axis=1) >= 2
        start = runs_ok & ~self.solved
        P0 = None
        if start.any():
            P0 = self._dlt(Xm, xm, wm, camera_ok)
            self.P[start] = P0[start]
            self.g[start] = (guess - self.centre)[start]
            self._lambda[start] = 1e-3
        active = runs_ok & np.isfinite(self.g).all(axis=1) & np.isfinite(self.P).all((1, 2, 3))
        n_steps = np.where(start, self.start_iterations, self.iterations)
        info = np.tile(np.eye(3), (B, 1, 1))
        ok = np.zeros(B, dtype=bool)
        if not active.any():
            return np.full((B, 3), np.nan), info, ok
        rows = np.flatnonzero(active)
        use = camera_ok[rows]
        problem = (Xm.reshape(B, J, K, 3)[rows], xm.reshape(B, J, K, 2)[rows],
                   wm.reshape(B, J, K)[rows] * use[..., None], use,
                   self.target.count[rows] * use, self.target.mean_px[rows])  # fmt: skip
        P, g, lam, cost = self._lm(self.P[rows], self.g[rows], self._lambda[rows], problem,
                                   n_steps[rows])  # fmt: skip
        # a warm start that fits the frames worse than chance allows (χ² of the residuals
        # beyond its 1 − `consistency_p` quantile) is stuck: start again from the DLT
        used_points = (problem[2] > 0).sum(axis=(1, 2)) + (problem[4] > 0).sum(axis=1)
        dof = np.maximum(2 * used_points - 11 * use.sum(axis=1) - 3, 1)
        sigma2 = self.target.noise_var_px2[rows]
        stuck = ~start[rows] & ~(cost <= chi2.isf(self.consistency_p, dof) * sigma2)
        if stuck.any():
            P0 = self._dlt(Xm, xm, wm, camera_ok) if P0 is None else P0
            sub = np.flatnonzero(stuck)
            part = tuple(a[sub] for a in problem)
            P1, g1, lam1, cost1 = self._lm(
                P0[rows[sub]], (guess - self.centre)[rows[sub]], np.full(len(sub), 1e-3),
                part, np.full(len(sub), self.start_iterations),
            )  # fmt: skip
            better = cost1 < cost[sub]
            keep = sub[better]
            P[keep], g[keep], lam[keep], cost[keep] = (
                P1[better],
                g1[better],
                lam1[better],
                cost1[better],
            )
            self.restarts += len(sub)
        S = self._schur(P, g, *problem)[0]
        ev = np.linalg.eigvalsh(S)
        good = np.isfinite(ev).all(axis=1) & (ev[:, 0] > 1e-9 * np.maximum(ev[:, -1], 1e-300))
        good &= np.isfinite(g).all(axis=1)
        self.P[rows], self.g[rows], self._lambda[rows] = P, g, lam
        self.solved[rows] = True
        ok[rows] = good
        info[rows] = np.where(good[:, None, None], S, np.eye(3))
        out = np.full((B, 3), np.nan)
        out[rows] = g + self.centre[rows]
        return out, info, ok

    def _dlt(
        self, Xm: FloatArray, xm: FloatArray, wm: FloatArray, camera_ok: NDArray[np.bool_]
    ) -> FloatArray:
        """(B, J, 3, 4) every camera's normalised DLT from its tool frames (a finite
        placeholder for a camera left out)."""
        B, J = camera_ok.shape
        P0 = dlt(Xm, xm, wm * camera_ok.reshape(-1, 1)).reshape(B, J, 3, 4)
        dummy = np.eye(3, 4) + np.eye(3, 4, 1)
        return np.where(camera_ok[..., None, None] & np.isfinite(P0), P0, dummy)

    def _lm(
        self, P: FloatArray, g: FloatArray, lam: FloatArray, problem: tuple[Any, ...],
        n_steps: NDArray[np.int64],
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:  # fmt: skip
        """Levenberg–Marquardt from (P, g), n_steps per run: P, g, λ and the cost."""
        cost = self._cost(P, g, *problem)
        for step in range(int(n_steps.max(initial=0))):
            going = step < n_steps
            dP, dg, _ = self._step(P, g, lam, *problem)
            P_new = self._retract(P, dP)
            g_new = g + dg
            new_cost = self._cost(P_new, g_new, *problem)
            better = going & np.isfinite(new_cost) & (new_cost <= cost)
            P = np.where(better[:, None, None, None], P_new, P)
            g = np.where(better[:, None], g_new, g)
            cost = np.where(better, new_cost, cost)
            lam = np.where(better, np.maximum(lam / 3.0, 1e-9), np.where(going, lam * 4.0, lam))
        return P, g, lam, cost

    def _retract(self, P: FloatArray, dP: FloatArray) -> FloatArray:
        """P + dP renormalised to ‖P₃[:3]‖ = 1 (the gauge), (R, J, 3, 4)."""
        R, J = P.shape[:2]
        return normalise((P + dP).reshape(R * J, 3, 4)).reshape(R, J, 3, 4)

    def _residuals(
        self, P: FloatArray, g: FloatArray, X: FloatArray, x: FloatArray
    ) -> tuple[FloatArray, ...]:
        """Tool residuals (R·J, K, 2) with Jacobians; target residuals (R·J, 1, 2) with
        their parameter and point Jacobians."""
        R, J, K = X.shape[:3]
        Pm = P.reshape(R * J, 3, 4)
        px, G, _ = _project(Pm, X.reshape(R * J, K, 3))
        gm = np.repeat(g[:, None], J, axis=1).reshape(R * J, 1, 3)
        pg, Gg, Ag = _project(Pm, gm)
        return x.reshape(R * J, K, 2) - px, G, pg, Gg, Ag

    def _cost(
        self, P: FloatArray, g: FloatArray, X: FloatArray, x: FloatArray, w: FloatArray,
        use: NDArray[np.bool_], count: FloatArray, mean: FloatArray,
    ) -> FloatArray:  # fmt: skip
        """(R,) the objective (module docstring), inf where a used point is behind a camera."""
        R, J, K = X.shape[:3]
        r, _, pg, _, _ = self._residuals(P, g, X, x)
        tool = np.where(w.reshape(R * J, K) > 0, np.sum(r**2, axis=-1), 0.0)
        rg = mean.reshape(R * J, 1, 2) - pg
        target = np.where(count.reshape(-1) > 0, np.sum(rg[:, 0] ** 2, axis=-1), 0.0)
        total = tool.sum(axis=1) + count.reshape(-1) * target
        total = np.where(np.isfinite(total), total, np.inf)
        return np.asarray(total.reshape(R, J).sum(axis=1), dtype=float)

    def _schur(
        self, P: FloatArray, g: FloatArray, X: FloatArray, x: FloatArray, w: FloatArray,
        use: NDArray[np.bool_], count: FloatArray, mean: FloatArray,
        lam: FloatArray | None = None,
    ) -> tuple[FloatArray, ...]:  # fmt: skip
        """The arrow's blocks at (P, g) and its Schur complement S (R, 3, 3) on g."""
        R, J, K = X.shape[:3]
        r, G, pg, Gg, Ag = self._residuals(P, g, X, x)
        basis = tangent_basis(P.reshape(R * J, 3, 4), distortion=False)[:, :12]  # (M, 12, 11)
        wm = w.reshape(R * J, K)
        good = (wm > 0) & np.isfinite(r).all(-1) & np.isfinite(G).all((-1, -2))
        G = np.where(good[..., None, None], G, 0.0) @ basis[:, None]  # (M, K, 2, 11)
        r = np.where(good[..., None], r, 0.0)
        wm = np.where(good, wm, 0.0)
        count = count.reshape(-1)
        Gg = np.nan_to_num(Gg[:, 0]) @ basis  # (M, 2, 11)
        Ag = np.nan_to_num(Ag[:, 0])  # (M, 2, 3)
        rg = np.nan_to_num(mean.reshape(R * J, 2) - pg[:, 0])
        U = (
            np.einsum("mk,mkui,mkuj->mij", wm, G, G)
            + count[:, None, None] * np.swapaxes(Gg, 1, 2) @ Gg
        )
        Wb = count[:, None, None] * np.swapaxes(Gg, 1, 2) @ Ag  # (M, 11, 3)
        V = count[:, None, None] * np.swapaxes(Ag, 1, 2) @ Ag
        e = np.einsum("mk,mkui,mku->mi", wm, G, r) + count[:, None] * np.einsum(
            "mui,mu->mi", Gg, rg
        )
        eg = count[:, None] * np.einsum("mui,mu->mi", Ag, rg)
        scale = np.sqrt(np.maximum(np.einsum("mii->mi", U), 1e-300))  # Jacobi
        Us = U / scale[:, :, None] / scale[:, None, :]
        ridge = np.full(R, 1e-12) if lam is None else lam  # an unseen direction stays put
        Us = Us + np.repeat(ridge, J)[:, None, None] * np.eye(11)
        Us = np.where(use.reshape(-1)[:, None, None], Us, np.eye(11))
        rhs = np.concatenate([Wb, e[..., None]], axis=2) / scale[:, :, None]
        Us = np.where(np.isfinite(Us), Us, 0.0) + 1e-300 * np.eye(11)
        try:
            sol = np.linalg.solve(Us, rhs) / scale[:, :, None]  # U⁻¹ [W e]
        except np.linalg.LinAlgError:
            sol = np.linalg.pinv(Us, hermitian=True) @ rhs / scale[:, :, None]
        sol = np.where(use.reshape(-1)[:, None, None], sol, 0.0)
        UiW, Uie = sol[..., :3], sol[..., 3]
        S = (V - np.swapaxes(Wb, 1, 2) @ UiW).reshape(R, J, 3, 3).sum(axis=1)
        rhs_g = (eg - np.einsum("mia,mi->ma", Wb, Uie)).reshape(R, J, 3).sum(axis=1)
        return S, rhs_g, UiW, Uie, basis

    def _step(
        self, P: FloatArray, g: FloatArray, lam: FloatArray, X: FloatArray, x: FloatArray,
        w: FloatArray, use: NDArray[np.bool_], count: FloatArray, mean: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:  # fmt: skip
        """One damped Gauss–Newton step (dP (R, J, 3, 4), dg (R, 3)) and S."""
        R, J = P.shape[:2]
        S, rhs_g, UiW, Uie, basis = self._schur(P, g, X, x, w, use, count, mean, lam)
        Sd = S + lam[:, None, None] * np.einsum("rii->ri", S)[:, :, None] * np.eye(3)
        finite = np.isfinite(Sd).all(axis=(1, 2)) & np.isfinite(rhs_g).all(axis=1)
        dg = np.zeros((R, 3))
        if finite.any():
            dg[finite] = (np.linalg.pinv(Sd[finite], hermitian=True) @ rhs_g[finite][..., None])[
                ..., 0
            ]
        dgm = np.repeat(dg[:, None], J, axis=1).reshape(R * J, 3)
        dt = Uie - np.einsum("mia,ma->mi", UiW, dgm)  # (M, 11)
        dP = (basis @ dt[..., None])[..., 0].reshape(R, J, 3, 4)
        return np.where(np.isfinite(dP), dP, 0.0), dg, S
