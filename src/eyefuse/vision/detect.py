"""Automatic initial marking: find a distinctly coloured mark in an image, no camera model.

On the real system the user clicks the tool point and the target once per image; in the
scene this detector does that job from the first image alone: threshold the mark's
colour feature, keep the largest connected blob, return the centre of its smallest
enclosing circle and its size. The enclosing circle, not the centroid: the tool mark is a
ball whose top the peg's shaft hides from cameras above; the hidden sliver pulls the
centroid down by about a pixel but leaves the silhouette's enclosing circle (and so the
ball's centre) in place. For the annulus around the hole, seen as an ellipse, the circle's
centre is the ellipse's centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from .features import MarkColour

__all__ = ["Blob", "detect_mark"]


@dataclass(frozen=True)
class Blob:
    """A detected mark.

    Attributes:
        centre_px: (2,) centre (u, v) of the blob's smallest enclosing circle, px.
        size_px: (2,) bounding-box width and height, px.
        area_px: number of pixels.
        holes: regions of other pixels the blob encloses completely (an annulus: 1).
        touches_border: the blob reaches the image border (it may be cut off).
        hole_offset: distance from the centre of the largest enclosed hole to `centre_px`,
            over the enclosing circle's radius (NaN without a hole). An annulus seen whole
            is concentric (< 0.03 measured); one partly hidden behind something is not,
            because its outline loses a piece and the hole does not.
    """

    centre_px: NDArray[np.float64]
    size_px: NDArray[np.int64]
    area_px: int
    holes: int
    touches_border: bool
    hole_offset: float


def detect_mark(image: NDArray[np.uint8], colour: MarkColour, min_area_px: int = 12) -> Blob | None:
    """Largest blob of `colour` in an RGB image, or None if there is none of `min_area_px`.

    Args:
        image: (H, W, 3) uint8 RGB.
        colour: the mark.
        min_area_px: smallest blob accepted, px.
    """
    cv2 = import_cv2()
    mask = (colour.feature(image) > colour.threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    area = int(stats[best, cv2.CC_STAT_AREA])
    if area < min_area_px:
        return None
    size = np.array([stats[best, cv2.CC_STAT_WIDTH], stats[best, cv2.CC_STAT_HEIGHT]])
    blob = (labels == best).astype(np.uint8)
    v, u = np.nonzero(blob)
    points = np.stack([u, v], axis=1).astype(np.float32)
    (cu, cv), radius = cv2.minEnclosingCircle(points)
    # RETR_CCOMP: top-level contours are outer boundaries, their children enclosed holes
    contours, hierarchy = cv2.findContours(blob, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    inner = [c for c, h in zip(contours, hierarchy[0], strict=True) if h[3] >= 0]
    hole_offset = float("nan")
    if inner:
        m = cv2.moments(max(inner, key=cv2.contourArea))
        if m["m00"] > 0:
            hu, hv = m["m10"] / m["m00"], m["m01"] / m["m00"]
            hole_offset = float(np.hypot(hu - cu, hv - cv) / max(radius, 1e-6))
    h, w = blob.shape
    border = bool(u.min() == 0 or v.min() == 0 or u.max() == w - 1 or v.max() == h - 1)
    return Blob(np.array([cu, cv], dtype=float), size, area, len(inner), border, hole_offset)
