"""THE servo loop (paper Section 2.2), one implementation for every world.

Start: make the three Cartesian test moves d_i and measure their images, H (eq. 7), each
test move made `test_repeats` times (there and back) and averaged (Section 3.1). Then
every iteration runs these phases, in this order (`servo` is the one place that says so):

1. `observe`: a frame; z = f_m - f_g with the goal image carrying the relative goal
   offset Δc through R̂^j = F^j D⁻¹ (eq. 4, 7).
2. `judge_cameras`: the camera monitor weighs the cameras (weights (B, J); invalid,
   rejected and isolated cameras weigh 0, no special path).
3. `stop`: the termination criteria (Section 3: d2, d3, I_max) on the frame, before it
   is estimated; a run that stops simply stops moving.
4. `estimate`: ξ from the frame (eq. 9 or 10-11), unless the cameras in use do not
   determine a 3D move (the run holds still).
5. `bound`: the correction move -s·D ξ (eq. 5), bounded by the safety limits.
6. `rescue`: a run held too long, or whose estimated error keeps growing, makes new test
   moves (`held_retests`) and else stops (UNDETERMINED, DIVERGED).
7. `move`: command the moves and record the iteration.
8. `new_test_moves`: after `retest_after` iterations (Section 4, Table 3) or for a
   rescue, new test moves near the target; the estimator hears of them through its one
   hook `Estimator.new_test_moves`.

The loop sees only the world's image measurements, its own commanded moves and the
robot's encoder reading of its position (for the workspace box); B runs go through it at
once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..core.affine import affine_from_test_moves, project_displacement
from ..core.estimators.base import Estimate, Estimator, Frame
from ..core.fusion import image_error
from ..core.health import CameraHealth, CameraMonitor, Evidence, HealthSettings
from ..core.lastaxis import norm_last
from ..core.rank import RankWatch
from ..core.safety import DivergenceWatch, bound_move, inside_box
from ..core.selfcal.motions import spread_moves
from ..core.status import CONVERGED, Status
from ..core.termination import Progress
from ..errors import RankDeficientError
from ..world import Observation, World
from .config import ServoConfig, check_world
from .determinacy import measure_test_moves, min_score, rank_watch
from .evidence import evidence, removable_error
from .result import LogRecorder, ServoResult
from .test_moves import ServoWorld, check_test_moves

__all__ = ["servo"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# the statuses the loop sets, as plain ints: numpy compares and stores an int directly,
# an IntEnum member only after looking its type up for array hooks (about 1.5 µs a use)
_RUNNING = int(Status.RUNNING)
_ABORTED = int(Status.ABORTED)
_UNDETERMINED = int(Status.UNDETERMINED)
_DIVERGED = int(Status.DIVERGED)

NO_TEST_MOVE = (
    "a test move was possible neither way: it would leave the workspace box, or the robot "
    "said it cannot make it (World.can_move); a start farther from the box's walls and the "
    "arm's limits, or shorter test moves, would help"
)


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
            a fusion matrix H good enough to determine a 3D move (the message says what
            would help: longer test moves, another camera, a wider baseline).
        MeasurementError: the world returned observations of the wrong shape or kind, or
            a start position that is not a finite (B, 3) array.
        ConfigError: the world has no runs, or the start lies outside the workspace box.
        ResourceError: the runs and iterations would not fit in the memory available.

    A run whose arm does not move as commanded stops ROBOT_MISMATCH or STALLED (the
    batch goes on); `docs/safety.md` lists every check.
    """
    with np.errstate(all="ignore"):  # garbage pixels are handled explicitly, not warned
        run = start(world, estimator, config or ServoConfig())
        while True:
            observe(run)
            judge_cameras(run)
            if not stop(run):
                break
            estimate(run)
            bound(run)
            rescue(run)
            move(run)
            new_test_moves(run)
        return run.result()


@dataclass(eq=False)
class RunState:
    """Everything the loop keeps for B runs; the phases read and update it in place.

    Collaborators: `robot`, `estimator`, `config`, `monitor`, `divergence`, `rank`, `log`.
    Across iterations: `k` (iterations so far), `status` (B,) int8, `iterations` (B,)
    correction moves, `H` (B, 2J, 3) px, `h_valid` (B, J) and `h_noise` (B,) (the
    variance of H's entries, `_measure_test_moves`) from the test moves,
    `affine` (B, J, 2, 3) px/mm, `offset_px` (B, J, 2) the image of Δc, `previous` the
    previous frame, `last_move` (B, 3) mm, `steps` (I_max, B, 3) correction moves (NaN
    where a run held), `no_step` (B,) no correction step since the previous frame,
    `holding_for` (B,), `retests_left` (B,), `camera_state` (B, J), `estimate` (the
    latest, read by the termination criteria).
    This iteration's, set by one phase for the later ones: `obs`, `seen`, `goal_px`,
    `z_seen` (observe), `health` (judge_cameras), `active` (stop), `held`, `z`
    (estimate), `move_mm`, `bad` (bound), `rescued` (rescue), `moving` (move).
    """

    robot: ServoWorld
    estimator: Estimator
    config: ServoConfig
    monitor: CameraMonitor
    divergence: DivergenceWatch
    rank: RankWatch
    log: LogRecorder
    status: NDArray[np.int8]
    iterations: NDArray[np.int64]
    H: FloatArray
    h_valid: BoolArray
    h_noise: FloatArray
    affine: FloatArray
    offset_px: FloatArray
    previous: Observation
    last_move: FloatArray
    steps: FloatArray
    no_step: BoolArray
    holding_for: NDArray[np.int64]
    retests_left: NDArray[np.int64]
    camera_state: NDArray[np.int8]
    # this iteration's (placeholders until the first iteration sets them)
    obs: Observation
    seen: BoolArray
    goal_px: FloatArray
    z_seen: FloatArray
    active: BoolArray
    held: BoolArray
    z: FloatArray
    move_mm: FloatArray
    bad: BoolArray
    rescued: BoolArray
    moving: BoolArray
    health: CameraHealth | None = None
    estimate: Estimate | None = None
    k: int = 0
    reasons: list[str] = field(default_factory=list)
    removable_first: FloatArray = field(default_factory=lambda: np.zeros(0))
    evidence: BoolArray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    @property
    def goal_offset(self) -> FloatArray:
        """(3,) Δc, mm (`ServoConfig.goal_offset_mm`)."""
        return np.asarray(self.config.goal_offset_mm, dtype=float)

    def hear_robot(self) -> None:
        """Stop the running runs whose arm did not do what it was told (ROBOT_MISMATCH,
        STALLED; `ServoWorld.move` compared every move with the robot's report)."""
        failed = (self.robot.stopped != 0) & (self.status == _RUNNING)
        self.status[failed] = self.robot.stopped[failed]
        for b in np.flatnonzero(failed):
            self.reasons[b] = self.robot.reasons[b]

    @property
    def cameras(self) -> CameraHealth:
        """This iteration's verdict of the camera monitor (`judge_cameras` made it)."""
        assert self.health is not None, "judge_cameras runs before the other phases"
        return self.health

    @property
    def current(self) -> Estimate:
        """This iteration's estimate (`estimate` made it)."""
        assert self.estimate is not None, "estimate runs before bound and move"
        return self.estimate

    def result(self) -> ServoResult:
        """The outcome so far."""
        return ServoResult(
            self.status,
            self.iterations,
            np.stack(self.robot.trajectory),
            self.H,
            self.log.log(self.robot.B, self.robot.J),
            self.camera_state,
            self.monitor.events(),
            tuple(self.reasons),
        )


def start(world: World, estimator: Estimator, config: ServoConfig) -> RunState:
    """Section 2.2, step 1: the first test moves give H (eq. 7) and R̂ = H D⁻¹ (eq. 4);
    the estimator is reset and told of them (zero displacement)."""
    check_world(config, world.n_runs, world.n_cameras)
    robot = ServoWorld(world, config.safety)
    B, J, D, safety = robot.B, robot.J, config.D, config.safety
    health = config.health or HealthSettings(detect=False)
    monitor = CameraMonitor(health, B, J, D, config.h_noise, safety.min_conditioning)
    status = np.full(B, _RUNNING, dtype=np.int8)
    reasons = [""] * B
    robot.log_poses()
    begin_mm = robot.position.copy()
    H, h_valid, last, failed, quality, h_noise = measure_test_moves(
        robot, monitor, config, np.ones(B, bool), 0
    )
    if config.calibration_moves:
        last = calibration_tour(robot, config, begin_mm, ~failed, last)
    poses = robot.take_poses(np.ones(B, bool))
    arm_ok = robot.stopped == 0
    status[failed & arm_ok] = _ABORTED
    for b in np.flatnonzero(failed & arm_ok):
        reasons[b] = NO_TEST_MOVE
    if arm_ok.any():  # a run whose arm failed says so, not that its cameras are bad
        if quality is None:
            cond = check_test_moves(H[arm_ok], h_valid[arm_ok], safety)
            undetermined = np.zeros(B, dtype=bool)
            undetermined[arm_ok] = cond < safety.min_conditioning
        else:
            undetermined = arm_ok & ~quality.determined
            if (arm_ok & ~failed).any() and undetermined[arm_ok & ~failed].all():
                raise RankDeficientError(
                    "the test moves give a fusion matrix H that does not determine a 3D "
                    f"move in any run: {quality.describe(int(np.argmax(arm_ok)))}"
                )
            for b in np.flatnonzero(undetermined & (status == _RUNNING)):
                reasons[b] = quality.describe(int(b))
        status[undetermined & (status == _RUNNING)] = _UNDETERMINED
    affine = affine_from_test_moves(H, D)
    offset_px = project_displacement(affine, np.asarray(config.goal_offset_mm, dtype=float))
    estimator.reset(B, J)
    estimator.new_test_moves(H, D, np.zeros((B, 3)), np.zeros((B, J, 2)))
    estimator.test_poses(*poses)
    K = config.termination.max_iterations
    run = RunState(
        robot=robot,
        estimator=estimator,
        config=config,
        monitor=monitor,
        divergence=DivergenceWatch(B, safety),
        rank=rank_watch(H, config, monitor, h_noise),
        h_noise=h_noise,
        log=LogRecorder(K),
        status=status,
        iterations=np.zeros(B, dtype=np.int64),
        H=H,
        h_valid=h_valid,
        affine=affine,
        offset_px=offset_px,
        previous=last,
        last_move=np.zeros((B, 3)),
        steps=np.full((K, B, 3), np.nan),
        no_step=np.zeros(B, dtype=bool),
        holding_for=np.zeros(B, dtype=np.int64),
        retests_left=np.full(B, config.held_retests, dtype=np.int64),
        camera_state=np.zeros((B, J), dtype=np.int8),
        obs=last,
        seen=h_valid,
        goal_px=np.zeros((B, J, 2)),
        z_seen=np.zeros((B, 2 * J)),
        active=np.zeros(B, dtype=bool),
        held=np.zeros(B, dtype=bool),
        z=np.zeros((B, 2 * J)),
        move_mm=np.zeros((B, 3)),
        bad=np.zeros(B, dtype=bool),
        rescued=np.zeros(B, dtype=bool),
        moving=np.zeros(B, dtype=bool),
        reasons=reasons,
    )
    run.hear_robot()
    return run


def calibration_tour(
    robot: ServoWorld, config: ServoConfig, begin_mm: FloatArray, runs: BoolArray,
    last: Observation,
) -> Observation:  # fmt: skip
    """`ServoConfig.calibration_moves`: the six moves of `spread_moves` from where the test
    moves ended, a frame at every corner; the tool ends where it began, and that frame is
    the new `last`. The runs whose corners all lie in the workspace box and that the
    robot says it can reach from here (`World.can_move`, asked corner by corner; the
    tour runs along the edges of the test moves' small box between them) make it; the
    others skip it (their estimator has the test poses only)."""
    D = config.D
    signs = np.sign(np.linalg.solve(D, (robot.position - begin_mm).T).T)  # (B, 3)
    signs = np.where(signs == 0, 1.0, signs)
    tours = np.stack([spread_moves(D, s) for s in signs], axis=1)  # (6, B, 3)
    corners = robot.position[None] + np.cumsum(tours, axis=0)
    go = runs & (robot.stopped == 0)
    go &= np.all([inside_box(c, config.safety) for c in corners], axis=0)
    for corner in corners[:-1]:  # the last is where the tour began
        go &= robot.can_move(corner - robot.position, go)
    for move in tours:
        robot.move_in_pieces(np.where(go[:, None], move, 0.0), go)
        here = robot.observe_averaged(config.frames_per_pose)
    return last.where(go, here) if go.any() else last


def observe(run: RunState) -> None:
    """Section 2.2, step 2: a frame and the stacked image error z = f_m - f_g (eq. 7) of
    the cameras that see both points and saw the test moves; the goal image is the
    target's plus Δc projected through R̂ (eq. 4)."""
    obs = run.obs = run.robot.observe()
    run.seen = obs.valid & run.h_valid
    run.goal_px = obs.target_px + run.offset_px
    run.z_seen = image_error(obs.tool_px, run.goal_px, run.seen)


def judge_cameras(run: RunState) -> None:
    """The camera monitor weighs the cameras (weights W of eq. 9 with weights); the
    divergence window restarts where the cameras in use changed."""
    obs, prev = run.obs, run.previous
    run.health = run.monitor.assess(
        Evidence(
            iteration=run.k, tool_px=obs.tool_px, target_px=obs.target_px, valid=run.seen,
            previous_tool_px=prev.tool_px, previous_target_px=prev.target_px,
            previous_valid=prev.valid & run.h_valid, moved_mm=run.last_move,
            affine=run.affine, H=run.H, z=run.z_seen, running=run.status == _RUNNING,
        )
    )  # fmt: skip
    # the divergence window compares estimates made with the same cameras only
    run.divergence.restart(run.health.changed)


def stop(run: RunState) -> bool:
    """Section 3: the termination criteria d2, d3 on this frame (before it is estimated),
    then I_max, enforced here only. Only I_max ends a coarse phase before new test moves
    (Section 4) or a run without a correction step since the previous frame, and a claim
    of convergence stands only on a frame that is evidence for it (`servo.evidence`,
    unless `require_evidence` is off).

    Returns:
        Whether any run is still running.
    """
    config, obs, health = run.config, run.obs, run.cameras
    termination = config.termination
    in_use = health.weights > 0
    progress = Progress(
        run.k,
        obs.tool_px,
        run.previous.tool_px,
        in_use & run.previous.valid,
        run.steps[: run.k],
        run.affine,
        run.estimate,
    )
    stopped = termination.check_criteria(progress)
    coarse = config.retest_after is not None and run.k < config.retest_after
    stopped[run.no_step | coarse] = _RUNNING
    if config.require_evidence:
        weights, obs = run.cameras.weights, run.obs
        frame = removable_error(run.H, obs.tool_px, run.goal_px, weights, run.monitor)
        if run.k == 0:  # the first frame's, of the cameras the monitor let in
            run.removable_first = frame[0]
        run.evidence = evidence(frame, run.removable_first)
        stopped[CONVERGED[stopped] & ~run.evidence] = _RUNNING
    else:  # the paper's criteria alone: not judged (and not paid for)
        run.evidence = np.ones(run.status.shape, dtype=bool)
    stopped = termination.with_max_iterations(run.k, stopped)
    newly = (run.status == _RUNNING) & (stopped != _RUNNING)
    run.status[newly] = stopped[newly]
    active = run.active = run.status == _RUNNING
    run.camera_state = np.where(active[:, None], health.state, run.camera_state)
    return bool(active.any())


def estimate(run: RunState) -> None:
    """Section 2.2, step 2: estimate ξ (eq. 9, or 10-11) from z of the cameras in use;
    a run whose cameras in use do not determine a 3D move is held still."""
    obs, active, weights = run.obs, run.active, run.cameras.weights
    in_use = weights > 0
    held = run.held = active & (run.rank(weights) < min_score(run.config))
    run.holding_for = np.where(held, run.holding_for + 1, 0)
    # the cameras in use are the seen ones unless the monitor rejected some
    z = run.z_seen
    if not np.array_equal(in_use, run.seen):
        z = image_error(obs.tool_px, run.goal_px, in_use)
    run.z = z
    frame = Frame(
        z, obs.tool_px, run.goal_px, weights, run.last_move, obs.target_px, run.goal_offset
    )
    run.estimate = run.estimator.update(frame)


def bound(run: RunState) -> None:
    """The correction move -s·d_e = -s·D ξ (eq. 5), bounded by the safety limits; a run
    whose move cannot be made safe is ABORTED."""
    held, active, est = run.held, run.active, run.current
    proposal = np.where(held[:, None], 0.0, -run.config.gain * est.error_mm)
    run.move_mm, run.bad = bound_move(proposal, run.robot.position, run.config.safety)
    run.divergence.add(np.where(held | ~active, np.nan, norm_last(est.error_mm)))
    run.status[active & run.bad & ~held] = _ABORTED


def rescue(run: RunState) -> None:
    """A diverging run, or one held too long, makes new test moves (a fresh H may be free
    of the noise accident or the bad camera behind it) if it has some left; else it
    stops DIVERGED or UNDETERMINED."""
    held, active = run.held, run.active
    running = run.status == _RUNNING
    growing = active & run.divergence.diverging() & running
    waited = held & (run.holding_for > run.config.safety.hold_iterations) & running
    rescued = run.rescued = (growing | waited) & (run.retests_left > 0)
    run.retests_left -= rescued
    run.status[growing & ~rescued] = _DIVERGED
    run.status[waited & ~rescued] = _UNDETERMINED
    run.divergence.restart(rescued)  # the new H starts a new divergence window


def move(run: RunState) -> None:
    """Section 2.2, step 2: make the correction moves of the running runs (none where a
    run holds or is about to make test moves) and record the iteration."""
    held, rescued, obs, health, est = run.held, run.rescued, run.obs, run.cameras, run.current
    moving = run.moving = run.status == _RUNNING
    still = held | rescued  # no correction move: waiting, or about to make test moves
    step = np.where((moving & ~still)[:, None], run.move_mm, 0.0)
    at_frame = run.robot.position
    run.robot.move(step, moving)
    run.hear_robot()
    run.steps[run.k] = np.where(still[:, None], np.nan, step)
    run.last_move = step
    run.no_step = held.copy()
    run.iterations += moving & ~still
    run.log.add(
        z=run.z,
        xi=est.xi,
        error_mm=est.error_mm,
        move_mm=step,
        weights=health.weights,
        tool_px=obs.tool_px,
        goal_px=run.goal_px,
        active=moving,
        camera_state=health.state,
        flags=health.flags if est.flags is None else health.flags | est.flags,
        mode=np.full(moving.shape, -1, np.int8) if est.mode is None else est.mode,
        sigma_px=health.sigma_px,
        held=held & moving,
        position_mm=at_frame,
        evidence=run.evidence,
    )
    run.previous = obs
    run.k += 1


def new_test_moves(run: RunState) -> None:
    """Section 4 / Table 3: new test moves near the target after `retest_after`
    iterations, or for a rescued run. H, R̂ and the image of Δc are replaced in those
    runs; the estimator is told how far the tool moved since its last frame (this
    iteration's correction move and the test moves) and the goal images with it; d2 and
    d3 judge only correction steps made with the new test moves."""
    moving, rescued, obs = run.moving, run.rescued, run.obs
    again = moving & (run.status == _RUNNING) & (rescued | (run.k == run.config.retest_after))
    if not again.any():
        return
    config, robot = run.config, run.robot
    before_mm, before_offset_px = robot.position.copy(), run.offset_px
    robot.log_poses()
    H_new, valid_new, last, failed, _, h_noise = measure_test_moves(
        robot, run.monitor, config, again, run.k
    )
    poses = robot.take_poses(again)
    run.h_noise[again] = h_noise[again]
    run.hear_robot()
    for b in np.flatnonzero(failed & (run.status == _RUNNING)):
        run.reasons[b] = NO_TEST_MOVE
    run.status[failed & (run.status == _RUNNING)] = _ABORTED
    run.H = np.where(again[:, None, None], H_new, run.H)
    run.h_valid = np.where(again[:, None], valid_new, run.h_valid)
    run.affine = affine_from_test_moves(run.H, config.D)
    run.offset_px = project_displacement(run.affine, np.asarray(config.goal_offset_mm, float))
    run.rank.new_jacobian(run.H)
    # the estimator's next frame reports no move in these runs (the test moves came
    # in between): this iteration's correction move and the test moves are told here
    moved_mm = np.where(again[:, None], run.last_move + (robot.position - before_mm), 0.0)
    run.estimator.new_test_moves(run.H, config.D, moved_mm, run.offset_px - before_offset_px)
    run.estimator.test_poses(*poses)

    run.previous = obs.where(again, last)
    run.last_move = np.where(again[:, None], 0.0, run.last_move)
    run.holding_for[again] = 0
    run.no_step |= again
    run.steps[: run.k, again] = np.nan
