"""Colour feature images: one channel in which a mark is bright and everything else dark.

A mark of a distinct colour is matched not on grey levels but on a linear colour
projection ``f = clip(w_r R + w_g G + w_b B, 0, 255)`` tuned to it. Its background (table,
wood, arm, the other mark) maps to about zero whatever it is, so the mark keeps its
appearance when it moves over a different background; the smoothed edges then fade into
the same dark surround in the template and in every later frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2

__all__ = ["GREEN_MARK", "ORANGE_MARK", "MarkColour"]


@dataclass(frozen=True)
class MarkColour:
    """A colour mark and its feature channel.

    Attributes:
        name: for messages.
        weights: (w_r, w_g, w_b) of the projection, applied to RGB images.
        threshold: feature value above which a pixel belongs to the mark (detection).
    """

    name: str
    weights: tuple[float, float, float]
    threshold: int

    def feature(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """(H, W) uint8 feature channel of an (H, W, 3) uint8 RGB image or patch."""
        cv2 = import_cv2()
        m = np.array([self.weights], dtype=np.float32)
        out: NDArray[np.uint8] = cv2.transform(image, m)
        return out.reshape(image.shape[:2])

    def linear(self, image: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(H, W) float32 projection ``w_r R + w_g G + w_b B``, not clipped: linear in the
        image, so a pixel that mixes the mark and its background maps to the same mix
        of their values (what a blurred edge does; `vision.centres`)."""
        cv2 = import_cv2()
        m = np.array([self.weights], dtype=np.float32)
        out: NDArray[np.float32] = cv2.transform(image.astype(np.float32), m)
        return out.reshape(image.shape[:2])


ORANGE_MARK = MarkColour("orange tool mark", (1.5, -0.45, -3.0), threshold=60)
"""The tool mark: the peg's orange tip (saturated orange; wood, grey and white map to 0)."""

GREEN_MARK = MarkColour("green target mark", (-1.5, 1.5, -2.25), threshold=60)
"""The target mark: a green annulus around the hole."""
