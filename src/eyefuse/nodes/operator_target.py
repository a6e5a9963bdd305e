"""The camera node's side of the operator's page: the target where the operator clicked.

The servo sends every camera a `TargetMark` with the operator's START
(`nodes.operator.OperatorChannel.wait_start`): the pixel the operator clicked in its
image, or NaN (no click here: mark automatically). A camera node started with
`--operator-marks` keeps it in an `OperatorTarget` (on Zenoh's thread) and, before its
first marking, swaps its `MarkTracker` for one that marks the tool as before and cuts the
target's template at the click. A free-running camera waits for the mark before it marks
(`nodes.camera`); a camera that has marked already ignores it. Until it marks, its frames
of the survey (`nodes.survey`) carry the tool found by its colour alone (`survey_marks`).
"""

from __future__ import annotations

import logging
import math
import threading
from typing import Any

import numpy as np

from ..vision.detect import detect_mark
from ..vision.features import GREEN_MARK, ORANGE_MARK
from ..vision.marks import ManualMarks, Marks, MarkTracker
from ..vision.template import TrackerConfig
from .schema import Message, TargetMark, verify
from .sources import Capture

__all__ = ["OperatorTarget", "survey_marks"]

log = logging.getLogger(__name__)


class OperatorTarget:
    """A camera node's copy of where the operator clicked the target (its `TargetMark`),
    taken on Zenoh's thread; `tracker` makes the marking use it (before the first frame).

    Args:
        camera: the camera's name (marks for another are ignored).
        key: the rig key (a mark that does not verify under it is refused).
    """

    def __init__(self, camera: str, key: bytes) -> None:
        self.camera, self._key = camera, key
        self._lock = threading.Lock()
        self.target_px: tuple[float, float] | None = None
        self._decided = threading.Event()  # a `TargetMark` arrived: clicked, or NaN

    @property
    def decided(self) -> bool:
        """Whether the operator's start has said where the target is (or: automatic)."""
        return self._decided.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` for the mark; whether it came. (The servo sends it before
        its first trigger, but Zenoh may hand the two to the node on different threads.)"""
        return self._decided.wait(timeout_s)

    def on_message(self, key: str, message: Message) -> None:
        if not isinstance(message, TargetMark) or message.camera != self.camera:
            return
        if not verify(message, self._key):
            log.warning("camera %s: refused a target mark not signed with the rig key", self.camera)
            return
        u, v = float(message.px[0]), float(message.px[1])
        if math.isfinite(u) and math.isfinite(v) and min(u, v) >= 0:
            with self._lock:
                self.target_px = (u, v)
            self._decided.set()
        elif math.isnan(u) and math.isnan(v):
            self._decided.set()  # no click here: automatic marking
        else:
            log.warning("camera %s: refused the target mark (%s, %s) px", self.camera, u, v)

    def tracker(self, current: MarkTracker) -> MarkTracker:
        """`current` if no click arrived or it has marked already; else a tracker that
        marks the tool as `current` would and cuts the target at the click."""
        with self._lock:
            target = self.target_px
        if target is None or current.frames:
            return current
        log.info("camera %s: the operator's target at (%.1f, %.1f) px", self.camera, *target)
        return _ClickedTarget(current.tracking, current.manual, target)


class _ClickedTarget(MarkTracker):
    """`MarkTracker` whose target is the operator's click: the tool is marked as usual
    (given with --mark-tool, or detected in full view), the target's template is cut at
    the click, of the size of the target mark detected in the image (else `ManualMarks`'
    default size)."""

    def __init__(
        self, tracking: TrackerConfig, manual: ManualMarks | None, target_px: tuple[float, float]
    ) -> None:
        super().__init__(tracking)  # automatic marking: `_detect`, overridden here
        self.given, self.clicked_px = manual, target_px

    def _detect(self, image: Any) -> Any:
        default = ManualMarks((0.0, 0.0), (0.0, 0.0)).size_px
        tool_found: tuple[Any, Any]
        if self.given is not None:
            side = self.given.size_px
            tool_found = (np.array(self.given.tool_px, dtype=float), np.array([side, side]))
        else:
            tool = detect_mark(image, ORANGE_MARK)
            if tool is None or tool.touches_border:
                return "the tool mark is not (fully) in view"
            tool_found = (tool.centre_px, tool.size_px)
        h, w = image.shape[:2]
        u, v = self.clicked_px
        if not (u <= w - 1 and v <= h - 1):
            return f"the operator's target ({u:g}, {v:g}) lies outside the {w}x{h} image"
        target = detect_mark(image, GREEN_MARK)
        size = target.size_px if target is not None else np.array([default, default])
        return tool_found, (np.array([u, v], dtype=float), size)


def survey_marks(capture: Capture) -> Marks:
    """The tool in a frame of the survey, before the camera has marked: found by its colour
    in this image alone (as `scene.survey` finds it), or the source's own points; no
    target (the operator has not marked it yet)."""
    if capture.marks is not None:
        m = capture.marks
        return Marks(m.tool_px, np.full(2, np.nan), m.tool_valid, False, m.tool_score)
    if capture.image is None:
        return Marks.invalid()
    found = MarkTracker._tool(capture.image)
    if isinstance(found, str):
        return Marks.invalid()
    return Marks(np.asarray(found[0], dtype=float), np.full(2, np.nan), True, False)
