"""The survey: known moves before the procedure, to find the tool by its motion, calibrate
the cameras and carry a target marked in one view into the others.

`MarkingConfig` other than the default (`target = "every-view"`, `tool = "mark"`) makes
the scene's cameras watch a short tour before the procedure starts: the three test-move
directions of the procedure (+z, +x, +y, each flipped where the workspace box needs it),
then the corners they leave out (`core.selfcal.spread_moves`), then back to the start:
the tool at the eight corners of a box of side `survey_mm`. From those frames and the
robot's own positions (relative to the start, from its encoders):

* **tool = "motion"**: `vision.motion.find_tool` per camera (no colour);
  **tool = "mark"**: the orange ball detected by its colour in every frame;
* **target = "one-view"**: every camera is calibrated from the tool's images at the
  known corners (`core.selfcal.calibrate`; or, `cameras = "true"`, the scene's exact
  cameras, for evaluation), the target is detected in one camera and transferred to
  the others (`vision.epipolar.transfer`); a refused camera stays out of the servo;
* the trackers (`vision.marks.MarkTracker.adopt`) are made from the last frame, taken
  back at the start: the servo then begins exactly as without the survey.

Ground truth (the true projections) is recorded in the `MarkingReport` for evaluation
only; nothing in the marking uses it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..core.safety import SafetyLimits, orient_test_move
from ..core.selfcal import CalibrationSettings, calibrate, spread_moves
from ..errors import ConfigError
from ..vision.centres import hole_centre
from ..vision.epipolar import Camera, Transfer, transfer
from ..vision.features import GREEN_MARK
from ..vision.marks import GivenMark, MarkTracker
from ..vision.motion import find_tool
from .mjcf import TARGET_MARK_CENTRE_MM

if TYPE_CHECKING:
    from .config import MarkingConfig
    from .world import SceneWorld

__all__ = ["SURVEY_CALIBRATION", "MarkingReport", "mark_by_survey", "survey_moves"]

SURVEY_STEP_MM = 35.0
"""Longest survey move between two frames, mm: the tool's image moves by a few of its own
sizes (what `vision.motion` follows from frame to frame), the procedure's test-move
length."""

SURVEY_CALIBRATION = CalibrationSettings(k_prior=0.02)
"""The survey's calibration: the tool's images span a small part of each image, where
radial distortion is nearly a projective warp that P absorbs; left free (prior sd 1),
k wandered to |k2| up to 0.56 and the models erred by 3-16 px at the target (35 mm box,
2 seeds); held near 0 (sd 0.02) with the 70 mm box, 0.2-1.5 px in the undistorted
cameras and 1.9-4.6 px in the distorted one (4 seeds)."""

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


def survey_moves(side_mm: float, start_mm: FloatArray, limits: SafetyLimits) -> FloatArray:
    """(10, 3) moves, mm (made in pieces of at most `SURVEY_STEP_MM`): +z, +x, +y (each
    flipped where only that fits the box), the six `spread_moves` to the other corners,
    and back to the start.

    Raises:
        ConfigError: a direction fits the box neither way from the start.
    """
    start = np.asarray(start_mm, dtype=float).reshape(1, 3)
    D = np.array([[0.0, 0.0, side_mm], [side_mm, 0.0, 0.0], [0.0, side_mm, 0.0]]).T
    signs = np.array([float(orient_test_move(d, start, limits)[0]) for d in D.T])
    if np.any(signs == 0):
        raise ConfigError(
            "marking.survey_mm",
            side_mm,
            f"a side whose moves fit the workspace box from the start {start.ravel().tolist()}"
            " along each axis, one way or the other",
        )
    tests = (D * signs).T
    return np.vstack([tests, spread_moves(D, signs), -tests.sum(axis=0, keepdims=True)])


@dataclass
class MarkingReport:
    """What the survey found in every camera (the truth fields for evaluation only).

    Attributes:
        positions_mm: (K, 3) the tool's positions at the survey frames, relative to the
            start, mm (the robot's report).
        tool_px: (K, J, 2) the tool found in every frame (NaN: not found).
        tool_reason: (J,) why the tool was not found in a camera (None: found).
        calibration_rms_px: (J,) reprojection rms of each camera's calibration (NaN: none).
        calibration_reason: (J,) why a camera was not calibrated (None: it was, or not needed).
        target_view: the camera the target was marked in (one-view; None otherwise).
        transfers: (J,) the epipolar transfers (one-view; empty otherwise).
        target_full_px: (J, 2) where the full marking (the colour detector in every view)
            puts the target (evaluation, `_full_target`): in the last frame, or where the
            ring is not whole there, in the latest survey frame it is whole in (NaN: in
            none).
        target_true_px: (J, 2) the true image of the point the target's marking aims at
            (evaluation): the hole's centre, the ring's with `marking.centres = "outline"`.
        tool_true_px: (K, J, 2) the ball centre's true image in every frame (evaluation).
        marked: (J,) the cameras that were marked.
        problems: (J,) why a camera was not marked (None: it was).
    """

    positions_mm: FloatArray
    tool_px: FloatArray
    tool_reason: list[str | None]
    calibration_rms_px: FloatArray
    calibration_reason: list[str | None]
    target_view: int | None
    transfers: list[Transfer] = field(default_factory=list)
    target_full_px: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    target_true_px: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))
    tool_true_px: FloatArray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    marked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))
    problems: list[str | None] = field(default_factory=list)


def _models(
    world: SceneWorld, marking: MarkingConfig, X: FloatArray, tool_px: FloatArray
) -> tuple[list[Camera | None], FloatArray, list[str | None]]:
    """Each camera's model for the transfer (None: not determined, with the reason)."""
    J = world.n_cameras
    rms: FloatArray = np.full(J, np.nan)
    out_reasons: list[str | None] = [None] * J
    models: list[Camera | None] = [None] * J
    if marking.cameras == "true":
        world._mj.mj_forward(world.model, world.data)
        start = world.position_mm()[0] - X[-1]
        origin = np.asarray(world.config.task_origin_mm)
        for j in range(J):
            models[j] = world.rig.true_camera(world.data, j, origin, start)
        return models, rms, out_reasons
    for j in range(J):
        valid = np.all(np.isfinite(tool_px[:, j]), axis=1)
        cal = calibrate(X, tool_px[:, j], valid, settings=SURVEY_CALIBRATION)
        rms[j] = cal.rms_px
        if cal.determined and cal.model is not None:
            models[j] = cal.model
        else:
            out_reasons[j] = f"not calibrated: {cal.reason}"
    return models, rms, out_reasons


def mark_by_survey(
    world: SceneWorld, marking: MarkingConfig, limits: SafetyLimits
) -> MarkingReport:
    """Make the survey, find the tool and the target, and mark `world.marks` from them.

    The arm ends where it started; `world.frames.first` is the survey's last frame.
    """
    outline = marking.centres == "outline"
    start = world.position_mm()[0].copy()
    moves = survey_moves(marking.survey_mm, start, limits)
    frames = [world.render_all()]
    positions = [np.zeros(3)]
    truth = [_true_tool(world)]
    for m in moves:  # in pieces of at most SURVEY_STEP_MM, a frame after each
        pieces = int(np.ceil(np.linalg.norm(m) / SURVEY_STEP_MM - 1e-9))
        for _ in range(pieces):
            world.move(m[None] / pieces, np.array([True]))
            frames.append(world.render_all())
            positions.append(world.position_mm()[0] - start)
            truth.append(_true_tool(world))
    X = np.array(positions)
    J, K = world.n_cameras, len(frames)
    last = frames[-1]
    world.frames.first = world.frames.last = last
    tool_px = np.full((K, J, 2), np.nan)
    tool_given: list[GivenMark | None] = [None] * J
    tool_reason: list[str | None] = [None] * J
    for j in range(J):
        if marking.tool == "motion":
            found = find_tool([f[j] for f in frames], X)
            if isinstance(found, str):
                tool_reason[j] = f"tool not found by its motion: {found}"
                continue
            tool_px[:, j] = found.centre_px
            # the mark at the start: the rigid fit through every frame's centre there
            end = found.fitted_px[-1]
            tool_given[j] = GivenMark(end, found.size_px, found.colour)
        else:
            for k, f in enumerate(frames):
                det = MarkTracker._tool(f[j], outline)
                if not isinstance(det, str):
                    tool_px[k, j] = det[0]
            if not np.all(np.isfinite(tool_px[-1, j])):
                tool_reason[j] = "the tool mark is not (fully) in view"
    hole = np.asarray(world.config.hole_mm, dtype=float)
    # the point the target's marking aims at: the hole, or the ring's centre (outline)
    aim = hole - np.array([0.0, 0.0, TARGET_MARK_CENTRE_MM]) if outline else hole
    report = MarkingReport(
        positions_mm=X,
        tool_px=tool_px,
        tool_reason=tool_reason,
        calibration_rms_px=np.full(J, np.nan),
        calibration_reason=[None] * J,
        target_view=None,
        target_full_px=np.stack([_full_target([f[j] for f in frames], outline) for j in range(J)]),
        target_true_px=np.stack([world.project_true(j, aim)[0] for j in range(J)]),
        tool_true_px=np.array(truth),
    )
    targets: list[GivenMark | str | None] = [None] * J  # None: detect by colour
    if marking.target == "one-view":
        targets = _one_view(world, marking, X, tool_px, last, report)
    problems: list[str | None] = []
    for j, tracker in enumerate(world.marks):
        target = targets[j]
        why = tool_reason[j] or (target if isinstance(target, str) else None)
        if why is None:
            assert not isinstance(target, str)
            why = tracker.adopt(last[j], tool_given[j], target)
            if why is not None and marking.tool == "motion":
                why = f"{why} (a tool found by its motion is marked at the start only)"
        if why is not None:
            tracker.refuse(why)
        problems.append(why)
    report.marked = np.array([p is None for p in problems])
    report.problems = problems
    return report


def _one_view(
    world: SceneWorld,
    marking: MarkingConfig,
    X: FloatArray,
    tool_px: FloatArray,
    last: list[Image],
    report: MarkingReport,
) -> list[GivenMark | str | None]:
    """The target marked in one view and transferred: per camera a mark or why not."""
    J = world.n_cameras
    outline = marking.centres == "outline"
    models, rms, reasons = _models(world, marking, X, tool_px)
    report.calibration_rms_px, report.calibration_reason = rms, reasons
    order = [(marking.target_view + i) % J for i in range(J)]
    view = next(
        (
            j
            for j in order
            if models[j] is not None and not isinstance(MarkTracker._target(last[j], outline), str)
        ),
        None,
    )
    if view is None:
        why = "the target is seen whole by no calibrated camera: " + "; ".join(
            f"camera {j}: {reasons[j] or 'target not whole'}" for j in range(J)
        )
        return [why] * J
    report.target_view = view
    found = MarkTracker._target(last[view], outline)
    assert not isinstance(found, str)
    px, size, colour = found
    usable = [j for j in range(J) if models[j] is not None]
    results = transfer(
        [last[j] for j in usable],
        [models[j] for j in usable],  # type: ignore[misc]
        usable.index(view),
        px,
        float(max(size)),
        colour,
    )
    by_camera = {
        j: replace(r, camera=j, confirmed_by=tuple(usable[m] for m in r.confirmed_by))
        for j, r in zip(usable, results, strict=True)
    }
    report.transfers = [
        by_camera.get(j, Transfer(j, np.full(2, np.nan), False, reason=reasons[j]))
        for j in range(J)
    ]
    out: list[GivenMark | str | None] = []
    for j, r in enumerate(report.transfers):
        if j == view:
            out.append(GivenMark(px, size, colour))
        elif r.found:
            scaled = np.maximum(np.rint(np.asarray(size) * r.scale), 3).astype(np.int64)
            px_j = r.px
            if outline:  # the transferred point seeds the hole's outline there
                fit = hole_centre(GREEN_MARK.feature(last[j]), r.px, float(max(scaled)) / 2)
                if not isinstance(fit, str):
                    px_j = fit.centre_px
                    report.transfers[j] = replace(r, px=px_j)
            out.append(GivenMark(px_j, scaled, GREEN_MARK))
        else:
            out.append(f"target not transferred from camera {view}: {r.reason}")
    return out


def _full_target(images: list[Image], outline: bool) -> FloatArray:
    """Where the full marking puts the target in one camera, the reference the one-view
    transfer is measured against: the colour detector in the last frame, or, where the
    arm hides part of the ring there (`vision.marks.MAX_TARGET_HOLE_OFFSET`), in the
    latest survey frame that shows it whole. The target and the camera do not move, so
    any frame shows it at the same place (measured, series 2 of `table4` seed 1: every
    whole frame's point within 0.08 px of the last one's, 0.01-0.04 px mean, sensor
    noise); a user marking every view would mark it where it is whole. NaN where it is
    whole in none. Evaluation only: the servo's target is marked in the last frame."""
    for image in reversed(images):
        found = MarkTracker._target(image, outline)
        if not isinstance(found, str):
            return np.asarray(found[0], float)
    return np.full(2, np.nan)


def _true_tool(world: SceneWorld) -> FloatArray:
    m = world.tool_true_mm()
    return np.stack([world.project_true(j, m)[0] for j in range(world.n_cameras)])
