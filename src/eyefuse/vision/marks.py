"""One camera's two marks: mark the tool point and the target once, then track them.

The one home of "mark each point when it is fully seen, then track it", used by the
scene's `SceneWorld` (one `MarkTracker` per rendered camera) and by the camera node.
Marking is automatic (`detect_mark` on the marks' colours, refused while a mark is cut
off or half hidden) or from pixel coordinates a user gave (`ManualMarks`); tracking is
two `TemplateTracker`s. Nothing an image holds (black, noise, the wrong size, the wrong
type) makes `track` raise: the points are then invalid, and `problem` says why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from .centres import ball_centre, hole_centre
from .detect import detect_mark
from .features import GREEN_MARK, ORANGE_MARK, MarkColour
from .template import TemplateTracker, TrackerConfig

__all__ = ["GivenMark", "ManualMarks", "MarkTracker", "Marks"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]
_Found = tuple[tuple[FloatArray, NDArray[np.int64]], tuple[FloatArray, NDArray[np.int64]]]

TARGET_SEARCH_PX = 6
"""Half-width of the target's search window, px: the target does not move."""
MAX_TARGET_HOLE_OFFSET = 0.08
"""Largest `Blob.hole_offset` of a target annulus seen whole (whole ones measure < 0.03;
one with the tool's cube in front of a quarter of it, 0.13)."""
MIN_SIDE_PX = 64
"""Smallest image side a camera may have, px (the largest template is 41 px)."""


@dataclass(frozen=True)
class ManualMarks:
    """Marks a user gave by pixel coordinates (clicked in the first image).

    Attributes:
        tool_px: (u, v) of the tool point, px.
        target_px: (u, v) of the target point, px.
        size_px: the marks' size (their template's side less the margins), px.
    """

    tool_px: tuple[float, float]
    target_px: tuple[float, float]
    size_px: int = 15

    def __post_init__(self) -> None:
        for key in ("tool_px", "target_px"):
            value = getattr(self, key)
            if len(value) != 2 or not all(np.isfinite(value)) or min(value) < 0:
                raise ConfigError(f"marks.{key}", value, "(u, v): two finite pixels >= 0")
        if isinstance(self.size_px, bool) or not 3 <= self.size_px <= 200:
            raise ConfigError("marks.size_px", self.size_px, "an integer in [3, 200] px")


@dataclass(frozen=True)
class GivenMark:
    """A mark found by other means than its colour in this image (a point transferred
    from another view, a tool found by its motion).

    Attributes:
        centre_px: (2,) the point (u, v), px.
        size_px: (2,) the mark's size (width, height), px; sets the template's size.
        colour: the feature channel it is tracked in.
    """

    centre_px: FloatArray
    size_px: NDArray[np.int64]
    colour: MarkColour


@dataclass(frozen=True)
class Marks:
    """Both marks in one image.

    Attributes:
        tool_px: (2,) tool point (u, v), px; NaN where not valid.
        target_px: (2,) target point, px; NaN where not valid.
        tool_valid: the tool mark was found in this image.
        target_valid: the target mark was found in this image.
        tool_score: the tool match's normalised correlation (NaN: not tracked).
        target_score: the target match's.
    """

    tool_px: FloatArray
    target_px: FloatArray
    tool_valid: bool
    target_valid: bool
    tool_score: float = float("nan")
    target_score: float = float("nan")

    @classmethod
    def invalid(cls) -> Marks:
        """Neither mark seen."""
        return cls(np.full(2, np.nan), np.full(2, np.nan), False, False)


class MarkTracker:
    """Marks one camera's tool and target in the first image that shows both, then tracks.

    Like a user who would not click on a half-hidden mark, automatic marking waits for an
    image in which neither mark touches the border and the target annulus is closed
    around the hole and concentric with it (`Blob.hole_offset` below
    `MAX_TARGET_HOLE_OFFSET`): a half-hidden target would give a template with the
    occluder in it and a marked point off the hole's centre. Manual marks are taken from
    the first image of a usable size.

    Args:
        tracking: the template trackers' parameters.
        manual: marks given by pixel coordinates (None: find them automatically).
        outline: sub-pixel centre models of the marks (`vision.centres`) instead of their
            blobs' enclosing circles: an automatically found target is centred on the
            ellipse of its hole's outline (`hole_centre`); the tool on its ball's outline
            (`ball_centre`) at the marking and in every frame, seeded by the template
            tracker; the coverage model once the ball is clear of where it was in the
            marking image (the background picture), the template's point in a frame
            where the outline cannot be fitted.

    Attributes:
        tool: the tool's tracker (None until marked).
        target: the target's tracker (None until marked).
        frames: images handed to `mark` or `track` so far.
        marked_at: index (from 0) of the image the marks were made in (None: not yet).
        problem: why the last image gave no marks or no points (None: it did).
    """

    def __init__(
        self,
        tracking: TrackerConfig | None = None,
        manual: ManualMarks | None = None,
        outline: bool = False,
    ) -> None:
        self.tracking = tracking or TrackerConfig()
        self.manual = manual
        self.outline = outline
        self._background: Image | None = None  # the marking image (outline)
        self._background_px = np.full(2, np.nan)  # the tool in it
        self._ball_px = 0.0  # the ball's radius (outline)
        self.outline_frames = [0, 0, 0]
        """Frames whose tool point came from the coverage model, the threshold model, the
        template (outline only)."""
        self.tool: TemplateTracker | None = None
        self.target: TemplateTracker | None = None
        self.frames = 0
        self.marked_at: int | None = None
        self.problem: str | None = None
        self.refused: str | None = None
        """Why this camera is never to be marked (None: it may be)."""
        self._shape: tuple[int, ...] | None = None

    @property
    def marked(self) -> bool:
        return self.tool is not None and self.target is not None

    def mark(self, image: Image) -> str | None:
        """Mark both points in `image` if it shows them in full.

        Returns:
            None on success (or if already marked), else why not (still unmarked).
        """
        self.frames += 1
        if self.refused is not None and not self.marked:
            self.problem = self.refused
            return self.problem
        self.problem = self._check(image) or (None if self.marked else self._mark(image))
        return self.problem

    def adopt(
        self, image: Image, tool: GivenMark | None = None, target: GivenMark | None = None
    ) -> str | None:
        """Mark from points found by other means; a mark not given is found by its colour.

        Returns:
            None on success, else why not (still unmarked).
        """
        self.frames += 1
        self.problem = self._check(image)
        if self.problem is not None:
            return self.problem
        image = np.ascontiguousarray(image)
        found_tool = (
            (tool.centre_px, tool.size_px, tool.colour)
            if tool is not None
            else self._tool(image, self.outline)
        )
        found_target = (
            (target.centre_px, target.size_px, target.colour)
            if target is not None
            else self._target(image, self.outline)
        )
        if isinstance(found_tool, str) or isinstance(found_target, str):
            self.problem = found_tool if isinstance(found_tool, str) else str(found_target)
            return self.problem
        (tool_px, tool_size, tool_colour), (target_px, target_size, target_colour) = (
            found_tool,
            found_target,
        )
        self.tool = TemplateTracker(image, tool_px, tool_size, tool_colour, self.tracking)
        self._keep_background(image, tool_px, tool_size)
        self.target = TemplateTracker(
            image,
            target_px,
            target_size,
            target_colour,
            self.tracking,
            search_px=TARGET_SEARCH_PX,
        )
        self.marked_at = self.frames - 1
        self._shape = image.shape
        return None

    def refuse(self, reason: str) -> None:
        """Never mark this camera (e.g. its target could not be transferred): every image
        gives invalid points, and `problem` says `reason`."""
        self.refused = reason

    def track(self, image: Image) -> Marks:
        """Both points in a new image; marks them instead while not marked (then invalid).

        Args:
            image: (H, W, 3) uint8 RGB, the size of the image the marks were made in.
        """
        if not self.marked:
            self.mark(image)
            return Marks.invalid()
        self.frames += 1
        self.problem = self._check(image)
        if self.problem is not None:
            return Marks.invalid()
        assert self.tool is not None and self.target is not None
        rt, rg = self.tool.track(image), self.target.track(image)
        tool_px = self._ball(image, rt.position_px) if rt.valid and self.outline else rt.position_px
        return Marks(
            tool_px if rt.valid else np.full(2, np.nan),
            rg.position_px if rg.valid else np.full(2, np.nan),
            rt.valid,
            rg.valid,
            rt.score,
            rg.score,
        )

    def _keep_background(self, image: Image, tool_px: FloatArray, size: NDArray[np.int64]) -> None:
        if self.outline:
            self._background = image.copy()
            self._background_px = np.asarray(tool_px, dtype=float).copy()
            self._ball_px = float(max(size)) / 2

    def _ball(self, image: Image, tracked_px: FloatArray) -> FloatArray:
        """The tool point from its ball's outline, seeded by the template's `tracked_px`."""
        assert self.tool is not None
        clear = np.linalg.norm(tracked_px - self._background_px) > 2 * self._ball_px + 8
        fit = ball_centre(
            image,
            self.tool.colour,
            tracked_px,
            self._ball_px,
            self._background if clear else None,
        )
        if isinstance(fit, str):
            self.outline_frames[2] += 1
            return tracked_px
        self.outline_frames[0 if fit.coverage else 1] += 1
        self._ball_px = fit.radius_px
        return fit.centre_px

    def _check(self, image: Image) -> str | None:
        """Why `image` cannot be used (None: it can)."""
        if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
            return f"not a uint8 image ({type(image).__name__})"
        if image.ndim != 3 or image.shape[2] != 3:
            return f"an image of shape {image.shape}, not (H, W, 3) RGB"
        if min(image.shape[:2]) < MIN_SIDE_PX:
            return f"a {image.shape[1]}x{image.shape[0]} image: both sides must be >= {MIN_SIDE_PX}"
        if self._shape is not None and image.shape != self._shape:
            h, w = self._shape[:2]
            return f"a {image.shape[1]}x{image.shape[0]} image from a camera marked at {w}x{h}"
        return None

    def _mark(self, image: Image) -> str | None:
        image = np.ascontiguousarray(image)
        found = self._given(image) if self.manual is not None else self._detect(image)
        if isinstance(found, str):
            return found
        (tool_px, tool_size), (target_px, target_size) = found
        self.tool = TemplateTracker(image, tool_px, tool_size, ORANGE_MARK, self.tracking)
        self._keep_background(image, tool_px, tool_size)
        self.target = TemplateTracker(
            image, target_px, target_size, GREEN_MARK, self.tracking, search_px=TARGET_SEARCH_PX
        )
        self.marked_at = self.frames - 1
        self._shape = image.shape
        return None

    def _detect(self, image: Image) -> _Found | str:
        """(centre, size) of the tool and of the target mark, or why they are not usable."""
        tool = self._tool(image, self.outline)
        if isinstance(tool, str):
            return tool
        target = self._target(image, self.outline)
        if isinstance(target, str):
            return target
        return (tool[0], tool[1]), (target[0], target[1])

    @staticmethod
    def _tool(
        image: Image, outline: bool = False
    ) -> tuple[FloatArray, NDArray[np.int64], MarkColour] | str:
        """The tool mark found by its colour, or why it is not usable; with `outline`,
        centred on its ball's outline (`vision.centres.ball_centre`, threshold model)."""
        tool = detect_mark(image, ORANGE_MARK)
        if tool is None or tool.touches_border:
            return "the tool mark is not (fully) in view"
        if not outline:
            return tool.centre_px, tool.size_px, ORANGE_MARK
        fit = ball_centre(image, ORANGE_MARK, tool.centre_px, float(max(tool.size_px)) / 2)
        if isinstance(fit, str):
            return f"the tool mark's centre: {fit}"
        return fit.centre_px, tool.size_px, ORANGE_MARK

    @staticmethod
    def _target(
        image: Image, outline: bool = False
    ) -> tuple[FloatArray, NDArray[np.int64], MarkColour] | str:
        """The target mark found by its colour (whole, concentric), or why not usable;
        with `outline`, centred on its hole's outline (`vision.centres.hole_centre`)."""
        target = detect_mark(image, GREEN_MARK)
        whole = target is not None and target.hole_offset < MAX_TARGET_HOLE_OFFSET
        if target is None or target.touches_border or not whole:
            return "the target mark is not (fully) in view"
        if not outline:
            return target.centre_px, target.size_px, GREEN_MARK
        fit = hole_centre(GREEN_MARK.feature(image), target.centre_px, max(target.size_px) / 2)
        if isinstance(fit, str):
            return f"the target mark's centre: {fit}"
        return fit.centre_px, target.size_px, GREEN_MARK

    def _given(self, image: Image) -> _Found | str:
        """The manual marks as (centre, size), or why they do not fit `image`."""
        assert self.manual is not None
        h, w = image.shape[:2]
        size = np.array([self.manual.size_px, self.manual.size_px])
        found = []
        for what, (u, v) in (("tool", self.manual.tool_px), ("target", self.manual.target_px)):
            if not (u <= w - 1 and v <= h - 1):
                return f"the given {what} mark ({u:g}, {v:g}) lies outside the {w}x{h} image"
            found.append((np.array([u, v], dtype=float), size))
        return found[0], found[1]
