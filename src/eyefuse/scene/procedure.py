"""The product: the paper's peg-in-hole procedure (Section 4) on the simulated PUMA.

Procedure (paper Section 4): the marks are found in each camera's first image; three
test moves measure H; the servo brings the tool point to the goal, the target plus
dc = (0, 0, -50) mm (50 mm above the hole; the task frame's z points down); after
`retest_after` iterations new test moves near the target refine H; the stopping rule ends
the approach; a force-guarded move straight down inserts the peg. The residual is measured
from the scene's ground truth, for evaluation only.

Two named procedures (`PROCEDURES`) differ only in estimator, gain and stopping rule:

| method | estimator | gain s | stopping rule |
|---|---|---|---|
| `paper` | the paper's Kalman filter, eq. (10)-(11) | 0.5 | d2 = 2 px or d3 = 1 mm |
| `km-rls` | eyefuse's known-motion RLS (`eyefuse.methods`) | 0.7 | covariance, η < 0.3 mm |
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Annotated

import msgspec
import numpy as np
from numpy.typing import NDArray

from eyefuse.core.safety import SafetyLimits
from eyefuse.core.status import Status
from eyefuse.core.stopping import CovarianceStop
from eyefuse.core.termination import Termination
from eyefuse.errors import ConfigError
from eyefuse.methods import make_estimator, method_spec
from eyefuse.scene._schema import Settings, integer, number
from eyefuse.scene.evaluation import ErrorBudget
from eyefuse.servo import ServoConfig, servo

if TYPE_CHECKING:
    from eyefuse.scene.config import DemoConfig

__all__ = [
    "PROCEDURES",
    "PegInHoleResult",
    "ProcedureConfig",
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

    def __post_init__(self) -> None:
        try:
            spec = method_spec(self.estimator)
        except ConfigError as error:
            raise ConfigError("procedure.estimator", self.estimator, error.allowed) from None
        if spec.needs_cameras:
            raise ConfigError(
                "procedure.estimator", self.estimator, "an estimator that needs no true cameras"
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
        )


PROCEDURES: dict[str, ProcedureConfig] = {
    "paper": ProcedureConfig(),
    "km-rls": ProcedureConfig(estimator="km-rls", gain=0.7, termination="cov<0.3mm"),
}
"""The procedures the scene offers, by method name: the paper's, and eyefuse's estimator
in it (issue 5). km-rls's gain 0.7 was picked on `--seed 7` (4 runs per series of Table 4:
mean d 1.02 mm against 1.22 mm at the paper's 0.5), then fixed. Test moves, goal offset,
new test moves near the target, I_max, the box and the insertion are the same."""


def with_method(procedure: ProcedureConfig, method: str) -> ProcedureConfig:
    """`procedure` with the estimator, gain and stopping rule of `PROCEDURES[method]`."""
    if method not in PROCEDURES:
        raise ConfigError("method", method, "one of " + ", ".join(PROCEDURES))
    named = PROCEDURES[method]
    return msgspec.structs.replace(
        procedure, estimator=named.estimator, gain=named.gain, termination=named.termination
    )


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


def run_peg_in_hole(
    config: DemoConfig, rng: np.random.Generator, keep_images: bool = False
) -> PegInHoleResult:
    """Run the procedure `config.procedure` once in the physics scene.

    Args:
        config: scene, tracking and procedure.
        rng: source of the image noise.
        keep_images: keep the first and last camera images in the result.

    Raises:
        ConfigError: before the arm moves, when the start or the goal (hole + Δc) lies
            outside the workspace box, or the box or the goal is out of the arm's reach
            (`scene.reach.check_reach`); or the servo settings contradict each other.
    """
    from eyefuse.scene.evaluation import error_budget
    from eyefuse.scene.reach import check_reach
    from eyefuse.scene.world import SceneWorld

    t0 = time.perf_counter()
    proc = config.procedure
    servo_config = proc.servo_config()
    check_reach(config)
    with SceneWorld(config.scene, rng, config.tracking) as world:
        t_setup = time.perf_counter()
        result = servo(world, make_estimator(proc.estimator), servo_config)
        t_servo = time.perf_counter()
        goal = np.asarray(config.scene.hole_mm) + np.asarray(proc.goal_offset_mm)
        offset = world.tool_true_mm() - goal
        last = list(world.frames.last)
        goal_px = result.log.goal_px[-1, 0]
        final = world.observations[-1]
        used = final.valid[0] & (result.log.weights[-1, 0] > 0)  # the cameras the servo used
        budget = error_budget(world, final.tool_px[0], goal_px, goal, used)
        insertion = world.insert()
        t_insert = time.perf_counter()
        tool_px = np.stack([o.tool_px[0] for o in world.observations])
        valid = np.stack([o.valid[0] for o in world.observations])
        times = world.times
        hole = np.asarray(config.scene.hole_mm)
        lateral = float(np.linalg.norm((goal + offset - hole)[:2]))
        return PegInHoleResult(
            status=Status(int(result.status[0])),
            iterations=int(result.iterations[0]),
            residual_mm=float(np.linalg.norm(offset)),
            lateral_mm=lateral,
            end_offset_mm=offset,
            inserted=insertion.inserted,
            depth_mm=insertion.depth_mm,
            contact_force_n=float(insertion.force_n),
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
        )
