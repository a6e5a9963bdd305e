"""Drawing on camera images for reports (paper Fig. 6): the tracked trajectory and marks."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2

__all__ = ["draw_trajectory", "montage"]

Image = NDArray[np.uint8]


def draw_trajectory(
    image: Image,
    tool_px: NDArray[np.float64],
    target_px: NDArray[np.float64] | None = None,
    goal_px: NDArray[np.float64] | None = None,
    label: str = "",
) -> Image:
    """A copy of an RGB image with the tool's image trajectory drawn on it.

    Args:
        image: (H, W, 3) uint8 RGB.
        tool_px: (T, 2) tracked tool positions in order, px; NaN rows (lost) are skipped.
        target_px: (2,) the tracked target, drawn as a cross.
        goal_px: (2,) the goal image (target plus projected goal offset), drawn as a circle.
        label: text written in the top-left corner.
    """
    cv2 = import_cv2()
    out = np.ascontiguousarray(image.copy())
    pts = tool_px[np.all(np.isfinite(tool_px), axis=1)]
    shift = 4  # draw with sub-pixel precision
    scale = float(1 << shift)
    if len(pts) > 1:
        poly = np.rint(pts * scale).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(out, [poly], False, (255, 230, 0), 1, cv2.LINE_AA, shift)
    for p in pts:
        centre = (int(np.rint(p[0] * scale)), int(np.rint(p[1] * scale)))
        cv2.circle(out, centre, 2 << shift, (255, 230, 0), 1, cv2.LINE_AA, shift)
    if target_px is not None and np.all(np.isfinite(target_px)):
        t = (int(np.rint(target_px[0])), int(np.rint(target_px[1])))
        cv2.drawMarker(out, t, (255, 0, 255), cv2.MARKER_CROSS, 14, 1, cv2.LINE_AA)
    if goal_px is not None and np.all(np.isfinite(goal_px)):
        g = (int(np.rint(goal_px[0])), int(np.rint(goal_px[1])))
        cv2.circle(out, g, 6, (0, 255, 255), 1, cv2.LINE_AA)
    if label:
        cv2.putText(
            out, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA
        )
    return out


def montage(rows: list[list[Image]]) -> Image:
    """Tile images (each row the same count) into one, padding to the largest size."""
    h = max(im.shape[0] for row in rows for im in row)
    w = max(im.shape[1] for row in rows for im in row)

    def pad(im: Image) -> Image:
        canvas = np.zeros((h, w, 3), dtype=np.uint8)
        canvas[: im.shape[0], : im.shape[1]] = im
        return canvas

    return np.vstack([np.hstack([pad(im) for im in row]) for row in rows])
