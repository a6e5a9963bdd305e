"""THE servo loop (paper Section 2.2), one implementation for every world.

1. Make the three Cartesian test moves d_i and measure their images: H (eq. 7), each
   test move made `test_repeats` times (there and back) and averaged (Section 3.1).
2. Repeat: observe; build z = f_m - f_g (the goal image carries the relative goal
   offset Δc through R̂^j = F^j D⁻¹); let the camera monitor weigh the cameras; estimate
   ξ; move by -s·D ξ, bounded by the safety limits; until a termination criterion fires.
Optionally a new set of test moves is made near the target after `retest_after`
iterations (paper Section 4, Table 3). A run whose cameras in use no longer determine a
3D move holds still; held too long, or with an estimated error that keeps growing, it
makes new test moves (`held_retests`) and else stops (UNDETERMINED, DIVERGED).

The loop sees only the world's image measurements, its own commanded moves and the
robot's encoder reading of its position (for the workspace box); B runs go through it at
once, and a run that stops simply stops moving. Cameras enter the fusion only through
their weights (B, J): invalid, rejected and isolated cameras weigh 0, no special path.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ._servo_world import ServoWorld
from .core.affine import affine_from_test_moves, project_displacement
from .core.estimators.base import Estimate, Estimator, Frame
from .core.fusion import image_error
from .core.health import CameraMonitor, Evidence, HealthSettings
from .core.lastaxis import norm_last
from .core.rank import RankWatch, determinacy
from .core.safety import DivergenceWatch, SafetyLimits, bound_move
from .core.status import Status
from .core.termination import Progress, Termination
from .errors import ConfigError, RankDeficientError
from .servo_result import IterationLog, LogRecorder, ServoResult
from .world import Observation, World

__all__ = ["IterationLog", "ServoConfig", "ServoResult", "servo"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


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
        health: how the camera monitor judges cameras (`core.health`); None: the
            paper's loop, every valid camera with weight 1.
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
    health: HealthSettings | None = None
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


def _check_test_moves(H: FloatArray, valid: BoolArray, safety: SafetyLimits) -> FloatArray:
    """(B,) conditioning of the test moves' H; refuse if no run determines a 3D move."""
    cond = determinacy(H, valid.astype(float))
    if np.all(cond < safety.min_conditioning):
        raise RankDeficientError(
            f"the test moves give a fusion matrix H that does not determine a 3D move "
            f"(σ_min/σ_max = {float(np.max(cond)):.3g} < {safety.min_conditioning} in every "
            f"run, cameras seen in all test frames: {int(valid.sum(axis=1).max())} of "
            f"{valid.shape[1]}); the cameras must see three independent directions: are two "
            "optical axes parallel, or is a camera not seeing the tool? Add or move a camera."
        )
    return cond


def servo(world: World, estimator: Estimator, config: ServoConfig | None = None) -> ServoResult:
    """Bring the tool point to the goal in every run of `world`.

    Args:
        world: the robot and cameras (B runs, J >= 2 cameras).
        estimator: how ξ is estimated from each frame (least squares, Kalman filter, ...).
        config: the approach's settings.

    Returns:
        A `ServoResult` with a status per run and the camera monitor's record.

    Raises:
        RankDeficientError: fewer than two cameras, or in no run do the test moves give
            a fusion matrix H of rank 3 (for example two cameras with parallel axes).
        MeasurementError: the world returned observations of the wrong shape.
        ConfigError: the start lies outside the workspace box.
    """
    config = config or ServoConfig()
    with np.errstate(all="ignore"):  # garbage pixels are handled explicitly, not warned
        return _servo(world, estimator, config)


# the statuses the loop sets, as plain ints: numpy compares and stores an int directly,
# an IntEnum member only after looking its type up for array hooks (about 1.5 µs a use)
_RUNNING = int(Status.RUNNING)
_ABORTED = int(Status.ABORTED)
_UNDETERMINED = int(Status.UNDETERMINED)
_MAX_ITERATIONS = int(Status.MAX_ITERATIONS)
_DIVERGED = int(Status.DIVERGED)


def _servo(world: World, estimator: Estimator, config: ServoConfig) -> ServoResult:
    robot = ServoWorld(world, config.safety)
    B, J, D = robot.B, robot.J, config.D
    safety, termination = config.safety, config.termination
    monitor = CameraMonitor(
        config.health or HealthSettings(detect=False),
        B,
        J,
        D,
        config.h_noise,
        safety.min_conditioning,
    )
    status = np.full(B, _RUNNING, dtype=np.int8)
    iterations = np.zeros(B, dtype=np.int64)
    offset = np.asarray(config.goal_offset_mm, dtype=float)

    def test_moves(runs: BoolArray, k: int) -> tuple[FloatArray, BoolArray, Observation]:
        t = robot.test_moves(D, runs, config.test_repeats, config.frames_per_pose)
        monitor.calibrate(t.target_px, t.frame_valid, t.H, t.valid, runs, k)
        status[runs & t.failed] = _ABORTED
        return t.H, t.valid, t.last

    H, h_valid, previous = test_moves(np.ones(B, dtype=bool), 0)
    cond = _check_test_moves(H, h_valid, safety)
    status[(cond < safety.min_conditioning) & (status == _RUNNING)] = _UNDETERMINED
    affine = affine_from_test_moves(H, D)
    offset_px = project_displacement(affine, offset)  # (B, J, 2) image of Δc, px
    estimator.reset(B)
    estimator.set_jacobian(H, D)

    K = termination.max_iterations
    steps = np.full((K, B, 3), np.nan)  # correction moves for d3; NaN where a run held
    divergence = DivergenceWatch(B, safety)
    rank = RankWatch()
    log = LogRecorder(K)
    estimate: Estimate | None = None
    last_move = np.zeros((B, 3))
    held = np.zeros(B, dtype=bool)
    no_step = np.zeros(B, dtype=bool)  # no correction step since the previous frame
    holding_for = np.zeros(B, dtype=np.int64)
    retests_left = np.full(B, config.held_retests, dtype=np.int64)
    camera_state = np.zeros((B, J), dtype=np.int8)
    k = 0
    while True:
        obs = robot.observe()
        seen = obs.valid & h_valid
        goal_px = obs.target_px + offset_px
        z_seen = image_error(obs.tool_px, goal_px, seen)
        health = monitor.assess(
            Evidence(
                iteration=k, tool_px=obs.tool_px, target_px=obs.target_px, valid=seen,
                previous_tool_px=previous.tool_px, previous_target_px=previous.target_px,
                previous_valid=previous.valid & h_valid, moved_mm=last_move, affine=affine,
                H=H, z=z_seen, running=status == _RUNNING,
            )
        )  # fmt: skip
        weights = health.weights
        in_use = weights > 0
        # the divergence window compares estimates made with the same cameras only
        divergence.restart(health.changed)
        progress = Progress(
            k, obs.tool_px, previous.tool_px, in_use & previous.valid, steps[:k], affine, estimate
        )
        stop = termination.check(progress)
        # only I_max ends a coarse phase before new test moves, or a run without a step
        coarse = config.retest_after is not None and k < config.retest_after
        stop[no_step | coarse] = _RUNNING
        if k >= termination.max_iterations:
            stop[stop == _RUNNING] = _MAX_ITERATIONS
        newly = (status == _RUNNING) & (stop != _RUNNING)
        status[newly] = stop[newly]
        active = status == _RUNNING
        camera_state = np.where(active[:, None], health.state, camera_state)
        if not active.any():
            break

        # rank watch: hold still while the cameras in use do not determine a 3D move
        held = active & (rank(H, weights) < safety.min_conditioning)
        holding_for = np.where(held, holding_for + 1, 0)
        # the cameras in use are the seen ones unless the monitor rejected some
        z = z_seen if np.array_equal(in_use, seen) else image_error(obs.tool_px, goal_px, in_use)
        estimate = estimator.update(Frame(z, obs.tool_px, goal_px, weights, last_move))
        proposal = np.where(held[:, None], 0.0, -config.gain * estimate.error_mm)
        move, bad = bound_move(proposal, robot.position, safety)
        divergence.add(np.where(held | ~active, np.nan, norm_last(estimate.error_mm)))
        status[active & bad & ~held] = _ABORTED
        # a diverging run, or one held too long, makes new test moves (a fresh H may be
        # free of the noise accident or the bad camera behind it) if it has some left
        growing = active & divergence.diverging() & (status == _RUNNING)
        waited = held & (holding_for > safety.hold_iterations) & (status == _RUNNING)
        rescue = (growing | waited) & (retests_left > 0)
        retests_left -= rescue
        status[growing & ~rescue] = _DIVERGED
        status[waited & ~rescue] = _UNDETERMINED
        divergence.restart(rescue)  # the new H starts a new divergence window
        moving = status == _RUNNING
        still = held | rescue  # no correction move: waiting, or about to make test moves
        move = np.where((moving & ~still)[:, None], move, 0.0)
        robot.move(move, moving)
        steps[k] = np.where(still[:, None], np.nan, move)
        last_move = move
        no_step = held.copy()
        iterations += moving & ~still
        log.add(
            z=z,
            xi=estimate.xi,
            error_mm=estimate.error_mm,
            move_mm=move,
            weights=weights,
            tool_px=obs.tool_px,
            goal_px=goal_px,
            active=moving,
            camera_state=health.state,
            flags=health.flags,
            sigma_px=health.sigma_px,
            held=held & moving,
        )
        previous = obs
        k += 1
        again = moving & (rescue | (k == config.retest_after))
        if again.any():
            before_tests, before_offset_px = robot.position.copy(), offset_px
            H_new, valid_new, last = test_moves(again, k)
            H = np.where(again[:, None, None], H_new, H)
            h_valid = np.where(again[:, None], valid_new, h_valid)
            affine = affine_from_test_moves(H, D)
            offset_px = project_displacement(affine, offset)
            estimator.displaced(robot.position - before_tests, offset_px - before_offset_px)
            estimator.set_jacobian(H, D)
            previous = Observation(
                np.where(again[:, None, None], last.tool_px, obs.tool_px),
                np.where(again[:, None, None], last.target_px, obs.target_px),
                np.where(again[:, None], last.valid, obs.valid),
            )
            last_move = np.where(again[:, None], 0.0, last_move)
            holding_for[again] = 0
            # d2 and d3 judge correction steps made with the new test moves only
            no_step |= again
            steps[:k, again] = np.nan

    return ServoResult(
        status,
        iterations,
        np.stack(robot.trajectory),
        H,
        log.log(),
        camera_state,
        monitor.events(),
    )
