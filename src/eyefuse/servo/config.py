"""The settings of one approach (`ServoConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core.health import HealthSettings
from ..core.safety import SafetyLimits
from ..core.termination import Termination
from ..errors import ConfigError

__all__ = ["ServoConfig"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ServoConfig:
    """Settings of one approach.

    Attributes:
        test_moves_mm: the three test moves d_1, d_2, d_3 (one per row), mm; they must be
            linearly independent; one longer than `safety.max_step_mm` is made in equal
            pieces no longer than that. The paper uses 50 mm along x, y and z.
        gain: s, the down-scaling of each correction move, 0 < s <= 1.
        termination: when to stop.
        goal_offset_mm: Δc, the goal relative to the target, mm (goal = target + Δc).
        test_repeats: each test move is made this many times, there and back, and its
            image displacement averaged over the 2k - 1 measured moves (the paper's
            remedy for a noisy camera, Section 3.1, Fig. 4(d)).
        frames_per_pose: frames averaged at every test-move pose.
        retest_after: make new test moves after this many iterations (None: never).
            Until then only I_max stops a run: the approach has a coarse phase of exactly
            `retest_after` iterations and a fine phase after the new test moves.
        safety: limits every commanded move obeys.
        health: how the camera monitor judges cameras (`core.health`); on by default,
            its decisions in the result's `events` and log. None: the paper's loop, every
            valid camera with weight 1 (the paper's experiments say so explicitly).
        held_retests: a run held still for `safety.hold_iterations` (its cameras in use
            do not determine a move), or whose estimated error grows over the divergence
            window, makes new test moves up to this many times (a fresh H may be free of
            the noise accident or the bad camera behind the old one) before it stops with
            status UNDETERMINED or DIVERGED.
    """

    test_moves_mm: tuple[tuple[float, float, float], ...] = (
        (50.0, 0.0, 0.0),
        (0.0, 50.0, 0.0),
        (0.0, 0.0, 50.0),
    )
    gain: float = 0.3
    termination: Termination = field(default_factory=lambda: Termination.parse("5p|5mm"))
    goal_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    test_repeats: int = 1
    frames_per_pose: int = 1
    retest_after: int | None = None
    safety: SafetyLimits = field(default_factory=SafetyLimits)
    health: HealthSettings | None = field(default_factory=HealthSettings)
    held_retests: int = 1

    def __post_init__(self) -> None:
        D = np.asarray(self.test_moves_mm, dtype=float)
        if D.shape != (3, 3) or not np.all(np.isfinite(D)):
            raise ConfigError("test_moves_mm", self.test_moves_mm, "three 3-vectors in mm")
        s = np.linalg.svd(D, compute_uv=False)
        if s[-1] < 1e-6 * s[0]:
            raise ConfigError(
                "test_moves_mm", self.test_moves_mm, "three linearly independent moves"
            )
        if not (np.isfinite(self.gain) and 0 < self.gain <= 1):
            raise ConfigError("gain", self.gain, "the down-scaling s with 0 < s <= 1")
        offset = np.asarray(self.goal_offset_mm, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ConfigError("goal_offset_mm", self.goal_offset_mm, "a 3-vector in mm")
        for key in ("test_repeats", "frames_per_pose"):
            value = getattr(self, key)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(key, value, "an integer >= 1")
        if not (isinstance(self.held_retests, int) and self.held_retests >= 0):
            raise ConfigError("held_retests", self.held_retests, "an integer >= 0")
        if self.retest_after is not None and not (
            isinstance(self.retest_after, int) and self.retest_after >= 1
        ):
            raise ConfigError("retest_after", self.retest_after, "None or an integer >= 1")

    @property
    def D(self) -> FloatArray:
        """(3, 3) the test moves as columns, mm."""
        return np.asarray(self.test_moves_mm, dtype=float).T

    @property
    def h_noise(self) -> float:
        """Variance of one entry of H in units of one frame-pair difference's (2σ²).

        The 2k - 1 legs there and back share their frames: the mean of the alternating
        differences weighs the end frames once and the inner ones twice, so its variance
        is (4k - 3) / (2k - 1)² of a single difference's (1/√(2k-1) would assume fresh
        frames), divided by the frames averaged per pose.
        """
        k = self.test_repeats
        return (4 * k - 3) / ((2 * k - 1) ** 2 * self.frames_per_pose)
