"""The keyed-peg procedure (issue 11): `pose_servo` on the keyed scene, then the guarded
insertion along the estimated hole axis (docs/orientation.md, "The scene").

1. The marks are found in every camera's first image (each track point by its hue).
2. `servo.pose.pose_servo`: the tool point to Δc in the tool's start frame (the peg's tip
   50 mm above the hole along the tool's axis), the tool's frame turned onto the
   target's (the orientation stage on the track points' contrasts), twice more on goal
   images corrected for the perspective of the offset (the tool's marks are Δc from the
   target's, so a camera sees them from another direction, which contrasts cannot tell
   from a turn), the tool point to Δc again, now in the frame the orientation reached,
   and once more with Δc = 0 on the corrected goal image. The position stages are the
   configuration's procedure; the workspace box applies to where the arm reports the
   tool point, in the frame of the stage's moves (`inner_box`).

   The corrected goal images (`keyed_goal.Perspective`): CALIBRATED, the default, self-calibrates
   every camera from the tool's marks at the poses the encoders reported in the frames so
   far and triangulates the block's pose (`core.selfcal.pose`, `keyed_goal`); a refined
   orientation stage starts with a turn towards the block's frame so estimated, and
   its goal images are the tool's marks turned to the block's frame where the tool point is
   (the turns are about it, so no offset's perspective is left to contrast), the last
   position stage's the tool point on the tool's own axis through the hole (the line the
   insertion travels: with the goal on the block's axis instead, the axis error moved
   the peg's tip onto the rim in the first paired runs). SECANT measures the image
   change of a move towards the target and extrapolates it (`core.orientation.offset`).
3. The force-guarded insertion along the tool's z axis as the robot reports it: the
   hole's axis as the orientation stages estimated it (`procedure.insert`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import msgspec
import numpy as np
from numpy.typing import NDArray

from ..core.orientation.termination import RotationStep
from ..core.selfcal.pose import TargetPose
from ..core.status import Status
from ..core.termination import Termination
from ..errors import MeasurementError
from ..methods import make_estimator
from ..servo import ServoConfig
from ..servo.pose import PoseResult, orientation_config, pose_servo
from ..servo.result import ServoResult
from .keyed import (
    GOAL_ABOVE_MM,
    HOLE_DEPTH_MM,
    HOLE_HALF_MM,
    PEG_HALF_MM,
    BlockPose,
    goal_offset_mm,
)
from .keyed_goal import DEFAULT_PERSPECTIVE, Perspective, calibrated_goal

if TYPE_CHECKING:
    from .config import DemoConfig
    from .evaluation import ErrorBudget
    from .keyed_world import KeyedWorld

__all__ = [
    "INSERT_TILT_DEG",
    "KeyedResult",
    "inner_box",
    "keyed_settings",
    "ready_to_insert",
    "run_keyed",
]

FloatArray = NDArray[np.float64]

ORIENTATION_STOP = Termination((RotationStep(0.1, count=2),), 30)
"""The orientation stage stops when two correction turns in a row were each under 0.1°,
after 30 turns at the latest (km-rls's turns at 0.05° never came three in a row)."""


INSERT_TILT_DEG = math.degrees(math.atan((HOLE_HALF_MM - PEG_HALF_MM) / HOLE_DEPTH_MM))
"""The largest estimated turn an orientation stage that ran to I_max may leave for the
insertion to be tried: the tilt at which the peg, centred at the hole's top, would touch
the walls at the hole's bottom (atan(clearance / depth) = 2.9°). The insertion is
force-guarded: a peg that meets a wall stops on it."""
READY_FRAMES = 5
"""The last frames of such a stage that must all show evidence of the goal near and
estimate a turn under `INSERT_TILT_DEG` (the monitor's isolation window)."""


def ready_to_insert(stage: ServoResult) -> bool:
    """Whether the last orientation stage leaves the peg turned well enough to insert:
    it converged, or it ran to I_max and its last `READY_FRAMES` frames all showed
    evidence that the goal is near and estimated a remaining turn under
    `INSERT_TILT_DEG` (a turn that keeps jumping back, as a contrast admitted and
    rejected by turns does, never meets a two-turns-in-a-row stop)."""
    status = Status(int(stage.status[0]))
    if status.converged:
        return True
    last = slice(-READY_FRAMES, None)
    turns = np.linalg.norm(stage.log.error_mm[last, 0], axis=-1)
    return bool(
        status == Status.MAX_ITERATIONS
        and len(turns) == READY_FRAMES
        and stage.log.evidence[last, 0].all()
        and np.all(turns < INSERT_TILT_DEG)
    )


CORRECTION_MOVE_MM = 35.0
"""The move towards the target that measures the perspective of Δc (the peg's tip goes
from 50 to 15 mm above the hole), mm."""
ORIENTATION_REFINEMENTS = 2
"""Orientation stages on the corrected goal images after the first (each measured where
the stage before left the tool)."""


def inner_box(
    lo: FloatArray, hi: FloatArray, frame: FloatArray, at: FloatArray
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """A box in `frame`'s coordinates about the point `at` whose every point lies in the
    task box [lo, hi]: the task box's half-widths h scaled by the largest s <= 1 for which
    the turned box fits about `at` (its task half-extent is |R| s h).

    Args:
        lo, hi: (3,) the box's corners, task frame, mm.
        frame: (3, 3) the stage's frame (its axes in task coordinates).
        at: (3,) where the stage starts, task frame, mm (inside the box).
    """
    lo, hi, at = np.asarray(lo, float), np.asarray(hi, float), np.asarray(at, float)
    half, margin = (hi - lo) / 2, np.minimum(hi - at, at - lo)
    R = np.asarray(frame, float)
    s = float(np.clip(np.min(margin / (np.abs(R) @ half)), 0.0, 1.0))
    c = R.T @ at
    return tuple(map(float, c - s * half)), tuple(map(float, c + s * half))  # type: ignore[return-value]


def keyed_settings(config: DemoConfig) -> tuple[ServoConfig, ServoConfig]:
    """The position stages' settings (`config.procedure` with Δc = `goal_offset_mm()`) and
    the orientation stage's (20° test turns, 4 frames a pose, `ORIENTATION_STOP`)."""
    proc = msgspec.structs.replace(config.procedure, goal_offset_mm=goal_offset_mm())
    return proc.servo_config(), orientation_config(termination=ORIENTATION_STOP)


@dataclass(frozen=True)
class KeyedResult:
    """One keyed-peg run, measured against the scene's ground truth.

    Attributes:
        status: how the last position stage ended (the orientation stage's:
            `orientation_status`).
        iterations: correction moves of each stage (position, orientation, the second
            orientation stage where the perspective is corrected, position).
        stages: how each stage ended.
        residual_mm: |m − (g + R_g Δc)|, the tool point from its goal, mm.
        tip_residual_mm: the peg's tip from its goal (50 mm above the hole on its axis), mm.
        orientation_error_deg: the angle between the tool's and the target's frames, deg.
        lateral_mm: the tip's distance from the hole's axis before the insertion, mm.
        end_offset_mm: (3,) m − (g + R_g Δc), task frame, mm.
        inserted, depth_mm, contact_force_n: the insertion (depth of the tip below the
            hole's top face along its axis).
        valid_fraction: (J, 2K) share of frames each camera saw each point in.
        seconds: wall-clock seconds per stage.
        tool_px: (T, J, 2) tracked tool point in every frame, px.
        target_px: (J, 2) tracked target point in the last frame, px.
        goal_px: (J, 2) the last position stage's goal image, px.
        first_images, last_images: J images (RGB) when asked for.
        budget: where the tool point's residual comes from (`scene.evaluation`: stop,
            goal image, tool mark; the goal image's share split into the target mark and
            the measured offset D), None where the last stage made no iteration.
        targets: the target's pose as each refined stage's goal images came from it
            (`calibrated_target`, or the stage before's where that fitted better:
            `keyed_goal.fitting_best`; empty with another `perspective`).
        calibrated: the target's pose from each refined stage's own calibration (where
            `targets` kept the earlier one, they differ).
        refused: why a refined stage fell back on the secant (`Perspective.CALIBRATED`).
        unrefined: why fewer refined orientation stages were made than asked
            (`PoseResult.unrefined`); "" where all were.
    """

    status: Status
    orientation_status: Status
    iterations: tuple[int, ...]
    stages: tuple[str, ...]
    residual_mm: float
    tip_residual_mm: float
    orientation_error_deg: float
    lateral_mm: float
    end_offset_mm: FloatArray
    inserted: bool
    depth_mm: float
    contact_force_n: float
    valid_fraction: FloatArray
    seconds: dict[str, float]
    tool_px: FloatArray
    target_px: FloatArray
    goal_px: FloatArray
    first_images: list[NDArray[np.uint8]]
    last_images: list[NDArray[np.uint8]]
    budget: ErrorBudget | None = None
    targets: tuple[TargetPose, ...] = ()
    calibrated: tuple[TargetPose, ...] = ()
    refused: tuple[str, ...] = ()
    unrefined: str = ""


def run_keyed(
    config: DemoConfig,
    block: BlockPose,
    rng: np.random.Generator,
    keep_images: bool = False,
    perspective: Perspective | str = DEFAULT_PERSPECTIVE,
) -> KeyedResult:
    """Run the keyed-peg procedure once in the physics scene (the module docstring).

    Args:
        config: scene (cameras, start, the hole's centre), tracking, and the position
            stages' procedure (its estimator, gain, stopping rule, test moves, box; its
            Δc is replaced by the keyed peg's).
        block: the block's pose.
        rng: the image noise.
        keep_images: keep the first and last images.
        perspective: where the goal images of the refined orientation stages and the
            last position stage come from (`Perspective`, or its value).

    Raises:
        ConfigError: the procedure's estimator needs true cameras; an unknown
            `perspective`.
        MarkingError, IKError, MeasurementError: as the scene and the servo raise them.
    """
    from ..core.orientation.offset import offset_corrected
    from .evaluation import error_budget
    from .keyed_world import KeyedWorld
    from .procedure import insert

    t0 = time.perf_counter()
    mode = Perspective.of(perspective)
    position, orientation = keyed_settings(config)
    proc = config.procedure
    lo, hi = proc.workspace_min_mm, proc.workspace_max_mm

    frames: list[FloatArray] = []  # the frame of each position stage's moves

    def in_frame(frame: FloatArray) -> ServoConfig:
        frames.append(frame)
        at = world.position_mm()[0]
        if np.allclose(frame[0], np.eye(3), atol=1e-6):  # the start frame: the task box
            return position
        low, high = inner_box(np.asarray(lo), np.asarray(hi), frame[0], at)
        box = replace(position.safety, workspace_min_mm=low, workspace_max_mm=high)
        return replace(position, safety=box)

    targets: list[TargetPose] = []
    fresh_poses: list[TargetPose] = []  # each refinement's own calibration's
    refused: list[str] = []

    def secant(world: KeyedWorld) -> KeyedWorld:
        # the tool point sits R Δc from the target, R the last position stage's frame
        offset = frames[-1] @ np.asarray(goal_offset_mm())
        return offset_corrected(world, offset, test_mm=CORRECTION_MOVE_MM, frames=4)  # type: ignore[return-value]

    def calibrated(world: KeyedWorld, for_position: bool) -> KeyedWorld:
        try:
            pose, goal, fresh = calibrated_goal(
                world, for_position, targets[-1] if targets else None
            )
        except MeasurementError as error:  # the secant still measures it
            refused.append(str(error))
            return secant(world)
        targets.append(pose)
        fresh_poses.append(fresh)
        return goal  # type: ignore[return-value]

    refine_orientation, refine_position = {
        Perspective.CALIBRATED: (
            lambda w: calibrated(w, False),
            lambda w: calibrated(w, True),
        ),
        Perspective.SECANT: (secant, secant),
        Perspective.NONE: (None, None),
    }[mode]

    with KeyedWorld(config.scene, block, rng, config.tracking) as world:
        t_setup = time.perf_counter()
        result: PoseResult = pose_servo(
            world,
            lambda: make_estimator(proc.estimator),
            lambda: make_estimator("km-rls-rotation"),
            position,
            orientation,
            position_in_frame=in_frame,
            refine_orientation=refine_orientation,
            refinements=ORIENTATION_REFINEMENTS,
            refine_position=refine_position,
        )
        t_servo = time.perf_counter()
        hole = np.asarray(config.scene.hole_mm, dtype=float)
        R_g = world.target_rotation
        goal = hole + R_g @ np.asarray(goal_offset_mm())
        offset = world.tool_true_mm() - goal
        tip_goal = hole - GOAL_ABOVE_MM * R_g[:, 2]
        tip_residual = float(np.linalg.norm(world.tip_true_mm() - tip_goal))
        angle = world.orientation_error_deg()
        last = list(world.frames.last)
        final = result.position
        J = config.scene.n_cameras
        goal_px = final.log.goal_px[-1, 0] if len(final.log.goal_px) else np.full((J, 2), np.nan)
        budget = None
        if len(final.log.goal_px):  # where the tool point's residual comes from (evaluation)
            obs_final = world.observations[-1]
            used = obs_final.tool_valid[0, :, 0] & obs_final.target_valid[0, :, 0]
            used &= final.log.weights[-1, 0] > 0
            if used.sum() >= 2:
                budget = error_budget(
                    world,
                    obs_final.tool_px[0, :, 0],
                    goal_px,
                    goal,
                    used,
                    obs_final.target_px[0, :, 0],
                )
        axis = world.orientation()[0][:, 2]  # the hole's axis as the tool now has it
        insertion = insert(world, final, axis) if ready_to_insert(result.orientation) else None
        t_insert = time.perf_counter()
        obs = world.observations
        tool_px = np.stack([o.tool_px[0, :, 0] for o in obs])
        seen = np.stack([np.concatenate([o.tool_valid[0], o.target_valid[0]], axis=1) for o in obs])
        times = world.times
        return KeyedResult(
            status=Status(int(final.status[0])),
            orientation_status=Status(int(result.orientation.status[0])),
            iterations=tuple(int(s.iterations[0]) for s in result.stages),
            stages=tuple(Status(int(s.status[0])).name for s in result.stages),
            budget=budget,
            residual_mm=float(np.linalg.norm(offset)),
            tip_residual_mm=tip_residual,
            orientation_error_deg=angle,
            lateral_mm=_lateral(world.tip_true_mm(), hole, R_g)
            if insertion is None
            else insertion.lateral_mm,
            end_offset_mm=offset,
            inserted=insertion is not None and insertion.inserted,
            depth_mm=insertion.depth_mm if insertion is not None else math.nan,
            contact_force_n=float(insertion.force_n) if insertion is not None else math.nan,
            valid_fraction=seen.mean(axis=0),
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
            target_px=obs[-1].target_px[0, :, 0],
            goal_px=goal_px,
            first_images=list(world.frames.first) if keep_images else [],
            last_images=last if keep_images else [],
            targets=tuple(targets),
            calibrated=tuple(fresh_poses),
            refused=tuple(refused),
            unrefined=result.unrefined,
        )


def _lateral(tip: FloatArray, hole: FloatArray, R_g: FloatArray) -> float:
    """The tip's distance from the hole's axis, mm."""
    d = tip - hole
    axis = R_g[:, 2]
    return float(np.linalg.norm(d - (d @ axis) * axis))
