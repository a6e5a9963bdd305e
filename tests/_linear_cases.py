"""Small linear-Gaussian cases for closed-form tests of the estimators (no servo).

An exact affine world: image row ρ sees the tool at b_ρ + r_ρᵀ p_k and the goal at b_ρ,
p_k = e + c_k with known moves c_k; pixel noise σ on every coordinate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from eyefuse.core.estimators import Estimator, Frame

D = 50.0 * np.eye(3)


def start(estimator: Estimator, H: np.ndarray, test_moves: np.ndarray = D) -> None:
    """What the servo does after the first test moves: reset, then the test-move hook."""
    B, J = H.shape[0], H.shape[1] // 2
    estimator.reset(B, J)
    estimator.new_test_moves(H, test_moves, np.zeros((B, 3)), np.zeros((B, J, 2)))


@dataclass
class Case:
    R: np.ndarray  # (B, 2J, 3) true affine rows, px/mm
    H: np.ndarray  # (B, 2J, 3) measured test-move images, px
    e: np.ndarray  # (B, 3) offset at the first frame, mm
    b: np.ndarray  # (B, 2J) goal image, px
    moves: np.ndarray  # (K, B, 3) move before frame k (zero for k = 0), mm
    frames: list[Frame]

    @property
    def c(self) -> np.ndarray:
        """(K, B, 3) cumulative known moves."""
        return np.cumsum(self.moves, axis=0)


def linear_case(
    rng: np.random.Generator,
    B: int = 3,
    J: int = 2,
    K: int = 12,
    noise: float = 1.0,
    test_noise: float = 0.0,
) -> Case:
    R = rng.normal(0.0, 0.7, (B, 2 * J, 3))
    H = R @ D + rng.normal(0.0, test_noise, (B, 2 * J, 3))
    e = rng.normal(0.0, 40.0, (B, 3))
    b = rng.uniform(100, 500, (B, 2 * J))
    moves = rng.normal(0.0, 10.0, (K, B, 3))
    moves[0] = 0.0
    c = np.cumsum(moves, axis=0)
    frames = []
    for k in range(K):
        tool = b + np.einsum("bri,bi->br", R, e + c[k]) + rng.normal(0, noise, (B, 2 * J))
        goal = b + rng.normal(0, noise, (B, 2 * J))
        frames.append(
            Frame(
                z=tool - goal,
                tool_px=tool.reshape(B, J, 2),
                goal_px=goal.reshape(B, J, 2),
                weights=np.ones((B, J)),
                moved_mm=moves[k],
            )
        )
    return Case(R, H, e, b, moves, frames)
