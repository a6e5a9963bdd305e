"""The alternative not taken: one fusion equation with six unknowns (kept to compare).

z = H ξ with z the stacked image errors of all K track points in all J cameras
(f_m,k − f_g,k, 2JK rows), H (2JK × 6) the images of six test moves (three translations
along the base axes, three turns about the tool's axes, one after the other, eq. 7),
ξ = (HᵀWH)⁻¹HᵀW z (eq. 9, W the point validities) and the correction −s·D ξ (eq. 5) with
D = diag(d, d, d, θ, θ, θ), translated and turned at once. No camera monitor, no safety
limits beyond a step cap, no other estimator: this is eq. (9) generalised, the baseline
against which the two-stage design (`servo.pose`, `OrientationView` in THE loop) is
judged in docs/orientation.md. It is not a servo loop of the product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...world import PoseWorld

__all__ = ["StackedTrace", "stacked_servo"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class StackedTrace:
    """What the comparison reads.

    Attributes:
        conditioning: (B,) σ_min/σ_max of the column-scaled H (each column divided by its
            norm: how well the six directions are told apart).
        estimates: (n, B, 6) D ξ of every frame (mm, deg).
    """

    conditioning: FloatArray
    estimates: FloatArray


def _averaged(world: PoseWorld, frames: int) -> tuple[FloatArray, FloatArray, BoolArray]:
    """Mean tool and target images (B, 2JK) over `frames` frames, and their validity."""
    obs = [world.observe_points() for _ in range(frames)]
    ok = np.stack([o.tool_valid & o.target_valid for o in obs])  # (F, B, J, K)
    count = ok.sum(axis=0)

    def mean(name: str) -> FloatArray:
        v = np.stack([np.nan_to_num(getattr(o, name)) for o in obs]) * ok[..., None]
        return v.sum(axis=0) / np.maximum(count, 1)[..., None]

    B = count.shape[0]
    valid = np.repeat((count > 0).reshape(B, -1), 2, axis=1)
    return mean("tool_px").reshape(B, -1), mean("target_px").reshape(B, -1), valid


def stacked_servo(
    world: PoseWorld,
    moves: int,
    gain: float,
    test_move_mm: float = 50.0,
    test_move_deg: float = 20.0,
    frames_per_pose: int = 4,
    max_step: tuple[float, float] = (250.0, 30.0),
    on_frame: object = None,
) -> StackedTrace:
    """Run the six-unknown servo `moves` correction moves in every run of `world`.

    Args:
        world: a `PoseWorld` (K points per mark, J cameras).
        moves: correction moves.
        gain: s.
        test_move_mm, test_move_deg: the translational and rotational test moves.
        frames_per_pose: frames averaged at every test pose.
        max_step: the longest translation (mm) and turn (deg) of one correction.
        on_frame: called with no arguments before each correction frame (evaluation).
    """
    B = world.n_runs
    before, _, seen = _averaged(world, frames_per_pose)
    columns, ok = [], seen
    for i in range(6):
        step = np.zeros((B, 3))
        if i < 3:
            step[:, i] = test_move_mm
            world.move(step, np.ones(B, bool))
        else:
            step[:, i - 3] = test_move_deg
            world.rotate(step, np.ones(B, bool))
        after, _, seen = _averaged(world, frames_per_pose)
        columns.append(after - before)
        ok = ok & seen
        before = after
    H = np.where(ok[..., None], np.stack(columns, axis=-1), 0.0)  # (B, 2JK, 6)
    D = np.diag([test_move_mm] * 3 + [test_move_deg] * 3)
    Hn = H / np.maximum(np.linalg.norm(H, axis=1, keepdims=True), 1e-12)
    s = np.linalg.svd(Hn, compute_uv=False)
    conditioning = s[:, -1] / np.maximum(s[:, 0], 1e-12)
    estimates = []
    for _ in range(moves):
        if callable(on_frame):
            on_frame()
        obs = world.observe_points()
        w = np.repeat((obs.tool_valid & obs.target_valid).reshape(B, -1), 2, axis=1) & ok
        z = np.where(w, np.nan_to_num(obs.tool_px - obs.target_px).reshape(B, -1), 0.0)
        Hw = H * w[..., None]
        N = np.swapaxes(Hw, 1, 2) @ Hw + 1e-9 * np.eye(6)
        xi = np.linalg.solve(N, np.einsum("bri,br->bi", Hw, z)[..., None])[..., 0]
        error = xi @ D.T  # (B, 6): mm, deg
        estimates.append(error)
        step = -gain * error
        for part, cap in ((slice(0, 3), max_step[0]), (slice(3, 6), max_step[1])):
            length = np.linalg.norm(step[:, part], axis=1, keepdims=True)
            step[:, part] *= np.minimum(1.0, cap / np.maximum(length, 1e-12))
        active = np.all(np.isfinite(step), axis=1)
        step = np.where(active[:, None], step, 0.0)
        world.move(step[:, :3], active)
        world.rotate(step[:, 3:], active)
    return StackedTrace(conditioning, np.stack(estimates) if estimates else np.zeros((0, B, 6)))
