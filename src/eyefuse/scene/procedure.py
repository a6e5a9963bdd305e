"""The product: the paper's peg-in-hole procedure (Section 4), on any world.

Procedure (paper Section 4): the marks are found in each camera's first image; three
test moves measure H; the servo brings the tool point to the goal, the target plus
dc = (0, 0, -50) mm (50 mm above the hole; the task frame's z points down); after
`retest_after` iterations new test moves near the target refine H; the stopping rule ends
the approach; a force-guarded move straight down inserts the peg.

The two steps, `approach` and `insert`, are the procedure on any `PegInHoleWorld`: the
MuJoCo scene in this process (`SceneWorld`, whose `run_peg_in_hole` measures the residual
from the scene's ground truth, for evaluation only), or a networked rig
(`eyefuse.nodes.world.NetworkWorld` inside `RobotInsertion`, whose robot makes the guarded
move itself and whose residual is judged from the robot's own report).

Two named procedures (`PROCEDURES`) differ only in estimator, gain and stopping rule:

| method | estimator | gain s | stopping rule |
|---|---|---|---|
| `paper` | the paper's Kalman filter, eq. (10)-(11) | 0.5 | d2 = 2 px or d3 = 1 mm |
| `km-rls` | eyefuse's known-motion RLS (`eyefuse.methods`) | 0.7 | covariance, η < 0.3 mm |
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated, Protocol

import msgspec
import numpy as np
from numpy.typing import NDArray

from ..core.safety import SafetyLimits
from ..core.status import Status
from ..core.stopping import CovarianceStop
from ..core.termination import Termination
from ..errors import ConfigError
from ..methods import make_estimator, method_spec
from ..servo import ServoConfig, ServoResult, servo
from ..world import World, WorldWrapper
from ._schema import Settings, integer, number
from .evaluation import ErrorBudget

if TYPE_CHECKING:
    from .config import DemoConfig, SceneConfig
    from .survey import MarkingReport
    from .world import InsertionResult

__all__ = [
    "INSERTION_TRAVEL_MM",
    "PROCEDURES",
    "GuardedMove",
    "PegInHoleResult",
    "PegInHoleWorld",
    "ProcedureConfig",
    "RobotInsertion",
    "approach",
    "insert",
    "run_peg_in_hole",
    "stopping_rule",
    "with_method",
]

FloatArray = NDArray[np.float64]

_GoalMm = Annotated[float, number(-200.0, 200.0)]
_BoxMm = Annotated[float, number(-1000.0, 1000.0)]
_COVARIANCE = re.compile(r"^\s*cov<(\d+(?:\.\d+)?)mm(?:/(\d+(?:\.\d+)?)mm)?\s*$")


def stopping_rule(text: str, max_iterations: int) -> Termination:
    """The stopping rule named by `text`, with I_max = `max_iterations`.

    Args:
        text: d2/d3 terms joined by '|' ("2p|1mm": d2 = 2 px or d3 = 1 mm), or the
            covariance stop "cov<0.3mm" (η = sqrt(|p|^2 + tr C) below 0.3 mm), optionally
            "cov<0.3mm/0.05mm" (or one more frame improves η by less than 0.05 mm).
        max_iterations: I_max.

    Raises:
        ConfigError: `text` is neither.
    """
    match = _COVARIANCE.match(text)
    if match is None:
        return Termination.parse(text, max_iterations)
    stop = CovarianceStop(float(match.group(1)), float(match.group(2) or 0.0))
    return Termination((stop,), max_iterations)


class ProcedureConfig(Settings, frozen=True):
    """One peg-in-hole procedure: estimator, gain, stopping rule, test moves, safety box.

    Attributes:
        estimator: a name in `eyefuse.methods` ("kalman": the paper's KF, eq. 10-11;
            "least_squares": eq. 9; "km-rls": eyefuse's); not the calibrated oracle.
        gain: s, down-scaling of each correction, 0 < s <= 1.
        termination: the stopping rule (`stopping_rule`), e.g. "2p|1mm" (d2 = 2 px or
            d3 = 1 mm) or "cov<0.3mm" (covariance stop).
        max_iterations: I_max.
        goal_offset_mm: dc, the goal relative to the target, task frame (z down), mm.
        test_move_mm: length of each test move, mm, along the paper's axes, z first:
            +z (down), then +x, then +y. Near the target the z move then starts at the
            goal and spans most of the depth interval dc spans, which is what R^j dc must
            carry into the images (the test moves do not return, so a z move made last
            would be measured 1.4 test-move lengths to the side). 35 mm leaves the ball
            8.5 mm above the cube for the x and y moves that follow.
        retest_after: new test moves after this many iterations (0: never).
        workspace_min_mm: (3,) corner of the safety box for the commanded tool point.
        workspace_max_mm: (3,) opposite corner; its z keeps the ball above the cube top.
            The box must lie within the arm's reach with the peg vertical
            (`scene.reach.check_reach`, checked before the procedure moves): the default
            is reached on a 13³ grid; the earlier (-250, 100, -200)..(400, 550, 150) mm
            was not (5 of its 8 corners, about a fifth of its volume).
        calibration_moves: after the first test moves, the six moves to the other
            corners of their box (`ServoConfig.calibration_moves`): what the self-
            calibrating estimator ("selfcal") needs to calibrate the cameras.
    """

    estimator: str = "kalman"
    gain: Annotated[float, number(0.01, 1.0)] = 0.5
    termination: str = "2p|1mm"
    max_iterations: Annotated[int, integer(1, 500)] = 60
    goal_offset_mm: tuple[_GoalMm, _GoalMm, _GoalMm] = (0.0, 0.0, -50.0)
    test_move_mm: Annotated[float, number(5.0, 150.0)] = 35.0
    retest_after: Annotated[int, integer(0, 500)] = 9
    workspace_min_mm: tuple[_BoxMm, _BoxMm, _BoxMm] = (-150.0, 180.0, -200.0)
    workspace_max_mm: tuple[_BoxMm, _BoxMm, _BoxMm] = (250.0, 450.0, 150.0)
    calibration_moves: bool = False

    def __post_init__(self) -> None:
        try:
            spec = method_spec(self.estimator)
        except ConfigError as error:
            raise ConfigError("procedure.estimator", self.estimator, error.allowed) from None
        if spec.needs_cameras or spec.moves != "translations":
            raise ConfigError(
                "procedure.estimator",
                self.estimator,
                "an estimator of translations that needs no true cameras",
            )
        try:
            stopping_rule(self.termination, self.max_iterations)
        except ConfigError as error:
            raise ConfigError("procedure.termination", self.termination, error.allowed) from None
        try:
            self.safety()
        except ConfigError as error:  # the corners are the wrong way round
            raise ConfigError(
                "procedure.workspace_min_mm", self.workspace_min_mm, error.allowed
            ) from None

    def safety(self) -> SafetyLimits:
        """The safety box for the commanded tool point."""
        return SafetyLimits(
            workspace_min_mm=self.workspace_min_mm, workspace_max_mm=self.workspace_max_mm
        )

    def servo_config(self) -> ServoConfig:
        """The servo settings this procedure implies."""
        t = self.test_move_mm
        return ServoConfig(
            test_moves_mm=((0.0, 0.0, t), (t, 0.0, 0.0), (0.0, t, 0.0)),
            gain=self.gain,
            termination=stopping_rule(self.termination, self.max_iterations),
            goal_offset_mm=self.goal_offset_mm,
            retest_after=self.retest_after or None,
            safety=self.safety(),
            calibration_moves=self.calibration_moves,
        )


PROCEDURES: dict[str, ProcedureConfig] = {
    "paper": ProcedureConfig(),
    "km-rls": ProcedureConfig(estimator="km-rls", gain=0.7, termination="cov<0.3mm"),
    "selfcal": ProcedureConfig(
        estimator="selfcal", gain=0.7, termination="cov<0.3mm", calibration_moves=True
    ),
}
"""The procedures the scene offers, by method name: the paper's, and eyefuse's estimator
in it (issue 5). km-rls's gain 0.7 was picked on `--seed 7` (4 runs per series of Table 4:
mean d 1.02 mm against 1.22 mm at the paper's 0.5), then fixed. Test moves, goal offset,
new test moves near the target, I_max, the box and the insertion are the same."""


def with_method(procedure: ProcedureConfig, method: str) -> ProcedureConfig:
    """`procedure` with the estimator, gain, stopping rule and calibration moves of
    `PROCEDURES[method]`."""
    if method not in PROCEDURES:
        raise ConfigError("method", method, "one of " + ", ".join(PROCEDURES))
    named = PROCEDURES[method]
    return msgspec.structs.replace(
        procedure,
        estimator=named.estimator,
        gain=named.gain,
        termination=named.termination,
        calibration_moves=named.calibration_moves,
    )


INSERTION_TRAVEL_MM = 120.0
"""How far the guarded insertion may go down before it stops without contact, mm."""


class PegInHoleWorld(World, Protocol):
    """A world that can make the procedure's last step, the force-guarded insertion."""

    def insert(
        self, max_travel_mm: float = INSERTION_TRAVEL_MM, direction: FloatArray | None = None
    ) -> InsertionResult:
        """Move straight down (task +z), or along `direction` (3,) (task frame), until the
        contact force threshold, at most `max_travel_mm`; say how it ended."""
        ...


def approach(world: World, procedure: ProcedureConfig) -> ServoResult:
    """The procedure's first step: test moves, the servo to the goal (target + dc), new
    test moves near it after `retest_after` iterations, the stopping rule.

    Raises:
        RankDeficientError, MeasurementError, ConfigError: as `eyefuse.servo`.
    """
    return servo(world, make_estimator(procedure.estimator), procedure.servo_config())


def insert(
    world: PegInHoleWorld, approached: ServoResult, direction: FloatArray | None = None
) -> InsertionResult | None:
    """The procedure's last step: the force-guarded move into the hole, straight down or
    along `direction` (3,), task frame (the keyed peg: the hole's axis as estimated).

    Only after an approach that converged: a stopped, diverged or unconverged approach
    (a camera lost, the arm misbehaving, I_max reached) leaves the arm where it is (None),
    since a guarded move of up to `INSERTION_TRAVEL_MM` from an unknown place is what a
    real arm must not be sent.
    """
    if not Status(int(approached.status[0])).converged:
        return None
    if direction is None:
        return world.insert(INSERTION_TRAVEL_MM)
    return world.insert(INSERTION_TRAVEL_MM, direction)


@dataclass(frozen=True)
class GuardedMove:
    """Where a robot's guarded move ended, as the robot reported it.

    Attributes:
        position_mm: (3,) the tool point at rest, task frame, mm.
        force_n: the contact force at rest, N (NaN: no sensor).
    """

    position_mm: tuple[float, float, float]
    force_n: float


class _GuardedWorld(World, Protocol):
    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> GuardedMove | None:
        """Move by `delta_mm` (3,) until the contact force exceeds `force_n`; where the arm
        stopped (None: the robot did not make it, the world says why)."""
        ...


class RobotInsertion(WorldWrapper):
    """A world whose robot makes the guarded move itself (a networked rig), as a
    `PegInHoleWorld`: the insertion is judged from the robot's own report of where the
    tool point came to rest and the configured hole (no ground truth; the simulated
    encoders are exact, a real arm's are as good as its calibration).

    Args:
        world: the rig (`guarded_move(delta_mm, force_n)`, e.g. `NetworkWorld`).
        scene: the hole (`hole_mm`, `hole_depth_mm`) and the contact force threshold.
    """

    def __init__(self, world: _GuardedWorld, scene: SceneConfig) -> None:
        super().__init__(world)
        self.scene = scene

    def insert(
        self, max_travel_mm: float = INSERTION_TRAVEL_MM, direction: FloatArray | None = None
    ) -> InsertionResult:
        """The guarded move straight down (or along `direction`, task frame); inserted when
        the tool point went at least half the hole's depth below its top face (NaN depth
        and force: the robot did not make the move, e.g. it stopped answering; the world
        says why)."""
        from .world import InsertionResult

        hole = np.asarray(self.scene.hole_mm)
        start = np.asarray(self.world.position_mm(), dtype=float).reshape(3)
        lateral = float(np.linalg.norm((start - hole)[:2]))
        world: _GuardedWorld = self.world  # type: ignore[assignment]
        down = np.array([0.0, 0.0, 1.0]) if direction is None else np.asarray(direction, float)
        delta = max_travel_mm * down / np.linalg.norm(down)
        done = world.guarded_move(delta, self.scene.contact_force_n)
        if done is None:
            return InsertionResult(False, math.nan, lateral, math.nan)
        depth = float(done.position_mm[2] - hole[2])
        return InsertionResult(depth >= self.scene.hole_depth_mm / 2, depth, lateral, done.force_n)


@dataclass(frozen=True)
class PegInHoleResult:
    """One run of the procedure, measured against the scene's ground truth.

    Attributes:
        status: how the approach ended.
        iterations: correction moves (test moves not counted).
        residual_mm: |m - (g + dc)|, tool point to goal when the approach stopped, mm.
        lateral_mm: horizontal distance of the tool point from the hole axis, mm.
        end_offset_mm: (3,) m - (g + dc), task frame, mm (Figure 5).
        inserted: the guarded move put the peg into the hole.
        depth_mm: how deep the tool point went below the hole's top face, mm.
        contact_force_n: contact force when the guarded move stopped, N.
        valid_fraction: (J,) share of frames in which each camera saw both marks.
        budget: where the residual comes from (stop, goal image, tool mark), mm.
        seconds: wall-clock seconds per stage.
        tool_px: (T, J, 2) tracked tool image in every frame (NaN where lost), px.
        target_px: (J, 2) tracked target in the last frame, px.
        goal_px: (J, 2) goal image in the last iteration (target + projected dc), px.
        first_images: J first images (RGB); empty unless asked for.
        last_images: J last images before the insertion (RGB); empty unless asked for.
        marking: what the survey found (None: marked by colour without a survey).
    """

    status: Status
    iterations: int
    residual_mm: float
    lateral_mm: float
    end_offset_mm: FloatArray
    inserted: bool
    depth_mm: float
    contact_force_n: float
    valid_fraction: FloatArray
    budget: ErrorBudget
    seconds: dict[str, float]
    tool_px: FloatArray
    target_px: FloatArray
    goal_px: FloatArray
    first_images: list[NDArray[np.uint8]]
    last_images: list[NDArray[np.uint8]]
    marking: MarkingReport | None = None


def run_peg_in_hole(
    config: DemoConfig, rng: np.random.Generator, keep_images: bool = False
) -> PegInHoleResult:
    """Run the procedure `config.procedure` once in the physics scene, and measure it
    against the scene's ground truth.

    Args:
        config: scene, tracking and procedure.
        rng: source of the image noise.
        keep_images: keep the first and last camera images in the result.

    Raises:
        ConfigError: before the arm moves, when the start or the goal (hole + Δc) lies
            outside the workspace box, or the box or the goal is out of the arm's reach
            (`scene.reach.check_reach`); or the servo settings contradict each other.
    """
    from .evaluation import error_budget
    from .reach import check_reach
    from .world import SceneWorld

    t0 = time.perf_counter()
    proc = config.procedure
    proc.servo_config()  # refuse contradicting settings before building the scene
    check_reach(config)
    hole = np.asarray(config.scene.hole_mm, dtype=float)
    goal = hole + np.asarray(proc.goal_offset_mm)
    aim, servo_proc = _aim(config)
    with SceneWorld(config.scene, rng, config.tracking, config.marking, proc.safety()) as world:
        t_setup = time.perf_counter()
        result = approach(world, servo_proc)
        t_servo = time.perf_counter()
        offset = world.tool_true_mm() - goal
        last = list(world.frames.last)
        goal_px = result.log.goal_px[-1, 0]
        final = world.observations[-1]
        used = final.valid[0] & (result.log.weights[-1, 0] > 0)  # the cameras the servo used
        budget = error_budget(world, final.tool_px[0], goal_px, goal, used, target_mm=aim)
        insertion = insert(world, result)
        t_insert = time.perf_counter()
        tool_px = np.stack([o.tool_px[0] for o in world.observations])
        valid = np.stack([o.valid[0] for o in world.observations])
        times = world.times
        lateral = float(np.linalg.norm((goal + offset - hole)[:2]))
        return PegInHoleResult(
            status=Status(int(result.status[0])),
            iterations=int(result.iterations[0]),
            residual_mm=float(np.linalg.norm(offset)),
            lateral_mm=lateral,
            end_offset_mm=offset,
            inserted=insertion is not None and insertion.inserted,
            depth_mm=insertion.depth_mm if insertion is not None else math.nan,
            contact_force_n=float(insertion.force_n) if insertion is not None else math.nan,
            valid_fraction=valid.mean(axis=0),
            budget=budget,
            seconds={
                "setup": t_setup - t0,
                "servo": t_servo - t_setup,
                "insertion": t_insert - t_servo,
                "render": times.render_s,
                "track": times.track_s,
                "control": times.control_s,
                "frames": float(times.frames),
            },
            tool_px=tool_px,
            target_px=world.observations[-1].target_px[0],
            goal_px=goal_px,
            first_images=list(world.frames.first) if keep_images else [],
            last_images=last if keep_images else [],
            marking=world.marking,
        )


def _aim(config: DemoConfig) -> tuple[FloatArray, ProcedureConfig]:
    """The point the target's marking aims at and the procedure that reaches the goal from
    it: the hole's centre and `config.procedure`, or with `marking.centres = "outline"`
    the ring's centre (`scene.mjcf.TARGET_MARK_CENTRE_MM` above the hole's opening, task
    z down) and dc shifted by as much, so that the goal stays the hole + dc."""
    from .mjcf import TARGET_MARK_CENTRE_MM

    hole = np.asarray(config.scene.hole_mm, dtype=float)
    proc = config.procedure
    if config.marking.centres != "outline":
        return hole, proc
    up = np.array([0.0, 0.0, TARGET_MARK_CENTRE_MM])
    x, y, z = (float(v) for v in np.asarray(proc.goal_offset_mm) + up)
    return hole - up, msgspec.structs.replace(proc, goal_offset_mm=(x, y, z))
