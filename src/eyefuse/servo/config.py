"""The settings of one approach (`ServoConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core.health import HealthSettings
from ..core.safety import SafetyLimits, pieces_needed
from ..core.termination import CartesianStep, Termination
from ..errors import ConfigError, RankDeficientError
from .memory import check_memory, servo_memory_bytes

__all__ = ["ServoConfig", "check_world", "halving_gain"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ServoConfig:
    """Settings of one approach.

    Attributes:
        test_moves_mm: the three test moves d_1, d_2, d_3 (one per row), mm; they must be
            linearly independent; one longer than `safety.max_step_mm` is made in equal
            pieces no longer than that, at most `safety.max_pieces` of them (else
            refused). The paper uses 50 mm along x, y and z.
        gain: s, the down-scaling of each correction move, 0 < s <= 1, and large
            enough to halve the error in I_max moves (`halving_gain`).
        termination: when to stop; its d3 must be below `safety.max_step_mm`.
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
        test_move_growth: where H is not good enough against the measured pixel noise
            (`core.h_quality`: its noise may account for its weakest direction), the test
            moves are made again up to this many times, each time twice as long (within
            the box; the tool comes back after each), and H is taken from the longest
            that fitted; a run whose H is still not good enough stops UNDETERMINED with a
            reason saying what would help. The same judgement decides, every iteration,
            whether the cameras in use determine a move. 0: the paper's procedure, a
            fixed threshold `safety.min_conditioning` on σ_min/σ_max of H instead.
        calibration_moves: after the first test moves, six more moves that visit the
            other four corners of the parallelepiped the test moves span and end where
            they began (`core.selfcal.spread_moves`): the tool's positions then determine
            a pinhole camera (self-calibration, docs/selfcal.md); the frames there reach
            the estimator through `Estimator.test_poses`. A run whose corners leave the
            box, or whose robot says it cannot reach one (`World.can_move`), skips it.
            Off by default.
        require_evidence: a criterion's claim of convergence stands only on a frame
            that is evidence for it: the image error a move can remove has shrunk by 90 %
            since the first frame, or to within the measured noise (`servo.evidence`). False:
            the paper's criteria alone (Tables 1-2 reproduce them).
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
    test_move_growth: int = 3
    require_evidence: bool = True
    calibration_moves: bool = False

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
        for key in ("held_retests", "test_move_growth"):
            value = getattr(self, key)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 0):
                raise ConfigError(key, value, "an integer >= 0")
        if self.retest_after is not None and not (
            isinstance(self.retest_after, int) and self.retest_after >= 1
        ):
            raise ConfigError("retest_after", self.retest_after, "None or an integer >= 1")
        self._check_consistent()

    def _check_consistent(self) -> None:
        """Refuse settings that each pass but contradict each other (issue 9, item 4).

        - d3 against the step limit: every correction move is capped below
          `safety.max_step_mm`, so with max_step_mm <= d3 every move is shorter than d3
          and the criterion stops every run after `count` moves, wherever it is.
        - the gain against I_max: see `halving_gain`.
        - the test moves against the step limit: each must take at most
          `safety.max_pieces` pieces (`pieces_needed` raises).
        """
        termination, safety = self.termination, self.safety
        for criterion in termination.criteria:
            if isinstance(criterion, CartesianStep) and safety.max_step_mm <= criterion.mm:
                raise ConfigError(
                    "safety.max_step_mm",
                    safety.max_step_mm,
                    f"a length > d3 = {criterion.mm:g} mm (termination "
                    f"'{termination.label}'): every correction move is capped below "
                    f"max_step_mm, so d3 would stop every run after {criterion.count} moves "
                    "wherever it is",
                )
        smallest = halving_gain(termination.max_iterations)
        if self.gain < smallest:
            raise ConfigError(
                "gain",
                self.gain,
                f"s >= {smallest:.3g} with I_max = {termination.max_iterations}: with "
                f"s = {self.gain:g} even an exact model leaves (1 - s)^I_max = "
                f"{(1 - self.gain) ** termination.max_iterations:.2f} of the start error "
                "(a larger gain or I_max)",
            )
        for d in self.test_moves_mm:
            pieces_needed(float(np.linalg.norm(d)), safety)

    def memory_bytes(self, n_runs: int, n_cameras: int) -> int:
        """What one servo call with these settings keeps (`servo.memory`), bytes."""
        longest = max(float(np.linalg.norm(d)) for d in self.test_moves_mm)
        legs = 3 * (2 * self.test_repeats - 1)
        return servo_memory_bytes(
            n_runs,
            n_cameras,
            self.termination.max_iterations,
            test_set_moves=legs * pieces_needed(longest, self.safety),
            test_set_frames=(legs + 1) * self.frames_per_pose,
            held_retests=self.held_retests,
        )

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


def halving_gain(max_iterations: int) -> float:
    """The smallest gain s that can halve the error in I_max correction moves.

    Each correction move is -s·d_e (eq. 5); with an exact model d_e is the true error e,
    so one move leaves (1 - s)·e and I_max moves leave (1 - s)^I_max·e. A gain with
    (1 - s)^I_max > 1/2 cannot halve the start error even without noise: d2 and d3
    then judge steps s·|e| made far from the goal, and every run "converges", or runs
    out of iterations, near where it started. Solving (1 - s)^I_max = 1/2:
    s = 1 - 2^(-1/I_max) (about ln 2 / I_max: 0.0035 for the paper's I_max = 200).
    """
    return float(1.0 - 0.5 ** (1.0 / max_iterations))


def check_world(config: ServoConfig, n_runs: object, n_cameras: object) -> None:
    """Refuse a world the servo cannot run, before it reads or moves anything.

    Args:
        config: the approach's settings.
        n_runs: the world's B (an integer >= 1).
        n_cameras: the world's J (an integer >= 2).

    Raises:
        ConfigError: B is not an integer >= 1, or J not an integer.
        RankDeficientError: fewer than two cameras.
        ResourceError: the servo's arrays (`ServoConfig.memory_bytes`) would not fit in
            the memory available; the message gives both numbers.
    """
    for key, value in (("world.n_runs", n_runs), ("world.n_cameras", n_cameras)):
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise ConfigError(key, value, "an integer")
    B, J = int(n_runs), int(n_cameras)  # type: ignore[call-overload]
    if B < 1:
        raise ConfigError("world.n_runs", B, "an integer >= 1 (a world with no runs)")
    if J < 2:
        raise RankDeficientError(
            f"{J} camera(s): one camera gives 2 equations for 3 unknowns "
            "(eq. 6 is under-determined); use at least two cameras"
        )
    check_memory(
        config.memory_bytes(B, J),
        f"{B} runs x {J} cameras x I_max = {config.termination.max_iterations}",
        "use fewer runs, a smaller I_max (termination.max_iterations) or fewer cameras",
    )
