"""THE servo loop (paper Section 2.2), one implementation for every world.

1. Make the three Cartesian test moves d_i and measure their images: H (eq. 7).
2. Repeat: observe; build z = f_m - f_g (the goal image carries the relative goal
   offset Δc through R̂^j = F^j D⁻¹); estimate ξ; move by -s·D ξ, bounded by the safety
   limits; until a termination criterion fires.
Optionally a new set of test moves is made near the target after `retest_after`
iterations (paper Section 4, Table 3).

The loop sees only the world's image measurements, its own commanded moves and the
robot's encoder reading of its position (for the workspace box); B runs go through it at
once, and a run that stops simply stops moving.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .core.affine import affine_from_test_moves, project_displacement
from .core.estimators.base import Estimate, Estimator, Frame
from .core.fusion import conditioning, image_error, stack_H
from .core.safety import SafetyLimits, bound_move, diverging
from .core.status import Status
from .core.termination import Progress, Termination
from .errors import ConfigError, MeasurementError, RankDeficientError
from .world import Observation, World

__all__ = ["IterationLog", "ServoConfig", "ServoResult", "servo"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class ServoConfig:
    """Settings of one approach.

    Attributes:
        test_moves_mm: the three test moves d_1, d_2, d_3 (one per row), mm; they must be
            linearly independent. The paper uses 50 mm along x, y and z.
        gain: s, the down-scaling of each correction move, 0 < s <= 1.
        termination: when to stop.
        goal_offset_mm: Δc, the goal relative to the target, mm (the paper's insertion
            uses (0, 0, -50): a point above the hole).
        test_repeats: frames averaged at each test-move pose (paper Section 3.1 remedy).
        retest_after: make new test moves after this many iterations (None: never).
        safety: limits every commanded move obeys.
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
    retest_after: int | None = None
    safety: SafetyLimits = field(default_factory=SafetyLimits)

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
        if not (isinstance(self.test_repeats, int) and self.test_repeats >= 1):
            raise ConfigError("test_repeats", self.test_repeats, "an integer >= 1")
        if self.retest_after is not None and not (
            isinstance(self.retest_after, int) and self.retest_after >= 1
        ):
            raise ConfigError("retest_after", self.retest_after, "None or an integer >= 1")

    @property
    def D(self) -> FloatArray:
        """(3, 3) the test moves as columns, mm."""
        return np.asarray(self.test_moves_mm, dtype=float).T


@dataclass(frozen=True)
class IterationLog:
    """Per-iteration record, K = the most iterations any run made.

    Rows after a run stopped repeat nothing: its move there is zero and `active` False.

    Attributes:
        z: (K, B, 2J) image error, px.
        xi: (K, B, 3) fusion coefficients.
        error_mm: (K, B, 3) estimated Cartesian error d_e, mm.
        move_mm: (K, B, 3) commanded correction move, mm.
        weights: (K, B, J) camera weights used.
        tool_px: (K, B, J, 2) observed tool image, px.
        goal_px: (K, B, J, 2) goal image, px.
        active: (K, B) whether the run was still running at that iteration.
    """

    z: FloatArray
    xi: FloatArray
    error_mm: FloatArray
    move_mm: FloatArray
    weights: FloatArray
    tool_px: FloatArray
    goal_px: FloatArray
    active: BoolArray


@dataclass(frozen=True)
class ServoResult:
    """The outcome of B runs.

    Attributes:
        status: (B,) `Status` codes (int8).
        iterations: (B,) correction moves made (test moves not counted).
        trajectory_mm: (T, B, 3) commanded tool positions after every move, the start
            first and the test moves included, base frame, mm (from the encoders and
            commanded moves, not vision).
        H: (B, 2J, 3) the fusion matrix in use at the end, px.
        log: the per-iteration record.
    """

    status: NDArray[np.int8]
    iterations: NDArray[np.int64]
    trajectory_mm: FloatArray
    H: FloatArray
    log: IterationLog

    def statuses(self) -> list[Status]:
        return [Status(int(s)) for s in self.status]

    def count(self, status: Status) -> int:
        return int(np.sum(self.status == status))


def _checked(obs: Observation, B: int, J: int) -> Observation:
    """Refuse malformed observations; mark non-finite pixels invalid."""
    for name, arr, shape in (
        ("tool_px", obs.tool_px, (B, J, 2)),
        ("target_px", obs.target_px, (B, J, 2)),
        ("valid", obs.valid, (B, J)),
    ):
        if np.shape(arr) != shape:
            raise MeasurementError(
                f"observation {name} has shape {np.shape(arr)}, expected {shape} "
                f"(B={B} runs, J={J} cameras)"
            )
    finite = np.all(np.isfinite(obs.tool_px), axis=-1) & np.all(np.isfinite(obs.target_px), axis=-1)
    return Observation(obs.tool_px, obs.target_px, np.asarray(obs.valid, bool) & finite)


class _Loop:
    """State of one servo call; keeps `servo` itself readable."""

    def __init__(self, world: World, config: ServoConfig) -> None:
        self.world, self.config = world, config
        self.B, self.J = world.n_runs, world.n_cameras
        if self.J < 2:
            raise RankDeficientError(
                f"{self.J} camera(s): one camera gives 2 equations for 3 unknowns "
                "(eq. 6 is under-determined); use at least two cameras"
            )
        self.position = np.array(world.position_mm(), dtype=float)
        lo, hi = config.safety.workspace_min_mm, config.safety.workspace_max_mm
        if lo is not None and hi is not None:
            outside = np.any((self.position < lo) | (self.position > hi), axis=1)
            if outside.any():
                raise ConfigError(
                    "safety.workspace_min_mm/workspace_max_mm",
                    (lo, hi),
                    f"a box containing the start position; run {int(np.argmax(outside))} "
                    f"starts at {self.position[np.argmax(outside)].round(1).tolist()} mm",
                )
        self.trajectory = [self.position.copy()]

    def observe(self) -> Observation:
        """One observation, averaged over `test_repeats` frames when asked."""
        return _checked(self.world.observe(), self.B, self.J)

    def observe_averaged(self) -> Observation:
        frames = [self.observe() for _ in range(self.config.test_repeats)]
        if len(frames) == 1:
            return frames[0]
        valid = np.stack([f.valid for f in frames])
        n = valid.sum(axis=0)

        def mean(name: str) -> FloatArray:
            values = np.stack([np.where(f.valid[..., None], getattr(f, name), 0.0) for f in frames])
            return values.sum(axis=0) / np.maximum(n, 1)[..., None]

        return Observation(mean("tool_px"), mean("target_px"), n > 0)

    def move(self, delta: FloatArray, active: BoolArray) -> None:
        delta = np.where(active[:, None], delta, 0.0)
        self.world.move(delta, active)
        self.position = self.position + delta
        self.trajectory.append(self.position.copy())

    def test_moves(self, active: BoolArray) -> tuple[FloatArray, BoolArray, Observation]:
        """Make the three test moves; return H (B, 2J, 3), its valid cameras, last frame."""
        before = self.observe_averaged()
        valid = before.valid.copy()
        F = np.zeros((self.B, self.J, 2, 3))
        for i, d in enumerate(self.config.D.T):
            self.move(np.broadcast_to(d, (self.B, 3)), active)
            after = self.observe_averaged()
            F[..., i] = np.where(
                after.valid[..., None] & before.valid[..., None],
                after.tool_px - before.tool_px,
                0.0,
            )
            valid &= after.valid
            before = after
        return stack_H(F), valid, before


def servo(world: World, estimator: Estimator, config: ServoConfig | None = None) -> ServoResult:
    """Bring the tool point to the goal in every run of `world`.

    Args:
        world: the robot and cameras (B runs, J >= 2 cameras).
        estimator: how ξ is estimated from each frame (least squares, Kalman filter, ...).
        config: the approach's settings.

    Returns:
        A `ServoResult` with a status per run.

    Raises:
        RankDeficientError: fewer than two cameras, or in no run do the test moves give
            a fusion matrix H of rank 3 (for example two cameras with parallel axes).
        MeasurementError: the world returned observations of the wrong shape.
        ConfigError: the start lies outside the workspace box.
    """
    config = config or ServoConfig()
    loop = _Loop(world, config)
    B, J = loop.B, loop.J
    safety, termination = config.safety, config.termination
    status = np.full(B, Status.RUNNING, dtype=np.int8)
    iterations = np.zeros(B, dtype=np.int64)
    offset = np.asarray(config.goal_offset_mm, dtype=float)

    H, h_valid, previous = loop.test_moves(np.ones(B, dtype=bool))
    cond = conditioning(H, h_valid.astype(float))
    if np.all(cond < safety.min_conditioning):
        raise RankDeficientError(
            f"the test moves give a fusion matrix H that does not determine a 3D move "
            f"(σ_min/σ_max = {float(np.max(cond)):.3g} < {safety.min_conditioning} in every "
            f"run, cameras seen in all test frames: {int(h_valid.sum(axis=1).max())} of {J}); "
            "the cameras must see three independent directions: are two optical axes "
            "parallel, or is a camera not seeing the tool? Add or move a camera."
        )
    status[cond < safety.min_conditioning] = Status.UNDETERMINED
    affine = affine_from_test_moves(H, config.D)
    estimator.reset(B)
    estimator.set_jacobian(H, config.D)

    K = termination.max_iterations
    moves = np.zeros((K, B, 3))
    norms = np.full((K, B), np.nan)
    records: dict[str, list[FloatArray]] = {k: [] for k in IterationLog.__dataclass_fields__}
    estimate: Estimate | None = None
    last_move = np.zeros((B, 3))
    k = 0
    while True:
        obs = loop.observe()
        in_use = obs.valid & h_valid
        progress = Progress(
            k, obs.tool_px, previous.tool_px, in_use & previous.valid, moves[:k], affine, estimate
        )
        stop = termination.check(progress)
        newly = (status == Status.RUNNING) & (stop != Status.RUNNING)
        status[newly] = stop[newly]
        active = status == Status.RUNNING
        if not active.any():
            break

        weights = in_use.astype(float)
        undetermined = active & (conditioning(H, weights) < safety.min_conditioning)
        goal_px = obs.target_px + project_displacement(affine, offset)
        z = image_error(obs.tool_px, goal_px, in_use)
        estimate = estimator.update(Frame(z, obs.tool_px, goal_px, weights, last_move))
        proposal = np.where(undetermined[:, None], 0.0, -config.gain * estimate.error_mm)
        move, bad = bound_move(proposal, loop.position, safety)
        error_norm = np.linalg.norm(estimate.error_mm, axis=1)
        norms[k] = np.where(undetermined | ~active, np.nan, error_norm)
        status[active & bad & ~undetermined] = Status.ABORTED
        status[active & diverging(norms[: k + 1], safety)] = Status.DIVERGED
        # a run whose cameras no longer determine a move stops safely where it is
        status[undetermined & (status == Status.RUNNING)] = Status.UNDETERMINED
        moving = status == Status.RUNNING
        move = np.where(moving[:, None], move, 0.0)
        loop.move(move, moving)
        moves[k] = move
        last_move = move
        iterations += moving
        for name, value in (
            ("z", z),
            ("xi", estimate.xi),
            ("error_mm", estimate.error_mm),
            ("move_mm", move),
            ("weights", weights),
            ("tool_px", obs.tool_px),
            ("goal_px", goal_px),
            ("active", moving),
        ):
            records[name].append(np.array(value))
        previous = obs
        k += 1
        if config.retest_after is not None and k == config.retest_after and moving.any():
            H_new, valid_new, previous = loop.test_moves(moving)
            H = np.where(moving[:, None, None], H_new, H)
            h_valid = np.where(moving[:, None], valid_new, h_valid)
            affine = affine_from_test_moves(H, config.D)
            estimator.set_jacobian(H, config.D)
            last_move = np.zeros((B, 3))

    log = IterationLog(**{name: np.stack(v) for name, v in records.items()})  # type: ignore[arg-type]
    return ServoResult(status, iterations, np.stack(loop.trajectory), H, log)
