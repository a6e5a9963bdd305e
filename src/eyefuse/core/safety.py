"""Limits on what the servo may command: no move is ever unbounded, NaN or outside the box.

Every correction move passes `bound_move` before it reaches the world:
1. a non-finite move becomes zero (and the run is aborted by the caller);
2. a move longer than `max_step_mm` is scaled down to that length (direction kept);
3. a move that would leave the workspace box is cut at the box wall (per axis).
Every test move passes `orient_test_move`: it is made backwards (-d_i) where +d_i would
leave the box, and not at all where neither fits (the run is aborted by the caller).
A test move longer than `max_step_mm` is made in pieces no longer than that
(`pieces_needed`), and never in more than `max_pieces`: limits that would cut one finer
are refused before anything moves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from .lastaxis import all_last, min_last, norm_last

__all__ = [
    "MIN_STEP_MM",
    "DivergenceWatch",
    "SafetyLimits",
    "bound_move",
    "inside_box",
    "orient_test_move",
    "pieces_needed",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

MIN_STEP_MM = 1e-3
"""The shortest `max_step_mm` accepted, mm: 1 µm, finer than any arm can be commanded
to move (industrial arms repeat to about 0.01-0.1 mm); below it a limit is a typo or a
unit error, and it would cut every test move into tens of thousands of pieces."""


@dataclass(frozen=True)
class SafetyLimits:
    """Bounds that hold for every run, however broken its inputs.

    Attributes:
        max_step_mm: the longest correction move commanded, mm (at least `MIN_STEP_MM`).
        workspace_min_mm, workspace_max_mm: (3,) corners of the box, robot base frame, mm,
            that the commanded tool position never leaves; None for no box.
        divergence_window: iterations over which the estimated error must stay above
            the divergence threshold before the run is aborted as DIVERGED.
        divergence_factor: the threshold is this factor times the smallest estimated
            error seen so far, plus `divergence_margin_mm`.
        divergence_margin_mm: absolute slack of the divergence threshold, mm.
        min_conditioning: σ_min/σ_max of H (each camera's rows scaled to unit norm,
            `core.rank.determinacy`) below which the cameras in use are taken not to
            determine a 3D move.
        hold_iterations: a run whose cameras do not determine a move holds still for up
            to this many iterations, waiting for a camera to come back, before it stops
            with status UNDETERMINED (0: stop at once).
        max_pieces: the most pieces of at most `max_step_mm` a test move may be cut into
            (`pieces_needed` refuses limits that need more).
        max_test_move_mm: the longest a test move may grow to where H is too noisy
            (`ServoConfig.test_move_growth` doubles it), mm (degrees for the orientation
            stage's test turns); None: as long as `max_pieces` pieces of `max_step_mm`.
    """

    max_step_mm: float = 250.0
    workspace_min_mm: tuple[float, float, float] | None = None
    workspace_max_mm: tuple[float, float, float] | None = None
    divergence_window: int = 5
    divergence_factor: float = 2.0
    divergence_margin_mm: float = 50.0
    min_conditioning: float = 0.1
    hold_iterations: int = 10
    max_pieces: int = 1000
    max_test_move_mm: float | None = None

    def __post_init__(self) -> None:
        if not (np.isfinite(self.max_step_mm) and self.max_step_mm >= MIN_STEP_MM):
            raise ConfigError(
                "safety.max_step_mm", self.max_step_mm, f"a finite length in mm >= {MIN_STEP_MM}"
            )
        lo, hi = self.workspace_min_mm, self.workspace_max_mm
        if (lo is None) != (hi is None):
            raise ConfigError(
                "safety.workspace_min_mm/workspace_max_mm", (lo, hi), "both set or both None"
            )
        if lo is not None and hi is not None:
            lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
            finite = bool(np.all(np.isfinite(lo_a)) and np.all(np.isfinite(hi_a)))
            if lo_a.shape != (3,) or hi_a.shape != (3,) or not finite or not np.all(lo_a < hi_a):
                raise ConfigError(
                    "safety.workspace_min_mm/workspace_max_mm",
                    (lo, hi),
                    "two finite 3-vectors (mm) with min < max on every axis (None: no box)",
                )
        if not (isinstance(self.divergence_window, int) and self.divergence_window >= 1):
            raise ConfigError("safety.divergence_window", self.divergence_window, "an integer >= 1")
        if not (np.isfinite(self.divergence_factor) and self.divergence_factor > 1):
            raise ConfigError(
                "safety.divergence_factor", self.divergence_factor, "a finite factor > 1"
            )
        if not (np.isfinite(self.divergence_margin_mm) and self.divergence_margin_mm >= 0):
            raise ConfigError(
                "safety.divergence_margin_mm",
                self.divergence_margin_mm,
                "a finite length in mm >= 0",
            )
        if not 0 <= self.min_conditioning < 1:
            raise ConfigError("safety.min_conditioning", self.min_conditioning, "a ratio in [0, 1)")
        if not (isinstance(self.hold_iterations, int) and self.hold_iterations >= 0):
            raise ConfigError("safety.hold_iterations", self.hold_iterations, "an integer >= 0")
        if not (isinstance(self.max_pieces, int) and self.max_pieces >= 1):
            raise ConfigError("safety.max_pieces", self.max_pieces, "an integer >= 1")
        longest = self.max_test_move_mm
        if longest is not None and not (np.isfinite(longest) and longest > 0):
            raise ConfigError(
                "safety.max_test_move_mm", longest, "a finite length in mm > 0 (None: no cap)"
            )

    @property
    def longest_test_move_mm(self) -> float:
        """How long a grown test move may be: `max_test_move_mm`, and never more than
        `max_pieces` pieces of `max_step_mm`."""
        pieces = self.max_step_mm * self.max_pieces
        return pieces if self.max_test_move_mm is None else min(pieces, self.max_test_move_mm)


def pieces_needed(length_mm: float, limits: SafetyLimits) -> int:
    """How many equal pieces no longer than `max_step_mm` a move of `length_mm` takes.

    Args:
        length_mm: the move's length, mm (a test move's, or the longest of a batch).
        limits: the safety limits.

    Returns:
        The number of pieces, at least 1.

    Raises:
        ConfigError: the length is not a finite length >= 0, or the move would take more
            than `max_pieces` pieces (the message gives the shortest `max_step_mm` that
            would do).
    """
    if not (np.isfinite(length_mm) and length_mm >= 0):
        raise ConfigError("move length_mm", length_mm, "a finite length in mm >= 0")
    pieces = max(1, int(np.ceil(length_mm / limits.max_step_mm - 1e-12)))
    if pieces > limits.max_pieces:
        shortest = length_mm / limits.max_pieces
        raise ConfigError(
            "safety.max_step_mm",
            limits.max_step_mm,
            f"a length >= {shortest:.3g} mm, so that a {length_mm:.3g} mm test move takes at "
            f"most safety.max_pieces = {limits.max_pieces} pieces (or shorter test moves)",
        )
    return pieces


def inside_box(position_mm: FloatArray, limits: SafetyLimits) -> BoolArray:
    """(B,) whether each position (B, 3), mm, lies in the workspace box (True: no box)."""
    if limits.workspace_min_mm is None or limits.workspace_max_mm is None:
        return np.ones(position_mm.shape[0], dtype=bool)
    lo, hi = np.asarray(limits.workspace_min_mm), np.asarray(limits.workspace_max_mm)
    return np.all((position_mm >= lo) & (position_mm <= hi), axis=1)


def orient_test_move(
    move_mm: FloatArray,
    position_mm: FloatArray,
    limits: SafetyLimits,
    reachable: Callable[[FloatArray, BoolArray], BoolArray] | None = None,
) -> FloatArray:
    """The sign each run makes a test move with: +1, -1 where only -d is possible, 0 where
    neither is.

    Args:
        move_mm: (3,) the test move d_i, mm.
        position_mm: (B, 3) current commanded positions, mm.
        limits: the box the move must end in.
        reachable: ((B, 3) moves, (B,) runs) -> (B,) whether the robot can make them,
            asked for the runs whose move fits the box (and, for -d, only where +d is
            not possible); None: every move in the box is.

    Returns:
        (B,) signs.
    """
    d = np.broadcast_to(np.asarray(move_mm, dtype=float), position_mm.shape)
    forward = inside_box(position_mm + d, limits)
    if reachable is not None and forward.any():
        forward &= reachable(d.copy(), forward.copy())
    backward = ~forward & inside_box(position_mm - d, limits)
    if reachable is not None and backward.any():
        backward &= reachable(-d, backward.copy())
    return np.where(forward, 1.0, np.where(backward, -1.0, 0.0))


def bound_move(
    move_mm: FloatArray, position_mm: FloatArray, limits: SafetyLimits
) -> tuple[FloatArray, BoolArray]:
    """Bound a batch of correction moves; `position_mm` must lie inside the box.

    Args:
        move_mm: (B, 3) proposed moves, mm (may hold NaN or inf).
        position_mm: (B, 3) current commanded tool positions, mm.
        limits: the safety limits.

    Returns:
        (B, 3) bounded finite moves and (B,) True where the proposal was not finite.
    """
    finite = np.isfinite(move_mm)
    if finite.all():  # the common case, told by one flat reduction
        bad = np.zeros(finite.shape[0], dtype=bool)
        move = np.array(move_mm, dtype=float)
    else:
        bad = ~all_last(finite)
        move = np.where(bad[:, None], 0.0, move_mm)
    if limits.workspace_min_mm is not None and limits.workspace_max_mm is not None:
        # the box is convex and the position inside it, so every point of the clipped
        # segment stays inside, and the length bound below keeps that true
        target = np.clip(position_mm + move, limits.workspace_min_mm, limits.workspace_max_mm)
        move = target - position_mm
    length = norm_last(move)
    # a hair below the limit, so that rounding never lands a move above it
    cap = limits.max_step_mm * (1.0 - 1e-12)
    too_long = length > cap
    if too_long.any():  # else every factor is 1 and the move stays as it is
        move = move * np.where(too_long, cap / np.maximum(length, 1e-300), 1.0)[:, None]
    return move, bad


class DivergenceWatch:
    """Whether the estimated error has grown over the divergence window, kept incrementally.

    Only finite estimates count (a run that held still or had its camera set changed
    made none): the window is each run's last `divergence_window` finite estimates, and
    a run with no finite estimate before them is never diverging. A run diverges where
    the smallest ‖d_e‖ of the window exceeds `divergence_factor` × the smallest before it
    + `divergence_margin_mm`.

    Holds each run's last `divergence_window` finite estimates ‖d_e‖ in a ring and the
    smallest of the ones before them: O(B·W) per iteration instead of O(B·K) (a test
    checks it against the rule applied to the whole history).

    Args:
        n_runs: B.
        limits: the safety limits (window, factor, margin).
    """

    def __init__(self, n_runs: int, limits: SafetyLimits) -> None:
        self.limits = limits
        self._ring = np.full((n_runs, limits.divergence_window), np.inf)
        self._count = np.zeros(n_runs, dtype=np.int64)
        self._before_min = np.full(n_runs, np.inf)
        self._runs = np.arange(n_runs)

    def restart(self, runs: BoolArray) -> None:
        """Forget the history of `runs` (B,) (their cameras or H changed)."""
        if not runs.any():  # the common case: nothing to forget
            return
        self._ring[runs] = np.inf
        self._count[runs] = 0
        self._before_min[runs] = np.inf

    def add(self, error_norms_mm: FloatArray) -> None:
        """Fold in one iteration's ‖d_e‖ (B,), mm; NaN where a run made no estimate."""
        finite = np.isfinite(error_norms_mm)
        W = self.limits.divergence_window
        slot = self._runs * W + self._count % W  # flat index into the (B, W) ring
        ring = self._ring.reshape(-1)
        evicted = ring[slot]
        self._before_min = np.where(finite, np.minimum(self._before_min, evicted), self._before_min)
        ring[slot] = np.where(finite, error_norms_mm, evicted)
        self._count += finite

    def diverging(self) -> BoolArray:
        """(B,) the verdict on everything added since each run's restart."""
        limits = self.limits
        full = self._count >= limits.divergence_window
        threshold = limits.divergence_factor * self._before_min + limits.divergence_margin_mm
        recent_min = min_last(self._ring)
        return full & np.isfinite(self._before_min) & (recent_min > threshold)
