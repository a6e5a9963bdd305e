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

from eyefuse.vision._deps import import_cv2
from eyefuse.vision.features import MarkColour

__all__ = ["Blob", "detect_mark"]


@dataclass(frozen=True)
class Blob:
    """A detected mark.

    Attributes:
        centre_px: (2,) centre (u, v) of the blob's smallest enclosing circle, px.
        size_px: (2,) bounding-box width and height, px.
        area_px: number of pixels.
    """

    centre_px: NDArray[np.float64]
    size_px: NDArray[np.int64]
    area_px: int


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
    v, u = np.nonzero(labels == best)
    points = np.stack([u, v], axis=1).astype(np.float32)
    # pixel centres of the boundary: the circle through them, grown by half a pixel
    (cu, cv), _ = cv2.minEnclosingCircle(points)
    return Blob(np.array([cu, cv], dtype=float), size, area)
