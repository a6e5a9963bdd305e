"""A colour channel learnt from the images: the tool's, once found by its motion.

`vision.motion` finds the ball without colour; to track it like a colour mark
(`vision.marks`) it learns Fisher's linear discriminant of the ball's pixels against the
scene's (`learn_colour`), a `MarkColour` with an offset (`LearntColour`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from .features import MarkColour

__all__ = ["LearntColour", "learn_colour"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


class LearntColour(MarkColour):
    """A colour feature learnt from the images: ``clip(w . RGB + offset)``.

    Attributes:
        offset: added after the projection (the background maps to about 0).
    """

    offset: float

    def __init__(
        self, name: str, weights: tuple[float, float, float], threshold: int, offset: float
    ) -> None:
        super().__init__(name, weights, threshold)
        object.__setattr__(self, "offset", float(offset))

    def feature(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        cv2 = import_cv2()
        m = np.array([[*self.weights, self.offset]], dtype=np.float32)
        out: NDArray[np.uint8] = cv2.transform(image, m)
        return out.reshape(image.shape[:2])


def learn_colour(
    images: Sequence[Image], centres: FloatArray, radii: FloatArray, masks: NDArray[np.bool_]
) -> LearntColour:
    """Fisher's discriminant of the ball's pixels against the whole scene's.

    The background is every 4th pixel of the frames, away from the ball (the wood, the
    table, the arm, the other mark: whatever the tool will pass over); the offset puts
    the scene's 99.5th percentile at 0 and the ball's mean at 200, so that the channel is
    dark nearly everywhere but on the tool.
    """
    inner, outer = [], []
    for image, c, r in zip(images, centres, radii, strict=True):
        if not np.all(np.isfinite(c)):
            continue
        h, w = image.shape[:2]
        vv, uu = np.mgrid[0:h, 0:w]
        d = np.hypot(uu - c[0], vv - c[1])
        inner.append(image[(d < 0.6 * r)].astype(float))
        far = d > 2.5 * r
        outer.append(image[::4, ::4][far[::4, ::4]].astype(float))
    a, b = np.vstack(inner), np.vstack(outer)
    cov = np.cov(a.T) + np.cov(b.T) + np.eye(3)
    w = np.linalg.solve(cov, a.mean(axis=0) - b.mean(axis=0))
    top = float(np.percentile(b @ w, 99.5))
    span = max(float(a.mean(axis=0) @ w) - top, 1e-6)
    w *= 200.0 / span
    offset = -top * 200.0 / span
    weights = (float(w[0]), float(w[1]), float(w[2]))
    return LearntColour("tool (learnt from its motion)", weights, 100, offset)
