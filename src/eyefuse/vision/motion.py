"""The tool found by its motion: no mark, only the robot's known moves and the images.

While the robot makes known moves (the survey, `scene.survey`) the tool is the part of
the image that moves *rigidly with them*: the orientation is held, so everything from the
flange on translates by the move, its image by A m (A, 2x3 px/mm, the camera's local
affine image of a move), while the links turn and the background stays. One camera's
frames I_0..I_{K-1} at known positions X_k (mm, relative to the first) give the tool:

1. **Background and foreground**: the per-pixel mode of the frames (the colour most of
   them agree on, `image_motion.static_background`) is the static scene; a pixel
   differing from it by more than 6 sigma of the sensor noise (sigma estimated from the
   frames, robustly) is foreground.
2. **Image motion A**: for each move m_k = X_{k+1} - X_k the foreground-gated images'
   phase correlation proposes shifts (its strongest peaks); the one under which most
   foreground pixels keep their colour is the rigid part's shift d_k. A is the least
   squares solution of d_k = A m_k over the moves (shifts that do not fit are dropped;
   three independent moves must remain).
3. **The rigid part**: foreground pixels of the first frame whose colour is found again at
   x + A X_k in (most) other frames.
4. **The tip**: the rigid part's extreme pixel along u = A a / |A a|, the image of the
   tool's axis a (the direction the tool points, in the robot frame: the peg's, +z).
5. **The ball's centre**, in every frame: the tool tip is a ball (the peg's), its
   silhouette a circle; a least-squares circle (Kasa) through the foreground's outline
   near the tip, leaving out the side the shaft joins (-u), gives centre and radius.
6. **Its appearance**: a colour channel learnt from the frames (Fisher's linear
   discriminant of the ball's pixels against its surroundings, `LearntColour`), in
   which the tool is then marked and tracked like a colour mark (`vision.marks`).

Refused, with the reason, never guessed: no three independent moves seen, no rigid
part, no ball-like tip, a circle that fits badly, tip positions that contradict A.
Hand-written: the steps above (the method); FFTs, distance transforms and contours are
numpy's and OpenCV's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from .image_motion import flow_vectors, foreground_masks, grey_image, image_motions
from .learnt import LearntColour, learn_colour
from .tip import find_ball

__all__ = ["FoundTool", "LearntColour", "find_tool"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

FLOW_MOVES = 12
"""The first moves whose corners' flow proposes the image motion (they must span 3-D;
every later frame is then followed by the ball itself)."""
RIGID_SLACK = 0.2
"""How far (relative to a move's image) the rigid part may be from where the flow's
image motion puts it (the flow's A erred by 10-15 % where the wrist's corners outvoted
the tool's)."""
MAX_RADIUS_SPREAD = 0.15
"""Largest spread (std / median) of the ball's radius over the frames."""
MAX_TIP_RESIDUAL_PX = 1.5
"""Largest disagreement of a frame's ball centre with the pinhole image of one rigid
point fitted to all of them, px (the centres scatter by 0.1-0.5 px; something else taken
for the ball is off by its size)."""


@dataclass(frozen=True)
class FoundTool:
    """The tool in one camera's survey frames.

    Attributes:
        centre_px: (K, 2) the ball's centre in every frame, px (NaN where not found).
        radius_px: (K,) its radius, px.
        A: (2, 3) image of a move, px per mm.
        fitted_px: (K, 2) the rigid motion fitted to the centres, at every frame, px.
        colour: the feature channel learnt for it.
        size_px: (2,) its size for a template, px.
    """

    centre_px: FloatArray
    radius_px: FloatArray
    A: FloatArray
    fitted_px: FloatArray
    colour: LearntColour
    size_px: NDArray[np.int64]


def _rigid_fit(
    X: FloatArray, centres: FloatArray, seen: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray]:
    """One rigid point's images fitted: the affine fit (rows c_0, A^T: (4, 2)) for the
    frame-to-frame guesses, and (K, 2) the images at every frame from a pinhole fit
    (normalised DLT, `core.selfcal.dlt`; with fewer than 8 frames, the affine fit)."""
    from ..core.selfcal import dlt

    design = np.hstack([np.ones((int(seen.sum()), 1)), X[seen] - X[0]])
    sol: FloatArray = np.asarray(np.linalg.lstsq(design, centres[seen], rcond=None)[0], dtype=float)
    affine: FloatArray = sol[0] + (X - X[0]) @ sol[1:]
    if seen.sum() < 8:
        return sol, affine
    P = dlt(X[seen], centres[seen])
    h = X @ P[:, :3].T + P[:, 3]
    if not np.all(h[:, 2] > 0):
        return sol, affine
    pinhole: FloatArray = h[:, :2] / h[:, 2:3]
    return sol, pinhole


def _track(
    stack: NDArray[np.uint8],
    masks: NDArray[np.bool_],
    threshold: float,
    X: FloatArray,
    A: FloatArray,
    a_axis: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, float, FloatArray] | str:
    """The ball followed through the frames under the image motion A: (K, 2) centres,
    (K,) radii (NaN where not found), A refined by them, rms residual, (K, 2) the fitted
    rigid motion at every frame; or why not."""
    K = len(stack)
    u = A @ a_axis
    if not np.linalg.norm(u) > 1e-6:
        return "the tool's axis points at the camera: its tip cannot be told apart"
    u = u / np.linalg.norm(u)
    # the rigid part in frame 0: foreground found again where A moves it in the other
    # frames, within a slack of RIGID_SLACK of the move's image (A is the flow's estimate,
    # a part of the arm near the tool may have set it); frames at the start say nothing
    cv2 = import_cv2()
    h, w = masks.shape[1:]
    ys, xs = np.nonzero(masks[0])
    agree = np.zeros(len(ys))
    used = 0
    for k in range(1, K):
        shift = A @ (X[k] - X[0])
        if np.linalg.norm(X[k] - X[0]) < 1.0:
            continue
        used += 1
        slack = int(np.ceil(RIGID_SLACK * np.linalg.norm(shift))) + 1
        grown = cv2.dilate(masks[k].astype(np.uint8), np.ones((2 * slack + 1,) * 2, np.uint8))
        du, dv = np.rint(shift).astype(int)
        y2, x2 = ys + dv, xs + du
        inside = (y2 >= 0) & (y2 < h) & (x2 >= 0) & (x2 < w)
        agree += inside & (grown[np.clip(y2, 0, h - 1), np.clip(x2, 0, w - 1)] > 0)
    rigid = agree >= 0.7 * max(used, 1)
    if rigid.sum() < 20:
        return "no part of the image moves rigidly with the robot's moves"
    pts = np.stack([xs[rigid], ys[rigid]], axis=1).astype(float)
    tip0 = pts[int(np.argmax(pts @ u))]
    centres = np.full((K, 2), np.nan)
    radii = np.full(K, np.nan)
    for _ in range(2):  # from frame to frame, then again with A refined by the ball
        last, last_k, last_r = tip0, 0, 0.0
        A_now = A
        for k in range(K):
            if np.isfinite(radii[k]):
                last, last_k, last_r = centres[k], k, radii[k]
                continue
            guess = last + A_now @ (X[k] - X[last_k]) + last_r * u  # the tip, from the ball
            found = find_ball(masks[k], guess, u)
            if not isinstance(found, str):
                centres[k], radii[k] = found
                last, last_k, last_r = found[0], k, found[1]
                # the guesses follow the ball's own motion as soon as it determines one:
                # the flow's A errs by 10-20 % where the wrist's corners outvote the
                # tool's, 7 px on a 35 mm move, more than the ball's radius
                got = np.isfinite(radii)
                if got.sum() >= 4 and np.linalg.matrix_rank(X[got] - X[got][0], tol=1e-3) == 3:
                    A_now = _rigid_fit(X, centres, got)[0][1:].T
        seen = np.isfinite(radii)
        if seen.sum() < 5 or np.linalg.matrix_rank(X[seen] - X[seen][0], tol=1e-3) < 3:
            why = find_ball(masks[0], tip0, u)
            return f"the tool's tip was found in {int(seen.sum())} of {K} frames" + (
                f" ({why})" if isinstance(why, str) else ""
            )
        # the ball's centre is one rigid point seen by a pinhole camera: fit it robustly
        # (`_rigid_fit`), dropping frames where something else was taken for the ball
        for _ in range(4):
            sol, fitted = _rigid_fit(X, centres, seen)
            residual = np.linalg.norm(centres[seen] - fitted[seen], axis=1)
            bad = residual > MAX_TIP_RESIDUAL_PX
            if not bad.any():
                break
            drop = np.nonzero(seen)[0][bad]
            centres[drop], radii[drop] = np.nan, np.nan
            seen = np.isfinite(radii)
            if seen.sum() < 5 or np.linalg.matrix_rank(X[seen] - X[0], tol=1e-3) < 3:
                return (
                    f"the tip's positions contradict the tool's motion (by up to "
                    f"{float(residual.max()):.1f} px)"
                )
        A = sol[1:].T
    if bad.any():
        return f"the tip's positions contradict the tool's motion by {float(residual.max()):.1f} px"
    radius_spread = float(np.nanstd(radii) / np.nanmedian(radii))
    if radius_spread > MAX_RADIUS_SPREAD:
        return f"the tip's size changes from frame to frame by {radius_spread:.0%}: no ball"
    return centres, radii, A, float(np.sqrt(np.mean(residual**2))), fitted


def find_tool(
    images: Sequence[Image], positions_mm: FloatArray, axis: FloatArray | None = None
) -> FoundTool | str:
    """Find the tool in one camera's frames taken at known robot positions.

    Args:
        images: (K,) (H, W, 3) uint8 RGB frames of one camera, K >= 4.
        positions_mm: (K, 3) the tool's positions relative to the first, robot frame, mm;
            the moves between consecutive frames must span 3-D.
        axis: (3,) the direction the tool points in the robot frame (default +z, the
            peg's: down in the task frame).

    Returns:
        The tool, or why it was not found.
    """
    X = np.asarray(positions_mm, dtype=float)
    if len(images) < 4 or X.shape != (len(images), 3) or not np.all(np.isfinite(X)):
        return f"{len(images)} frames at positions of shape {X.shape}: need K >= 4 and (K, 3)"
    a_axis = np.array([0.0, 0.0, 1.0]) if axis is None else np.asarray(axis, float)
    stack = np.stack([np.ascontiguousarray(i) for i in images])
    masks, _, threshold = foreground_masks(stack)
    greys = [grey_image(i) for i in images]
    steps = np.diff(X, axis=0)
    moving = np.linalg.norm(steps, axis=1) > 1e-6
    first = np.nonzero(moving)[0][:FLOW_MOVES]
    flows = [flow_vectors(greys[k], greys[k + 1], masks[k]) for k in first]
    hypotheses = image_motions(steps[first], flows)
    if isinstance(hypotheses, str):
        return hypotheses
    tracks: list[tuple[FloatArray, FloatArray, FloatArray, float, FloatArray] | str] = []
    for A in hypotheses:  # best first; a track through most frames ends the search
        tracks.append(_track(stack, masks, threshold, X, A, a_axis))
        last = tracks[-1]
        if not isinstance(last, str) and np.isfinite(last[1]).mean() >= 0.5:
            break
    good = [t for t in tracks if not isinstance(t, str)]
    if not good:
        return str(tracks[0])
    # the most frames on one rigid track, then the tightest fit
    centres, radii, A, _, fitted = max(good, key=lambda t: (int(np.isfinite(t[1]).sum()), -t[3]))
    colour = learn_colour(images, centres, radii, masks)
    side = int(np.ceil(2 * np.nanmedian(radii))) + 1
    return FoundTool(centres, radii, A, fitted, colour, np.array([side, side]))
