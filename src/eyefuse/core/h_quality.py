"""Is H good enough? Judged from its own uncertainty given the measured pixel noise.

The test moves measure H with noise: each entry is a difference of two noisy frames, of
variance 2σ_j²·h_noise in camera j (`ServoConfig.h_noise`). Whitened by the cameras'
noise (rows of camera j divided by σ_j), the noise E of H̃ has independent entries of
standard deviation τ = √(2·h_noise), and E[EᵀE] = m τ² I for m = 2J' rows in use: on
average the noise adds m τ² to every eigenvalue of H̃ᵀH̃. That much is taken off before
judging (two cameras on one optical axis otherwise look as if the noise gave them a third
direction). Two numbers follow, per run:

- ε = τ√m / σ_min, σ_min² the smallest eigenvalue of H̃ᵀH̃ − m τ² I: the typical relative
  error H's noise causes in a correction along the weakest direction (‖E v‖ ≈ τ√m for a
  unit v). Where ε ≥ 1 the noise alone can account for that direction. The servo's
  iteration x ← x − s·Ĥ⁺H x contracts for every s ≤ 1 as long as ‖Ĥ⁺H − I‖ < 1;
  ε ≤ 1/2 keeps that with a factor two of margin for the fluctuation of ‖E v‖. ε falls
  in proportion to the test moves' length and with the square root of their repeats, so
  longer or repeated test moves are the remedy.
- worst_mm = √λ_max(D (H̃ᵀH̃ − m τ² I)⁻¹ Dᵀ): one frame's standard deviation of the
  Cartesian error estimate along the rig's worst direction, mm. It does not depend on the
  test moves (D and H scale together): only another camera, a wider baseline or less noise
  lowers it. A rig whose single frame cannot resolve a test move's length in some
  direction does not determine that direction at the scale the user chose for the model.

Hand-written: a batched 3×3 eigen/singular problem per run, which numpy does directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from numpy.typing import NDArray

__all__ = ["HQuality", "Remedy", "judge_h"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

MAX_EPSILON = 0.5
"""Largest relative error of H accepted (contraction needs < 1; a factor two of margin)."""


class Remedy(IntEnum):
    """What would make a run's H good enough."""

    NONE = 0
    """H is good enough."""
    LONGER_MOVES = 1
    """H's noise is too large against its signal: repeat or lengthen the test moves."""
    CAMERAS = 2
    """The cameras in use do not resolve some direction: add a camera, widen the baseline
    between the optical axes, or lower the pixel noise."""


@dataclass(frozen=True)
class HQuality:
    """The judgement of B runs' H.

    Attributes:
        epsilon: (B,) relative error H's noise may cause (inf where H is singular).
        worst_mm: (B,) one frame's error standard deviation along the worst direction, mm.
        remedy: (B,) `Remedy` per run (NONE where H is good enough).
    """

    epsilon: FloatArray
    worst_mm: FloatArray
    remedy: NDArray[np.int8]

    @property
    def determined(self) -> BoolArray:
        return self.remedy == Remedy.NONE

    def describe(self, b: int) -> str:
        """Why run `b`'s H is not good enough, and what would help."""
        eps, worst = float(self.epsilon[b]), float(self.worst_mm[b])
        if self.remedy[b] == Remedy.LONGER_MOVES:
            return (
                f"the test moves' image displacements are too weak against the pixel noise "
                f"(relative error of H ε = {eps:.2g} > {MAX_EPSILON}); longer or repeated "
                "test moves (test_moves_mm, test_repeats, frames_per_pose), or a camera "
                "that sees the weakest direction better, would help"
            )
        if self.remedy[b] == Remedy.CAMERAS:
            return (
                f"the cameras in use resolve their worst direction only to {worst:.3g} mm per "
                "frame, more than a test move is long; another camera, a wider baseline "
                "between the optical axes or less pixel noise would help"
            )
        return f"H is good enough (ε = {eps:.2g}, worst direction {worst:.3g} mm per frame)"


def judge_h(
    H: FloatArray,
    weights: FloatArray,
    sigma_px: FloatArray,
    h_noise: float | FloatArray,
    test_moves_mm: FloatArray,
) -> HQuality:
    """Judge H (B, 2J, 3), px, of cameras with `weights` (B, J) > 0 and noise `sigma_px` (B, J).

    Args:
        H: the fusion matrix measured by the test moves D (columns of `test_moves_mm`).
        weights: camera weights; cameras with weight 0 are not in use.
        sigma_px: the measured pixel noise σ_j per camera and run, px (0: noise-free).
        h_noise: variance of one H entry in units of 2σ² (`ServoConfig.h_noise`), for
            every run or (B,) per run (H measured by test moves f times as long and
            divided by f has h_noise / f²).
        test_moves_mm: D (3, 3), the test moves as columns, mm.
    """
    in_use = (weights > 0) & np.isfinite(sigma_px)
    # whitening: a noise-free camera is as certain as the most certain noisy one allows
    floor = np.where(in_use & (sigma_px > 0), sigma_px, np.inf).min(axis=1, keepdims=True)
    floor = np.where(np.isfinite(floor), floor, 1.0) * 1e-6
    scale = np.where(in_use, 1.0 / np.maximum(sigma_px, floor), 0.0)
    Ht = np.nan_to_num(H) * np.repeat(scale, 2, axis=1)[..., None]
    m = 2 * in_use.sum(axis=1)
    tau = np.sqrt(2.0 * np.asarray(h_noise, dtype=float))
    noiseless = np.all(~in_use | (sigma_px == 0), axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        A = np.swapaxes(Ht, 1, 2) @ Ht
    finite = np.all(np.isfinite(A), axis=(1, 2))
    A = np.where(finite[:, None, None], A, 0.0)
    # E[EᵀE] = m τ² I: the noise adds m τ² to every eigenvalue of H̃ᵀH̃ on average, so
    # that much of a weak direction's measured strength may be noise; take it off
    A = A - (m * tau**2)[:, None, None] * np.eye(3)
    eig = np.linalg.eigvalsh(A)  # ascending
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s_min = np.sqrt(np.maximum(eig[:, 0], 0.0))
        epsilon = np.where(noiseless & (s_min > 0), 0.0, tau * np.sqrt(m) / s_min)
        rel = eig[:, 0] / np.maximum(eig[:, -1], np.finfo(float).tiny)
        singular = ~finite | (m < 3) | ~(rel > 1e-12)
        A_inv = np.linalg.inv(np.where(singular[:, None, None], np.eye(3), A))
        C = test_moves_mm @ A_inv @ test_moves_mm.T
        worst = np.sqrt(np.maximum(np.linalg.eigvalsh(C)[:, -1], 0.0))
        worst = np.where(noiseless, 0.0, worst)
    epsilon = np.where(singular, np.inf, epsilon)
    worst = np.where(singular, np.inf, worst)
    shortest = float(np.linalg.norm(test_moves_mm, axis=0).min())
    remedy = np.full(H.shape[0], int(Remedy.NONE), dtype=np.int8)
    remedy[~(worst <= shortest)] = int(Remedy.CAMERAS)
    # a noise-dominated H cannot tell whether the cameras would do: measure it better first
    remedy[~(epsilon <= MAX_EPSILON) & ~((m < 3) & finite)] = int(Remedy.LONGER_MOVES)
    return HQuality(epsilon, worst, remedy)
