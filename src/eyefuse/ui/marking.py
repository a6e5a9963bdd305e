"""Where a click in one view suggests the target in the others: one-view marking.

The page asks `/api/suggest` after the operator's first click and draws what comes back
in the other tiles: the epipolar line of the click and, where the target was found on it,
the transferred point, for the operator to confirm (or to click that camera instead); a
camera where it was not found says why ("refused: ..."), never a guess.

`EpipolarSuggester` makes them from the servo's survey (`nodes.survey`: every camera
self-calibrated from the tool's images at the robot's known positions, published as
`SurveyStatus`) and the cameras' latest images as the page has them (JPEG), all captured
after the arm settled back at the survey's start: `vision.epipolar.transfer` (the patch
around the click matched along each other view's epipolar line, a third view
confirming). Without a survey, or for a camera that was not calibrated, each suggestion is
only its reason, and that camera is clicked. `NoSuggestions` suggests nothing.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import ConfigError

if TYPE_CHECKING:
    from .view import RigView

__all__ = ["EpipolarSuggester", "NoSuggestions", "Suggester", "Suggestion"]

log = logging.getLogger(__name__)

CURVE_POINTS = 64
"""Points of the epipolar curve sent per view (the line through the lens' distortion)."""


@dataclass(frozen=True)
class Suggestion:
    """Where the target may lie in one other view.

    Attributes:
        line: (a, b, c) the epipolar line a·u + b·v + c = 0 in the view's undistorted px
            (None: none).
        point_px: (u, v) the suggested point, observed px (None: none).
        curve_px: the epipolar line through the view's lens distortion, observed px, a
            polyline across the image (empty: none).
        reason: why no point is suggested ("" one is, or nothing was asked).
    """

    line: tuple[float, float, float] | None = None
    point_px: tuple[float, float] | None = None
    curve_px: tuple[tuple[float, float], ...] = ()
    reason: str = ""


class Suggester(Protocol):
    def suggest(self, camera: str, px: tuple[float, float]) -> dict[str, Suggestion]:
        """For a click at `px` in `camera`: the suggestion per other camera (by name)."""
        ...


class NoSuggestions:
    """Suggests nothing: each camera is clicked on its own."""

    def suggest(self, camera: str, px: tuple[float, float]) -> dict[str, Suggestion]:
        return {}


def _decode(jpeg: bytes) -> Any:
    from .._optional import import_cv2

    cv2 = import_cv2()
    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    return None if bgr is None else np.ascontiguousarray(bgr[..., ::-1])


def _curve(camera: Any, line: Any, shape: tuple[int, int]) -> tuple[tuple[float, float], ...]:
    """The undistorted line across the image, distorted into observed px (in the image)."""
    from ..vision.epipolar import distort

    h, w = shape
    a, b, c = line
    normal, direction = np.array([a, b]), np.array([-b, a])
    foot = -c * normal
    corners = camera.undistort(np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float))
    along = (corners - foot) @ direction
    t = np.linspace(along.min(), along.max(), CURVE_POINTS)
    observed = distort(camera, foot + t[:, None] * direction)
    inside = np.all(np.isfinite(observed), axis=1)
    inside &= (observed[:, 0] >= -0.5 * w) & (observed[:, 0] <= 1.5 * w)
    inside &= (observed[:, 1] >= -0.5 * h) & (observed[:, 1] <= 1.5 * h)
    return tuple((float(u), float(v)) for u, v in observed[inside])


class EpipolarSuggester:
    """Suggestions from the servo's survey and the cameras' latest images (`RigView`).

    Args:
        view: what the page has of the rig (the survey's status, the images).
        default_size_px: the mark's size where no target mark (green) is detected around
            the click, px (the transfer then matches grey levels).
    """

    def __init__(self, view: RigView, default_size_px: float = 15.0) -> None:
        self.view, self.default_size_px = view, float(default_size_px)
        self._lock = threading.Lock()  # one transfer at a time (it uses both cores)

    def suggest(self, camera: str, px: tuple[float, float]) -> dict[str, Suggestion]:
        with self._lock:
            return self._suggest(camera, px)

    def _suggest(self, camera: str, px: tuple[float, float]) -> dict[str, Suggestion]:
        from ..nodes.survey import model_of

        survey = self.view.survey
        others = [c for c in self.view.camera_names() if c != camera]
        if survey is None or survey.stage != "done":
            why = {
                None: "no survey: this servo makes none (started without --survey-mm)",
                "available": "no survey yet (SURVEY makes one)",
                "moving": "the survey is still moving",
                "failed": f"the survey failed: {survey.reason if survey else ''}",
            }[survey.stage if survey else None]
            return {c: Suggestion(reason=why) for c in others}
        cams = {c.camera: c for c in survey.cameras}
        models = {n: model_of(c) for n, c in cams.items()}
        mine = cams.get(camera)
        if mine is None or models.get(camera) is None:
            why = f"the clicked camera {camera} is not calibrated"
            why += f" ({mine.reason})" if mine is not None and mine.reason else ""
            return {c: Suggestion(reason=why) for c in others}
        images = self.view.images()
        use: list[str] = [camera]
        out: dict[str, Suggestion] = {}
        for name in others:
            if models.get(name) is None:
                cal = cams.get(name)
                out[name] = Suggestion(reason=cal.reason if cal else "not in the survey")
            elif name not in images or images[name][0] < survey.settled_ns:
                out[name] = Suggestion(reason="no image of it since the survey ended")
            else:
                use.append(name)
        if images.get(camera, (0, b""))[0] < survey.settled_ns:
            why = f"no image of {camera} since the survey ended"
            return {c: Suggestion(reason=why) for c in others}
        decoded = [_decode(images[n][1]) for n in use]
        if any(d is None for d in decoded):
            bad = [n for n, d in zip(use, decoded, strict=True) if d is None]
            return {c: Suggestion(reason=f"an image that does not decode: {bad}") for c in others}
        return out | self._transfer(use, decoded, [models[n] for n in use], px)

    def _transfer(
        self, names: list[str], images: list[Any], models: list[Any], px: tuple[float, float]
    ) -> dict[str, Suggestion]:
        from ..vision.detect import detect_mark
        from ..vision.epipolar import epipolar_line, transfer
        from ..vision.features import GREEN_MARK

        click = np.asarray(px, dtype=float)
        size, colour = self.default_size_px, None
        blob = detect_mark(images[0], GREEN_MARK)  # the target mark the click is on, if any
        if blob is not None and np.all(np.abs(click - blob.centre_px) <= blob.size_px / 2):
            size, colour = float(max(blob.size_px)), GREEN_MARK
        ideal = models[0].undistort(click)
        lines: dict[str, tuple[Any, tuple[tuple[float, float], ...], str]] = {}
        for name, model, image in zip(names[1:], models[1:], images[1:], strict=True):
            try:
                line = epipolar_line(models[0], model, ideal)
            except ValueError as error:
                lines[name] = (None, (), str(error))
                continue
            lines[name] = (line, _curve(model, line, image.shape[:2]), "")
        if len(names) < 2:
            return {}
        try:
            found = transfer(images, models, 0, click, size, colour)
        except ConfigError as error:
            return {n: Suggestion(reason=str(error)) for n in names[1:]}
        out: dict[str, Suggestion] = {}
        for name, r in zip(names[1:], found[1:], strict=True):
            line, curve, why = lines[name]
            point = (float(r.px[0]), float(r.px[1])) if r.found else None
            out[name] = Suggestion(
                line=None if line is None else (float(line[0]), float(line[1]), float(line[2])),
                point_px=point,
                curve_px=curve,
                reason="" if r.found else (r.reason or why or "not found"),
            )
            log.info("suggested in %s: %s", name, point or f"refused: {out[name].reason}")
        return out
