"""The image motion of what moves with the robot, from its frames (`vision.motion` step 1-2).

One camera's frames at known robot positions: the static background is, per pixel, the
colour most frames agree on (`static_background`), the pixels that differ from it by
more than NOISE_SIGMAS noise sigmas the foreground; corners of the foreground followed
from frame to frame by pyramidal Lucas-Kanade (forward and back) give flow vectors,
whose densest clusters for one move per axis propose image motions A (2x3 px/mm), each
scored by how many flow vectors of the moves agree with A m.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2

__all__ = [
    "flow_vectors",
    "foreground_masks",
    "grey_image",
    "image_motions",
    "static_background",
]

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
"""Frames whose median gives the first background, from which the sensor noise is
estimated."""


def grey_image(image: Image) -> NDArray[np.uint8]:
    cv2 = import_cv2()
    out: NDArray[np.uint8] = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    return out


def static_background(stack: NDArray[np.uint8], tolerance: float) -> NDArray[np.int16]:
    """(H, W, 3) the static scene behind the moving tool: per pixel, the mean of the
    largest set of frames that agree with one of them within `tolerance` in every
    channel (the mode of the pixel's colours over the frames).

    Not the median: where the survey's moves lead the arm over the same pixels again
    and again (its z legs, the arm above the tool), the arm covers a pixel in more than
    half the frames (measured, camera 0 of `table4` series 2, seed 1, its 3 refused
    runs: the ball's start pixel showed the table, (198, 193, 183), in 11 of 33 frames,
    the ball, shaft, cube and links in the others; the median, (197, 135, 108), mixed
    the table's red with the ball's green and blue, and the pixel was foreground in all
    33 frames, a ghost of the tool; with the mode, in the 22 it is covered). The static
    colour is the one that recurs: the arm's parts do not agree with each other.
    Where at least half the frames agree with the median of `BACKGROUND_FRAMES` frames
    spread over the survey (most of the image), that median is the mode.
    """
    cv2 = import_cv2()
    K, H, W = stack.shape[:3]
    pick = np.unique(np.linspace(0, K - 1, min(K, BACKGROUND_FRAMES)).round()).astype(int)
    median = np.median(stack[pick], axis=0).astype(np.uint8)
    tol = int(np.floor(tolerance))
    agree = np.zeros((H, W), dtype=np.int16)
    for f in stack:
        agree += _channel_max(cv2.absdiff(f, median)) <= tol
    background = median.astype(np.int16)
    vv, uu = np.nonzero(agree < (K + 1) // 2)
    if len(vv) == 0:
        return background
    colours = stack[:, vv, uu].astype(np.int16)  # (K, n, 3), the pixels the median misses
    best = np.zeros(len(vv), dtype=np.int64)
    most = np.zeros(len(vv), dtype=np.int64)
    for k in range(K):  # the frame most others agree with, per pixel
        votes = (_channel_max(np.abs(colours - colours[k])) <= tol).sum(axis=0)
        better = votes > most
        best[better], most[better] = k, votes[better]
    mode = colours[best, np.arange(len(vv))]  # (n, 3)
    same = _channel_max(np.abs(colours - mode)) <= tol  # (K, n)
    mean = (colours * same[..., None]).sum(axis=0) / same.sum(axis=0)[:, None]
    background[vv, uu] = np.rint(mean).astype(np.int16)
    return background


def _channel_max(diff: NDArray[np.integer]) -> NDArray[np.integer]:
    """The largest of the last axis's three channels (numpy's max over a short last axis
    is several times slower)."""
    out: NDArray[np.integer] = np.maximum(np.maximum(diff[..., 0], diff[..., 1]), diff[..., 2])
    return out


def foreground_masks(
    stack: NDArray[np.uint8],
) -> tuple[NDArray[np.bool_], NDArray[np.int16], float]:
    """(K, H, W) foreground masks, (K, H, W) colour distance to the background, threshold."""
    cv2 = import_cv2()
    # the sensor noise, robustly, from one channel's differences to the median of up to
    # BACKGROUND_FRAMES frames spread over the survey (most pixels are static)
    pick = np.unique(np.linspace(0, len(stack) - 1, min(len(stack), BACKGROUND_FRAMES)).round())
    median = np.median(stack[pick.astype(int), ::4, ::4, 1], axis=0)
    one = stack[:, ::4, ::4, 1].astype(np.float64) - median[None]
    sigma = 1.4826 * float(np.median(np.abs(one)))
    threshold = max(NOISE_SIGMAS * sigma, MIN_THRESHOLD)
    background = static_background(stack, threshold)
    diff = np.abs(stack.astype(np.int16) - background[None]).max(axis=-1).astype(np.int16)
    kernel = np.ones((3, 3), np.uint8)
    masks = np.stack(
        [
            cv2.morphologyEx((d > threshold).astype(np.uint8), cv2.MORPH_OPEN, kernel) > 0
            for d in diff
        ]
    )
    return masks, diff, threshold


def flow_vectors(
    a: NDArray[np.uint8], b: NDArray[np.uint8], mask_a: NDArray[np.bool_]
) -> FloatArray:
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


def flow_modes(flow: FloatArray, radius: float = 1.5, most: int = MODES) -> list[FloatArray]:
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


def image_motions(moves: FloatArray, flows: list[FloatArray]) -> list[FloatArray] | str:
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
    modes = [flow_modes(flows[k]) for k in chosen]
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
