"""Sub-pixel centre models of the marks: where a mark's centre is, from its outline.

The detector (`vision.detect`) puts a mark's centre at the smallest enclosing circle of
its thresholded pixels: whole pixels, so its centre jumps by up to half a pixel as the
mark's outline crosses pixel boundaries (measured on the target: 0.3-0.7 px mean from its
true image, per camera). A centre model fits the outline at sub-pixel precision instead:

* **The hole's outline** (`hole_centre`): the target is a ring around the hole, seen as
  an elliptical annulus. Along rays from an approximate centre, the mark's feature rises
  from the dark hole to the ring; the half-level crossing (linear interpolation between
  samples) is a sub-pixel point of the hole's outline, and OpenCV's `fitEllipse` through
  those points gives the centre. The inner outline, not the outer one: a circle's image
  centre is off the image of its centre by about f r^2 / d^2 (perspective), and lens
  distortion bends a larger outline more; the hole (8 mm) is the smaller of the two
  (measured against the true images, 2 seeds x 4 camera placements x 8 poses: inner
  ellipse 0.05-0.14 px mean per camera, outer 0.10-0.27 px, enclosing circle 0.29-0.67).

What the centre is the centre *of*: the ring is a slab 0.6 mm thick on the cube's top
face, so its outline's centre is the image of the slab's middle, 0.3 mm above the hole's
opening (`scene.mjcf.TARGET_MARK_CENTRE_MM`); the scene accounts for that in the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2

__all__ = ["OutlineFit", "hole_centre", "ray_profiles"]

FloatArray = NDArray[np.float64]

RAYS = 72
"""Rays from the approximate centre (every 5 degrees)."""
RAY_STEP_PX = 0.25
"""Sampling step along a ray, px."""
MIN_OUTLINE_POINTS = 36
"""Fewest outline points (of `RAYS`) an ellipse is fitted through."""
MAX_OUTLINE_RMS = 0.15
"""Largest rms distance of the outline points from the fitted ellipse, in units of its
mean semi-axis (a hole's outline fits to a few hundredths)."""


def ray_profiles(
    feature: NDArray[np.floating] | NDArray[np.uint8],
    centre_px: FloatArray,
    length_px: float,
    rays: int = RAYS,
    step_px: float = RAY_STEP_PX,
) -> tuple[FloatArray, FloatArray, NDArray[np.float32]]:
    """The feature sampled (bilinearly) along `rays` rays from `centre_px`.

    Returns:
        angles (rays,) rad, radii (S,) px, profiles (rays, S).
    """
    cv2 = import_cv2()
    angles = np.linspace(0.0, 2.0 * np.pi, rays, endpoint=False)
    radii = np.arange(0.0, length_px, step_px)
    map_u = (centre_px[0] + np.cos(angles)[:, None] * radii[None]).astype(np.float32)
    map_v = (centre_px[1] + np.sin(angles)[:, None] * radii[None]).astype(np.float32)
    image = np.ascontiguousarray(feature, dtype=np.float32)
    profiles = cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return angles, radii, profiles


@dataclass(frozen=True)
class OutlineFit:
    """An ellipse fitted through sub-pixel outline points.

    Attributes:
        centre_px: (2,) the ellipse's centre (u, v), px.
        axes_px: (2,) its full axes, px.
        points: number of outline points it was fitted through.
        rms: rms distance of the points from the ellipse over its mean semi-axis.
    """

    centre_px: FloatArray
    axes_px: FloatArray
    points: int
    rms: float


def _ellipse(points: FloatArray) -> OutlineFit:
    cv2 = import_cv2()
    (cu, cv), (a, b), angle = cv2.fitEllipse(points.astype(np.float32))
    centre = np.array([cu, cv], dtype=float)
    t = np.deg2rad(angle)
    rot = np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])
    local = (points - centre) @ rot.T  # ellipse axes along x, y
    semi = np.array([max(a, 1e-6), max(b, 1e-6)]) / 2
    radial = np.hypot(local[:, 0] / semi[0], local[:, 1] / semi[1])
    rms = float(np.sqrt(np.mean((radial - 1.0) ** 2)))
    return OutlineFit(centre, np.array([a, b], dtype=float), len(points), rms)


def _rising_edges(
    angles: FloatArray, radii: FloatArray, profiles: NDArray[np.float32], outer_px: float
) -> FloatArray:
    """Per ray, the first sub-pixel crossing of half the way from the hole's level (the
    ray's start) to the ring's (the ray's maximum within `outer_px`): (n, 2) offsets."""
    within = radii <= outer_px
    out = []
    for angle, p in zip(angles, profiles, strict=True):
        low, high = float(p[0]), float(p[within].max())
        if high - low <= 0.0:
            continue
        level = 0.5 * (low + high)
        above = np.flatnonzero(p[within] >= level)
        k = int(above[0]) if above.size else 0
        if k == 0:
            continue
        f = (level - p[k - 1]) / (p[k] - p[k - 1])
        r = radii[k - 1] + f * (radii[k] - radii[k - 1])
        out.append(r * np.array([np.cos(angle), np.sin(angle)]))
    return np.array(out).reshape(-1, 2)


def hole_centre(
    feature: NDArray[np.uint8], centre_px: FloatArray, outer_radius_px: float
) -> OutlineFit | str:
    """The centre of the hole inside a ring mark, from an ellipse through its outline.

    Args:
        feature: (H, W) the ring's feature channel (`MarkColour.feature`): the ring bright,
            the hole dark.
        centre_px: (2,) an approximate centre (the detector's), within about a third of the
            hole's radius.
        outer_radius_px: the ring's outer radius in the image, px (its blob's half size).

    Returns:
        The fit, or why there is none (too few outline points; an outline that is no
        ellipse: something in front of the ring).
    """
    centre = np.asarray(centre_px, dtype=float)
    fit: OutlineFit | None = None
    for _ in range(2):  # the second pass from the first pass's centre
        angles, radii, profiles = ray_profiles(feature, centre, 1.2 * outer_radius_px + 2.0)
        edges = _rising_edges(angles, radii, profiles, 1.2 * outer_radius_px)
        if len(edges) < MIN_OUTLINE_POINTS:
            return (
                f"the hole's outline found on {len(edges)} of {RAYS} rays "
                f"(fewer than {MIN_OUTLINE_POINTS})"
            )
        fit = _ellipse(centre + edges)
        if not np.all(np.isfinite(fit.centre_px)) or fit.rms > MAX_OUTLINE_RMS:
            return f"the hole's outline is no ellipse (rms {fit.rms:.2f} of its radius)"
        if np.linalg.norm(fit.centre_px - np.asarray(centre_px)) > outer_radius_px:
            return "the hole's outline is centred outside the ring"
        centre = fit.centre_px
    assert fit is not None
    return fit
