"""Colour feature images: one channel in which a mark is bright and everything else dark.

A mark of a distinct colour is matched not on grey levels but on a linear colour
projection ``f = clip(w_r R + w_g G + w_b B, 0, 255)`` tuned to it. Its background (table,
wood, arm, the other mark) maps to about zero whatever it is, so the mark keeps its
appearance when it moves over a different background; the smoothed edges then fade into
the same dark surround in the template and in every later frame.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2

__all__ = ["GREEN_MARK", "ORANGE_MARK", "HueMark", "MarkColour"]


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


@dataclass(frozen=True)
class HueMark(MarkColour):
    """A colour mark told apart by its hue: the feature is 255 at `hue_deg`, falling
    linearly to 0 `width_deg` away, times a ramp in saturation (0 below `min_saturation`,
    full 0.2 above it) and in value (0 at black, full from 0.25), so that wood, grey,
    white and shadow map to 0 whatever their brightness (the keyed scene's six track
    points, `scene.keyed`)."""

    hue_deg: float = 0.0
    width_deg: float = 18.0
    min_saturation: float = 0.3

    @classmethod
    def of(cls, name: str, rgb: tuple[float, float, float], threshold: int = 60) -> HueMark:
        """The mark of a material's colour `rgb` (each in [0, 1]), at its hue."""
        hue = colorsys.rgb_to_hsv(*rgb)[0]
        return cls(name, (0.0, 0.0, 0.0), threshold, hue_deg=360.0 * hue)

    def feature(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        cv2 = import_cv2()
        hsv = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV_FULL).astype(np.float32)
        hue = hsv[..., 0] * (360.0 / 256.0)
        distance = np.abs((hue - self.hue_deg + 180.0) % 360.0 - 180.0)
        weight = np.clip(1.0 - distance / self.width_deg, 0.0, 1.0)
        weight *= np.clip((hsv[..., 1] / 255.0 - self.min_saturation) / 0.2, 0.0, 1.0)
        weight *= np.clip(hsv[..., 2] / 255.0 / 0.25, 0.0, 1.0)
        out: NDArray[np.uint8] = (255.0 * weight).astype(np.uint8)
        return out


ORANGE_MARK = MarkColour("orange tool mark", (1.5, -0.45, -3.0), threshold=60)
"""The tool mark: the peg's orange tip (saturated orange; wood, grey and white map to 0)."""

GREEN_MARK = MarkColour("green target mark", (-1.5, 1.5, -2.25), threshold=60)
"""The target mark: a green annulus around the hole."""
