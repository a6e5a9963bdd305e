"""A colour channel learnt from the images: the tool's, once found by its motion.

`vision.motion` finds the ball without colour; to track it like a colour mark
(`vision.marks`) it learns Fisher's linear discriminant of the ball's pixels against the
scene's (`learn_colour`), a `MarkColour` with an offset (`LearntColour`), and a second
projection for the ball's sub-pixel outline (`LearntColour.linear`, the coverage model of
`vision.centres`), in which the ball's shading is suppressed.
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


OUTLINE_DISC = 0.9
"""The ball's pixels the outline channel is learnt from: within this fraction of its
radius (its shading is strongest towards the outline)."""
OUTLINE_SURROUND = (1.5, 3.0)
"""The scene the outline channel contrasts the ball with: the pixels between these
multiples of its radius, what its outline mixes with (the coverage model's B).

Both chosen on `table4`'s survey frames of seed 2, not the test seed 1 (6 runs, 18
cameras, the ball clear of its start; coverage-model centre from the true image, mean
per camera, px): the tracking channel 0.24 / 0.34 / 0.30; against the whole scene, with
the ball within 0.6 / 0.75 / 0.9 of its radius, 0.20 / 0.20 / 0.14, 0.15 / 0.18 / 0.13,
0.12 / 0.16 / 0.15; against the surroundings, within 0.75 or 0.9, 0.10 / 0.12 / 0.19 and
0.08 / 0.13 / 0.18 (v bias -0.03, +0.03, +0.06); the orange mark's channel 0.09 /
0.13 / 0.17."""


class LearntColour(MarkColour):
    """A colour feature learnt from the images: ``clip(w . RGB + offset)``.

    Attributes:
        offset: added after the projection (the background maps to about 0).
        outline_weights: the projection `linear` gives, for the coverage model of the
            ball's outline (None: `weights`).
    """

    offset: float
    outline_weights: tuple[float, float, float] | None

    def __init__(
        self,
        name: str,
        weights: tuple[float, float, float],
        threshold: int,
        offset: float,
        outline_weights: tuple[float, float, float] | None = None,
    ) -> None:
        super().__init__(name, weights, threshold)
        object.__setattr__(self, "offset", float(offset))
        object.__setattr__(self, "outline_weights", outline_weights)

    def linear(self, image: NDArray[np.uint8]) -> NDArray[np.float32]:
        """(H, W) float32 ``outline_weights . RGB``, not clipped: the coverage model's
        channel (`vision.centres.ball_centre`). Not the tracking channel: that one makes
        the ball stand out from the whole scene, and the scene's colours outweigh the
        ball's own variation in it, so the ball's shading showed (its lit top brighter
        than its lower edge, and the half-coverage outline moved with it: 0.2-0.3 px,
        mostly in v, where the orange mark's channel, its red saturated, gave 0.1)."""
        if self.outline_weights is None:
            return super().linear(image)
        cv2 = import_cv2()
        m = np.array([self.outline_weights], dtype=np.float32)
        out: NDArray[np.float32] = cv2.transform(image.astype(np.float32), m)
        return out.reshape(image.shape[:2])

    def feature(self, image: NDArray[np.uint8]) -> NDArray[np.uint8]:
        cv2 = import_cv2()
        m = np.array([[*self.weights, self.offset]], dtype=np.float32)
        out: NDArray[np.uint8] = cv2.transform(image, m)
        return out.reshape(image.shape[:2])


def _fisher(ball: FloatArray, scene: FloatArray, cov: FloatArray) -> tuple[FloatArray, float]:
    """Fisher's direction for the class covariance `cov`, scaled so that the ball's mean
    lies 200 above the scene's 99.5th percentile; and the offset that puts that
    percentile at 0."""
    w = np.linalg.solve(cov, ball.mean(axis=0) - scene.mean(axis=0))
    top = float(np.percentile(scene @ w, 99.5))
    span = max(float(ball.mean(axis=0) @ w) - top, 1e-6)
    return w * (200.0 / span), -top * 200.0 / span


def learn_colour(
    images: Sequence[Image], centres: FloatArray, radii: FloatArray, masks: NDArray[np.bool_]
) -> LearntColour:
    """Fisher's discriminant of the ball's pixels against the whole scene's.

    The background is every 4th pixel of the frames, away from the ball (the wood, the
    table, the arm, the other mark: whatever the tool will pass over); the offset puts
    the scene's 99.5th percentile at 0 and the ball's mean at 200, so that the channel is
    dark nearly everywhere but on the tool.

    The outline channel (`LearntColour.linear`) is Fisher's discriminant of the ball's
    pixels within `OUTLINE_DISC` of its radius against its surroundings
    (`OUTLINE_SURROUND`), with each class's covariance scaled to unit trace: the ball's
    own variation (its shading) then weighs as much as its surroundings', whatever their
    sizes, and is suppressed.
    """
    inner, disc, outer, near = [], [], [], []
    for image, c, r in zip(images, centres, radii, strict=True):
        if not np.all(np.isfinite(c)):
            continue
        h, w = image.shape[:2]
        vv, uu = np.mgrid[0:h, 0:w]
        d = np.hypot(uu - c[0], vv - c[1])
        inner.append(image[(d < 0.6 * r)].astype(float))
        disc.append(image[(d < OUTLINE_DISC * r)].astype(float))
        near.append(image[(d > OUTLINE_SURROUND[0] * r) & (d < OUTLINE_SURROUND[1] * r)])
        far = d > 2.5 * r
        outer.append(image[::4, ::4][far[::4, ::4]].astype(float))
    a, b = np.vstack(inner), np.vstack(outer)
    w, offset = _fisher(a, b, np.cov(a.T) + np.cov(b.T) + np.eye(3))
    e, s = np.vstack(disc), np.vstack(near).astype(float)
    ce, cs = np.cov(e.T), np.cov(s.T)
    unit = ce / max(float(np.trace(ce)), 1e-9) + cs / max(float(np.trace(cs)), 1e-9)
    w_outline, _ = _fisher(e, s, unit + 1e-6 * np.eye(3))
    return LearntColour(
        "tool (learnt from its motion)",
        (float(w[0]), float(w[1]), float(w[2])),
        100,
        offset,
        (float(w_outline[0]), float(w_outline[1]), float(w_outline[2])),
    )
