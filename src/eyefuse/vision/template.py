"""Template tracking of one mark in one camera, with sub-pixel peaks and a quality test.

The template is cut once, around the initial marking, and never updated (no drift).
Matching runs on the mark's colour feature channel (`eyefuse.vision.features`), so the
background moving behind a mark barely changes its appearance. Each frame: normalised
cross-correlation (``cv2.TM_CCOEFF_NORMED``) in a window of
+-`search_px` around the last position; if that fails, the mark's colour blob in a window
of +-`reacquire_px` proposes a candidate that is re-checked by correlation. The peak is
refined by a parabola through its neighbours in u and in v. The match-quality test has
two parts: the correlation must reach `min_score`, and the matched patch's contrast must
be within a factor `1 / min_contrast` of the template's (correlation alone is blind to
amplitude: a faint smudge of the right shape would score high). A failed test means lost
or occluded: the result is invalid and the position is not updated, so a wrong match
never steers the arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from ..errors import ConfigError
from .detect import detect_mark
from .features import MarkColour

__all__ = ["TemplateTracker", "TrackResult", "TrackerConfig"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


@dataclass(frozen=True)
class TrackerConfig:
    """Tracking parameters.

    Attributes:
        margin_px: background margin around the mark's bounding box in the template, px.
        max_template_px: largest template side, px (odd).
        search_px: half-width of the search window around the last position, px.
        reacquire_px: half-width of the coarse search when the fine one fails, px.
        min_score: lowest normalised correlation accepted as the mark, in (0, 1].
        smooth_px: Gaussian pre-smoothing of template and search window, px; makes the
            correlation of a small, sharp mark insensitive to its sub-pixel phase.
        min_contrast: lowest ratio of the matched patch's standard deviation to the
            template's (and of the template's to the patch's), in (0, 1].
    """

    margin_px: int = 3
    max_template_px: int = 41
    search_px: int = 24
    reacquire_px: int = 200
    min_score: float = 0.7
    smooth_px: float = 1.0
    min_contrast: float = 0.5

    def __post_init__(self) -> None:
        for key, lowest in (("margin_px", 0), ("max_template_px", 7), ("search_px", 4)):
            if getattr(self, key) < lowest:
                raise ConfigError(f"tracking.{key}", getattr(self, key), f"an integer >= {lowest}")
        if not self.smooth_px >= 0.0:
            raise ConfigError("tracking.smooth_px", self.smooth_px, "a number >= 0")
        if not 0.0 < self.min_score <= 1.0:
            raise ConfigError("tracking.min_score", self.min_score, "a number in (0, 1]")
        if not 0.0 < self.min_contrast <= 1.0:
            raise ConfigError("tracking.min_contrast", self.min_contrast, "a number in (0, 1]")
        if self.reacquire_px < self.search_px:
            raise ConfigError("tracking.reacquire_px", self.reacquire_px, ">= search_px")


@dataclass(frozen=True)
class TrackResult:
    """One tracking step.

    Attributes:
        position_px: (2,) tracked (u, v), px; the last good position if not valid.
        score: best normalised correlation found.
        valid: the mark was found (score >= min_score).
    """

    position_px: FloatArray
    score: float
    valid: bool


def subpixel_peak(scores: NDArray[np.float32], iy: int, ix: int) -> tuple[float, float]:
    """Parabolic refinement of an integer peak (ix, iy) of a score map, in map pixels."""

    def vertex(a: float, b: float, c: float) -> float:
        den = a - 2.0 * b + c
        return 0.0 if den >= 0.0 else float(np.clip(0.5 * (a - c) / den, -0.5, 0.5))

    h, w = scores.shape
    dx = vertex(scores[iy, ix - 1], scores[iy, ix], scores[iy, ix + 1]) if 0 < ix < w - 1 else 0.0
    dy = vertex(scores[iy - 1, ix], scores[iy, ix], scores[iy + 1, ix]) if 0 < iy < h - 1 else 0.0
    return ix + dx, iy + dy


class TemplateTracker:
    """Tracks one mark in the images of one camera.

    Args:
        image: (H, W, 3) uint8 first image.
        centre_px: (2,) initial marking (u, v), px.
        size_px: (2,) size of the mark (width, height), px; sets the template size.
        config: tracking parameters.
        colour: the mark's colour feature.
        search_px: overrides `config.search_px` (e.g. small for a mark that does not move).
    """

    def __init__(
        self,
        image: Image,
        centre_px: FloatArray,
        size_px: NDArray[np.int64] | tuple[int, int],
        colour: MarkColour,
        config: TrackerConfig | None = None,
        search_px: int | None = None,
    ) -> None:
        self._cv2 = import_cv2()
        self.config = cfg = config or TrackerConfig()
        self.search_px = cfg.search_px if search_px is None else search_px
        side = int(max(size_px)) + 2 * cfg.margin_px
        half = min(side, cfg.max_template_px) // 2
        h, w = image.shape[:2]
        cu, cv = np.clip(np.rint(centre_px).astype(int), half, [w - 1 - half, h - 1 - half])
        self._half = half
        rows, cols = slice(cv - half, cv + half + 1), slice(cu - half, cu + half + 1)
        self.colour = colour
        self.template = self._prepare(image[rows, cols])
        # the tracked point keeps its sub-pixel offset from the template centre
        self._offset = np.asarray(centre_px, dtype=float) - [cu, cv]
        self._template_std = max(float(np.std(self.template)), 1e-6)
        self.position_px = np.asarray(centre_px, dtype=float).copy()

    def _prepare(self, patch: Image) -> Image:
        """Colour feature of an RGB patch, smoothed."""
        feature = self.colour.feature(np.ascontiguousarray(patch))
        sigma = self.config.smooth_px
        if sigma <= 0:
            return feature
        out: Image = self._cv2.GaussianBlur(feature, (0, 0), sigma)
        return out

    def _match(
        self, image: Image, centre: FloatArray, radius: int, recentre: bool = True
    ) -> tuple[FloatArray, float]:
        """Best match of the template centre within +-radius of `centre`.

        Returns:
            (u, v) of the template centre, px, and the match score: the correlation, or
            -1 where the matched patch's contrast fails the test.
        """
        cv2, half = self._cv2, self._half
        h, w = image.shape[:2]
        c = np.rint(centre).astype(int)
        u0, v0 = max(c[0] - radius - half, 0), max(c[1] - radius - half, 0)
        u1, v1 = min(c[0] + radius + half + 1, w), min(c[1] + radius + half + 1, h)
        if u1 - u0 <= 2 * half + 2 or v1 - v0 <= 2 * half + 2:
            return centre, -1.0
        window = self._prepare(image[v0:v1, u0:u1])
        scores = cv2.matchTemplate(window, self.template, cv2.TM_CCOEFF_NORMED)
        np.nan_to_num(scores, copy=False, nan=-1.0, posinf=-1.0, neginf=-1.0)
        _, best, _, (ix, iy) = cv2.minMaxLoc(scores)
        ratio = float(np.std(window[iy : iy + 2 * half + 1, ix : ix + 2 * half + 1]))
        ratio /= self._template_std
        if not self.config.min_contrast <= ratio <= 1.0 / self.config.min_contrast:
            best = -1.0
        found = np.array([u0 + ix + half, v0 + iy + half], dtype=float)
        rows, cols = scores.shape
        on_border = ix in (0, cols - 1) or iy in (0, rows - 1)
        if on_border and best > -1.0 and recentre:
            # the peak may lie beyond the window: look again around it (and refine there)
            return self._match(image, found, 3, recentre=False)
        fx, fy = subpixel_peak(scores, iy, ix)
        return np.array([u0 + fx + half, v0 + fy + half]), float(best)

    def _reacquire(self, image: Image, centre: FloatArray, radius: int) -> FloatArray | None:
        """Centre of the mark's largest colour blob within +-radius of `centre`, if any."""
        h, w = image.shape[:2]
        c = np.rint(centre).astype(int)
        u0, v0 = max(c[0] - radius, 0), max(c[1] - radius, 0)
        u1, v1 = min(c[0] + radius, w), min(c[1] + radius, h)
        blob = detect_mark(np.ascontiguousarray(image[v0:v1, u0:u1]), self.colour)
        if blob is None:
            return None
        found: FloatArray = blob.centre_px + np.array([u0, v0]) - self._offset
        return found

    def track(self, image: Image) -> TrackResult:
        """Find the mark in a new image of the same camera.

        Args:
            image: (H, W, 3) uint8.
        """
        cfg = self.config
        centre = self.position_px - self._offset
        found, score = self._match(image, centre, self.search_px)
        if score < cfg.min_score:
            candidate = self._reacquire(image, centre, cfg.reacquire_px)
            if candidate is not None:
                found2, score2 = self._match(image, candidate, 6)
                if score2 > score:
                    found, score = found2, score2
        if score < cfg.min_score:
            return TrackResult(self.position_px.copy(), score, False)
        self.position_px = found + self._offset
        return TrackResult(self.position_px.copy(), score, True)
