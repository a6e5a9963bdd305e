"""The tool found by its motion: no mark, only the robot's known moves and the images.

While the robot makes known moves (the survey, `scene.survey`) the tool is the part of
the image that moves *rigidly with them*: the orientation is held, so everything from the
flange on translates by the move, its image by A m (A, 2x3 px/mm, the camera's local
affine image of a move), while the links turn and the background stays. One camera's
frames I_0..I_{K-1} at known positions X_k (mm, relative to the first) give the tool:

1. **Background and foreground**: the per-pixel median of the frames is the static scene;
   a pixel differing from it by more than 6 sigma of the sensor noise (sigma estimated
   from the frames, robustly) is foreground.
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
from .features import MarkColour

__all__ = ["FoundTool", "LearntColour", "find_tool"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

NOISE_SIGMAS = 6.0
"""Foreground: a pixel differs from the background by more than this many noise sigmas."""
MIN_THRESHOLD = 20.0
"""Lowest foreground threshold, grey levels (a noise-free render still aliases edges)."""
MODES = 6
"""Flow clusters tried per move."""
HYPOTHESES = 4
"""Image motions tried, each followed to a ball track; the most consistent track wins."""
BACKGROUND_FRAMES = 11
"""Frames whose median is the static background."""
FLOW_MOVES = 12
"""The first moves whose corners' flow proposes the image motion (they must span 3-D;
every later frame is then followed by the ball itself)."""
RIGID_SLACK = 0.2
"""How far (relative to a move's image) the rigid part may be from where the flow's
image motion puts it (the flow's A erred by 10-15 % where the wrist's corners outvoted
the tool's)."""
MAX_RADIUS_SPREAD = 0.15
"""Largest spread (std / median) of the ball's radius over the frames."""
MAX_CIRCLE_RMS = 0.25
"""Largest rms distance of the outline from the fitted circle, in radii."""
MAX_TIP_RESIDUAL_PX = 1.5
"""Largest disagreement of a frame's ball centre with the pinhole image of one rigid
point fitted to all of them, px (the centres scatter by 0.1-0.5 px; something else taken
for the ball is off by its size)."""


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


def _grey(image: Image) -> NDArray[np.uint8]:
    cv2 = import_cv2()
    out: NDArray[np.uint8] = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return out


def _foreground(stack: NDArray[np.uint8]) -> tuple[NDArray[np.bool_], NDArray[np.int16], float]:
    """(K, H, W) foreground masks, (K, H, W) colour distance to the background, threshold."""
    cv2 = import_cv2()
    # the median of up to BACKGROUND_FRAMES frames spread over the survey: the tool
    # covers a pixel in one or two of them
    pick = np.unique(np.linspace(0, len(stack) - 1, min(len(stack), BACKGROUND_FRAMES)).round())
    background = np.median(stack[pick.astype(int)], axis=0).astype(np.int16)
    diff = np.abs(stack.astype(np.int16) - background[None]).max(axis=-1).astype(np.int16)
    # the sensor noise, robustly, from one channel's differences (most pixels are static)
    one = stack[:, ::4, ::4, 1].astype(np.int16) - background[None, ::4, ::4, 1]
    sigma = 1.4826 * float(np.median(np.abs(one)))
    threshold = max(NOISE_SIGMAS * sigma, MIN_THRESHOLD)
    kernel = np.ones((3, 3), np.uint8)
    masks = np.stack(
        [
            cv2.morphologyEx((d > threshold).astype(np.uint8), cv2.MORPH_OPEN, kernel) > 0
            for d in diff
        ]
    )
    return masks, diff, threshold


def _flows(a: NDArray[np.uint8], b: NDArray[np.uint8], mask_a: NDArray[np.bool_]) -> FloatArray:
    """(n, 2) flow vectors of the moving foreground's corners from a to b, px.

    Corners (``cv2.goodFeaturesToTrack``) followed into b by pyramidal Lucas-Kanade and
    back, kept where they return within 1 px and moved by more than 1 px.
    """
    cv2 = import_cv2()
    pts = cv2.goodFeaturesToTrack(a, 400, 0.01, 3, mask=mask_a.astype(np.uint8))
    if pts is None or len(pts) < 4:
        return np.zeros((0, 2))
    lk = {
        "winSize": (15, 15),
        "maxLevel": 4,
        "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    }
    nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, **lk)
    back, st2, _ = cv2.calcOpticalFlowPyrLK(b, a, nxt, None, **lk)
    good = (st.ravel() == 1) & (st2.ravel() == 1)
    good &= np.linalg.norm((back - pts).reshape(-1, 2), axis=1) < 1.0
    flow = (nxt - pts).reshape(-1, 2)[good].astype(float)
    out: FloatArray = flow[np.linalg.norm(flow, axis=1) > 1.0]
    return out


def _modes(flow: FloatArray, radius: float = 1.5, most: int = MODES) -> list[FloatArray]:
    """The densest clusters of flow vectors (each the mean of its members), densest first."""
    left, out = flow.copy(), list[FloatArray]()
    while len(left) >= 3 and len(out) < most:
        near = np.linalg.norm(left[:, None] - left[None], axis=2) < radius
        best = int(np.argmax(near.sum(axis=1)))
        if near[best].sum() < 3:
            break
        out.append(left[near[best]].mean(axis=0))
        left = left[~near[best]]
    return out


def _image_motion(moves: FloatArray, flows: list[FloatArray]) -> list[FloatArray] | str:
    """Candidates A (2, 3) for the one image motion per mm that the flow vectors of all
    moves share, best first (at most `HYPOTHESES`).

    Hypotheses from one flow mode of each of three independent moves; each is scored by
    the flow vectors of every move that agree with its prediction A m_k.
    """
    axes = [int(np.argmax(np.abs(m) / np.linalg.norm(m))) for m in moves]
    pick = []
    for axis in range(3):  # the move along each axis whose flow is the richest
        along = [
            k
            for k, a in enumerate(axes)
            if a == axis
            and len(flows[k]) >= 3
            and abs(moves[k, a]) > 0.99 * np.linalg.norm(moves[k])
        ]
        pick.append(max(along, key=lambda k: len(flows[k])) if along else None)

    if any(k is None for k in pick):
        return "the moving tool was not seen in three independent moves"
    chosen = [k for k in pick if k is not None]
    M3 = moves[chosen]
    if abs(np.linalg.det(M3)) < 1e-6 * np.prod(np.linalg.norm(M3, axis=1)):
        return "the survey's moves do not span 3-D"
    modes = [_modes(flows[k]) for k in chosen]
    scored: list[tuple[float, FloatArray]] = []
    for d0 in modes[0]:
        for d1 in modes[1]:
            for d2 in modes[2]:
                A: FloatArray = np.asarray(
                    np.linalg.solve(M3, np.stack([d0, d1, d2])).T, dtype=float
                )
                score = 0.0
                for m, f in zip(moves, flows, strict=True):
                    pred = A @ m
                    tol = max(2.0, 0.05 * float(np.linalg.norm(pred)))
                    score += (
                        float(np.mean(np.linalg.norm(f - pred, axis=1) < tol)) if len(f) else 0.0
                    )
                scored.append((score, A))
    if not scored:
        return "no flow shared by the moves: the moving tool was not found"
    scored.sort(key=lambda t: -t[0])
    return [A for _, A in scored[:HYPOTHESES]]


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


def _fit_circle(points: FloatArray) -> tuple[FloatArray, float, float]:
    """Kasa's algebraic circle through (N, 2) points: centre, radius, rms distance."""
    x, y = points[:, 0], points[:, 1]
    M = np.stack([x, y, np.ones_like(x)], axis=1)
    sol, *_ = np.linalg.lstsq(M, x * x + y * y, rcond=None)
    centre = sol[:2] / 2
    radius = float(np.sqrt(max(sol[2] + centre @ centre, 0.0)))
    rms = float(np.sqrt(np.mean((np.hypot(x - centre[0], y - centre[1]) - radius) ** 2)))
    return centre, radius, rms


def _ball(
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
        c, radius, rms = _fit_circle(outline[keep] + 0.0)
    if rms > MAX_CIRCLE_RMS * radius:
        return f"the tip's outline is no circle (rms {rms:.2f} px at radius {radius:.1f} px)"
    return c, radius


def _learn_colour(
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
        for k in range(K):
            if np.isfinite(radii[k]):
                last, last_k, last_r = centres[k], k, radii[k]
                continue
            guess = last + A @ (X[k] - X[last_k]) + last_r * u  # the tip, from the ball
            found = _ball(masks[k], guess, u)
            if not isinstance(found, str):
                centres[k], radii[k] = found
                last, last_k, last_r = found[0], k, found[1]
        seen = np.isfinite(radii)
        if seen.sum() < 5 or np.linalg.matrix_rank(X[seen] - X[seen][0], tol=1e-3) < 3:
            why = _ball(masks[0], tip0, u)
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
    masks, _, threshold = _foreground(stack)
    greys = [_grey(i) for i in images]
    steps = np.diff(X, axis=0)
    moving = np.linalg.norm(steps, axis=1) > 1e-6
    first = np.nonzero(moving)[0][:FLOW_MOVES]
    flows = [_flows(greys[k], greys[k + 1], masks[k]) for k in first]
    hypotheses = _image_motion(steps[first], flows)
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
    colour = _learn_colour(images, centres, radii, masks)
    side = int(np.ceil(2 * np.nanmedian(radii))) + 1
    return FoundTool(centres, radii, A, fitted, colour, np.array([side, side]))
