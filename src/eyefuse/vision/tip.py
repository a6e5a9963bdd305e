"""The tool's tip in a foreground mask: a ball, its centre and radius (`vision.motion` step 5).

Walking back from the tip along the image of the tool's axis, the distance to the
foreground's outline peaks at the ball's centre; a least-squares circle (Kasa) through the
outline, leaving out the side the shaft joins, gives centre and radius.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2

__all__ = ["find_ball", "fit_circle"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

MAX_CIRCLE_RMS = 0.25
"""Largest rms distance of the outline from the fitted circle, in radii."""


def fit_circle(points: FloatArray) -> tuple[FloatArray, float, float]:
    """Kasa's algebraic circle through (N, 2) points: centre, radius, rms distance."""
    x, y = points[:, 0], points[:, 1]
    M = np.stack([x, y, np.ones_like(x)], axis=1)
    sol, *_ = np.linalg.lstsq(M, x * x + y * y, rcond=None)
    centre = sol[:2] / 2
    radius = float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))
    rms = float(np.sqrt(np.mean((np.hypot(x - centre[0], y - centre[1]) - radius) ** 2)))
    return centre, radius, rms


def find_ball(
    mask: NDArray[np.bool_], tip: FloatArray, u: FloatArray
) -> tuple[FloatArray, float] | str:
    """Centre and radius of the ball at the tip (`tip`, pointing along u), or why not."""
    cv2 = import_cv2()
    h, w = mask.shape
    reach = 40
    u0, v0 = int(max(tip[0] - reach, 0)), int(max(tip[1] - reach, 0))
    u1, v1 = int(min(tip[0] + reach + 1, w)), int(min(tip[1] + reach + 1, h))
    win = mask[v0:v1, u0:u1].astype(np.uint8)
    if win.size == 0 or not win.any():
        return "no foreground at the tool's tip"
    dist = cv2.distanceTransform(win, cv2.DIST_L2, 5)
    # walking from the tip along -u, the distance to the outline grows to the ball's
    # radius at its centre, then falls where the shaft joins: the first maximum
    vv, uu = np.mgrid[v0:v1, u0:u1]
    rel = np.stack([uu - tip[0], vv - tip[1]], axis=-1)
    along = -(rel @ u)
    across = np.abs(rel @ np.array([-u[1], u[0]]))
    profile = np.zeros(reach)
    where = np.zeros((reach, 2), dtype=int)
    for t in range(reach):
        near = (np.abs(along - t) <= 0.5) & (across <= 2.0)
        if near.any():
            scored = np.where(near, dist, -1.0)
            iy, ix = np.unravel_index(int(np.argmax(scored)), scored.shape)
            profile[t], where[t] = scored[iy, ix], (iy, ix)
    peaks = [
        t
        for t in range(1, reach - 2)
        if profile[t] >= 2.0 and profile[t] >= profile[t - 1] and profile[t] > profile[t + 2]
    ]
    if not peaks:
        return f"the tool's tip is no ball (thickest {profile.max():.1f} px)"
    iy, ix = where[peaks[0]]
    r0 = float(profile[peaks[0]])
    c = np.array([u0 + ix, v0 + iy], dtype=float)
    contours, _ = cv2.findContours(win, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = np.vstack([k.reshape(-1, 2) for k in contours]).astype(float) + np.array([u0, v0])
    radius = r0
    for _ in range(3):
        rel = outline - c
        dist_c = np.hypot(rel[:, 0], rel[:, 1])
        keep = (dist_c < 1.6 * radius + 1.5) & (rel @ u >= -0.3 * radius)
        if keep.sum() < 8:
            return "too little of the ball's outline is seen"
        c, radius, rms = fit_circle(outline[keep] + 0.0)
    if rms > MAX_CIRCLE_RMS * radius:
        return f"the tip's outline is no circle (rms {rms:.2f} px at radius {radius:.1f} px)"
    return c, radius
