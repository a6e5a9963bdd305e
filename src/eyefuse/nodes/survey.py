"""The survey on the networked rig: the arm visits the survey box before the operator marks
the target, and every camera is self-calibrated from the tool's images there.

The moves are `scene.survey.survey_moves` (the three test-move directions, flipped where
the workspace box needs it, the corners they leave out, back to the start: the tool at
the eight corners of a box of side `side_mm`), in pieces of at most
`scene.survey.SURVEY_STEP_MM`, a frame from every camera after each piece. Each camera
that has not marked yet answers those frames with its tool found by its colour and no
target (`Trigger.survey`, `nodes.operator_target.survey_marks`). The known 3-D points are
the robot's own reports relative to the start; each camera is calibrated from its tool's
images at them with `core.selfcal.calibrate` and `scene.survey.SURVEY_CALIBRATION`, as the
scene's survey does. Progress and, at the end, every camera's model (or why it has none)
go to `servo/survey` as `SurveyStatus`; the operator's page turns a click in one view into
suggestions in the others from them (`ui.marking.EpipolarSuggester`).

Why in the servo node, on the operator's request, before the start: the survey's moves
are robot moves, and only the servo is paired with the robot; it sends them as it sends
every move (`NetworkWorld.move`: signed, one at a time, the robot node's limits and
watchdog apply, a refusal or a halt stops the servo; before the first, the robot is asked
whether it can reach each corner from the start, and a corner it cannot reach fails the
survey with the robot's reason before anything moves), and its frames are gathered as the
loop's are (captured after the arm settled). The page's process holds no robot pairing and
should not move the arm; it shows the survey and uses its models. The arm ends where it
started, so the servo's procedure then begins as without the survey; its frames are not
`Frame`s and its commands are counted (`SurveyResult.commands`) so that a replay of the
recording numbers the procedure's commands after them.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..core.safety import SafetyLimits
from ..errors import ConfigError
from .schema import SurveyCamera, SurveyStatus

if TYPE_CHECKING:
    from ..core.selfcal import CameraModel
    from .operator import LiveStatus
    from .world import NetworkWorld

__all__ = ["Survey", "SurveyResult", "model_of", "run_survey", "survey_steps"]

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SurveyResult:
    """What the survey found.

    Attributes:
        positions_mm: (K, 3) the robot's reported positions at the survey's frames,
            relative to the start, mm.
        tool_px: (K, J, 2) the tool in every frame (NaN: not found).
        cameras: (J,) each camera's calibration, as published.
        reason: why the survey stopped early ("" it did not).
        commands: commands sent to the robot: its moves, and the checks asked first
            (the survey's corners, `NetworkWorld.can_move`: one out of the robot's reach
            fails the survey before anything moves).
    """

    positions_mm: FloatArray
    tool_px: FloatArray
    cameras: tuple[SurveyCamera, ...]
    reason: str
    commands: int

    @property
    def calibrated(self) -> list[str]:
        return [c.camera for c in self.cameras if not c.reason]


def survey_steps(side_mm: float, start_mm: FloatArray, limits: SafetyLimits) -> FloatArray:
    """(K - 1, 3) the survey's moves cut into pieces of at most `SURVEY_STEP_MM`, mm.

    Raises:
        ConfigError: the box does not fit the workspace box from the start.
    """
    from ..scene.survey import SURVEY_STEP_MM, survey_moves

    steps = []
    for m in survey_moves(side_mm, start_mm, limits):
        pieces = int(np.ceil(np.linalg.norm(m) / SURVEY_STEP_MM - 1e-9))
        steps += [m / pieces] * pieces
    return np.array(steps)


def model_of(camera: SurveyCamera) -> CameraModel | None:
    """The published calibration as a `core.selfcal.CameraModel` (None: not calibrated)."""
    from ..core.selfcal import CameraModel

    if camera.reason or len(camera.P) != 12:
        return None
    try:
        return CameraModel(
            np.reshape(camera.P, (3, 4)), np.array(camera.k), np.array(camera.c), camera.scale_px
        )
    except ConfigError:  # a corrupt model is no model
        return None


def _published(name: str, seen: int, cal: Any) -> SurveyCamera:
    if not (cal.determined and cal.model is not None):
        rms = float(cal.rms_px) if math.isfinite(cal.rms_px) else math.nan
        return SurveyCamera(name, seen, rms, f"not calibrated: {cal.reason}")
    m = cal.model
    return SurveyCamera(
        camera=name,
        seen=seen,
        rms_px=float(cal.rms_px),
        P=tuple(float(x) for x in np.asarray(m.P).ravel()),
        k=(float(m.k[0]), float(m.k[1])),
        c=(float(m.c[0]), float(m.c[1])),
        scale_px=float(m.scale_px),
    )


def _tool(world: NetworkWorld) -> FloatArray:
    """(J, 2) the tool in a survey frame of every camera, px (NaN: not found)."""
    seen = world.observe(survey=True)
    return np.where(seen.tool_valid[0][:, None], seen.tool_px[0], np.nan)


class Survey:
    """The survey a servo makes on the operator's request (`OperatorChannel.wait_start`).

    Publishes "available" (or "failed": the box does not fit the workspace box from the
    start) at once, and the last `SurveyStatus` again on `republish` (a page that joins
    later learns where the survey stands).

    Args:
        world: the rig, ready (`wait_ready`), before the procedure.
        side_mm: the survey box's side, mm.
        limits: the workspace box the moves are oriented into (the procedure's).
        live: the servo's status (phase "survey" at each move), if any.

    Attributes:
        results: every survey made, in order.
    """

    def __init__(
        self,
        world: NetworkWorld,
        side_mm: float,
        limits: SafetyLimits,
        live: LiveStatus | None = None,
    ) -> None:
        self.world, self.side_mm, self.limits, self.live = world, side_mm, limits, live
        self.results: list[SurveyResult] = []
        self._seq = 0
        self._last: SurveyStatus | None = None
        start = world.position_mm()[0]
        try:
            self._steps = len(survey_steps(side_mm, start, limits)) + 1
            self._publish("available", steps=self._steps)
        except ConfigError as error:
            self._steps = 0
            self._publish("failed", reason=f"the survey box does not fit: {error}")

    @property
    def commands(self) -> int:
        """Moves every survey so far sent to the robot."""
        return sum(r.commands for r in self.results)

    def _publish(self, stage: Any, **fields: Any) -> None:
        self._seq += 1
        self._last = self.world.sign(
            SurveyStatus(
                servo=self.world.servo_id,
                seq=self._seq,
                stamp_ns=time.time_ns(),
                stage=stage,
                **fields,
            )
        )
        self.world.bus.publish("servo/survey", self._last)

    def republish(self) -> None:
        """Send the last status again (a new seq and stamp)."""
        if self._last is not None:
            self._publish(**{f: getattr(self._last, f) for f in _FIELDS})

    def __call__(self) -> SurveyResult:
        """Make the survey (`run_survey`); keep and return its result."""
        result = run_survey(self.world, self.side_mm, self.limits, self.live, self._publish)
        self.results.append(result)
        return result


_FIELDS = ("stage", "step", "steps", "cameras", "settled_ns", "reason")


def run_survey(
    world: NetworkWorld,
    side_mm: float,
    limits: SafetyLimits,
    live: LiveStatus | None,
    publish: Any,
) -> SurveyResult:
    """Make the survey on the rig, calibrate every camera, publish each stage.

    Args:
        world: the rig, ready (`wait_ready`), before the procedure.
        side_mm: the survey box's side, mm.
        limits: the workspace box the moves are oriented into (the procedure's).
        live: the servo's status (phase "survey" at each move), if any.
        publish: `publish(stage, **SurveyStatus fields)`.

    Returns:
        The result; a survey that stopped early (a move refused or the robot halted, the
        box not fitting) says why in `reason`, and its cameras are not calibrated.
    """
    from ..core.selfcal import calibrate
    from ..scene.survey import SURVEY_CALIBRATION, survey_moves

    names = world.cameras
    start = world.position_mm()[0].copy()
    robot = world.stats.robot
    commands0 = robot.commands + robot.checks

    def unmoved(reason: str) -> SurveyResult:
        """A survey that failed before its first move, and says why."""
        log.error("survey: %s", reason)
        publish("failed", reason=reason)
        issued = robot.commands + robot.checks - commands0
        return SurveyResult(np.zeros((0, 3)), np.zeros((0, len(names), 2)), (), reason, issued)

    try:
        steps = survey_steps(side_mm, start, limits)
    except ConfigError as error:
        return unmoved(f"the survey box does not fit: {error}")
    for corner in np.cumsum(survey_moves(side_mm, start, limits), axis=0)[:-1]:
        if not bool(world.can_move(corner[None], np.array([True]))[0]):
            return unmoved(
                f"the robot cannot reach the survey's corner {(start + corner).round(1).tolist()}"
                f" mm from the start: {world.cannot_reason} (a smaller survey box, or another"
                " start)"
            )
    K = len(steps) + 1
    log.info("survey: %d moves of a %g mm box from %s mm", len(steps), side_mm, start.round(1))
    positions, tool = [np.zeros(3)], [_tool(world)]
    publish("moving", step=1, steps=K)
    reason = ""
    for step in steps:
        if live is not None:
            live.publish("survey", world, step)
        world.move(step[None], np.array([True]))
        at = world.position_mm()[0]
        if not np.all(np.isfinite(at)):
            reason = f"the robot was stopped during the survey: {world.stop_reason}"
            break
        positions.append(at - start)
        tool.append(_tool(world))
        publish("moving", step=len(positions), steps=K)
    X, px = np.array(positions), np.array(tool)
    commands = robot.commands + robot.checks - commands0
    if reason:
        log.error("survey: %s", reason)
        publish("failed", step=len(positions), steps=K, reason=reason)
        return SurveyResult(X, px, (), reason, commands)
    cameras = []
    for j, name in enumerate(names):
        valid = np.all(np.isfinite(px[:, j]), axis=1)
        cal = calibrate(X, px[:, j], valid, settings=SURVEY_CALIBRATION)
        cameras.append(_published(name, int(valid.sum()), cal))
        log.info(
            "survey: camera %s: tool in %d of %d frames; %s",
            name,
            int(valid.sum()),
            K,
            cameras[-1].reason or f"calibrated, rms {cal.rms_px:.2f} px",
        )
    settled = world.settled_ns
    publish("done", step=K, steps=K, cameras=tuple(cameras), settled_ns=settled)
    return SurveyResult(X, px, tuple(cameras), "", commands)
