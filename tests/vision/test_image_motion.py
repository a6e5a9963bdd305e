"""The static background of a survey's frames (vision.image_motion.static_background)."""

import numpy as np
import pytest

pytest.importorskip("cv2")

from eyefuse.vision.image_motion import foreground_masks, static_background

pytestmark = pytest.mark.scene  # OpenCV comes with the scene extra

TABLE = np.array([150, 140, 120])
PARTS = np.array([[40, 40, 45], [70, 30, 30], [30, 80, 40], [100, 100, 20], [20, 20, 90]])
"""The arm's parts that cover the pixel: shaft, cube, links, each its own colour, all
darker than the table (so the per-channel median falls on one of them)."""


def _frames(covered: int, K: int = 33, noise: float = 2.0, seed: int = 0) -> np.ndarray:
    """(K, 24, 32, 3) frames of a table; a 6x6 patch covered in `covered` of them by the
    arm's parts in turn (different colours), the rest of the image always the table."""
    rng = np.random.default_rng(seed)
    stack = np.broadcast_to(TABLE, (K, 24, 32, 3)).astype(float).copy()
    for k in rng.permutation(K)[:covered]:
        stack[k, 8:14, 10:16] = PARTS[k % len(PARTS)]
    stack += rng.normal(0, noise, stack.shape)
    return np.clip(np.rint(stack), 0, 255).astype(np.uint8)


def test_a_pixel_covered_in_most_frames_by_different_parts_gets_the_recurring_colour():
    stack = _frames(covered=21)  # the tool's start pixel in the survey: 21 of 33
    median = np.median(stack, axis=0)
    # the median is a mix of the parts (a ghost), far from the table
    assert np.abs(median[10, 12] - TABLE).max() > 20
    background = static_background(stack, tolerance=12.0)
    assert np.abs(background[8:14, 10:16] - TABLE).max() <= 3  # the table, within noise
    assert np.abs(background[0, 0] - TABLE).max() <= 3


def test_the_parts_show_as_foreground_where_they_cover_it_and_only_there():
    stack = _frames(covered=21, seed=1)
    masks, _, _ = foreground_masks(stack)
    covered = np.abs(stack[:, 11, 13].astype(int) - TABLE).max(axis=1) > 20
    assert covered.sum() == 21
    np.testing.assert_array_equal(masks[:, 11, 13], covered)
    assert not masks[:, :6, :].any()  # the table elsewhere is background in every frame


def test_a_pixel_covered_by_one_colour_in_most_frames_keeps_it():
    """The mode is what recurs: a part that stays over a pixel in most frames is the
    background there (what is static is not told by the colour, only by recurrence)."""
    stack = _frames(covered=0)
    stack[:20, 8:14, 10:16] = PARTS[0]
    background = static_background(stack, tolerance=12.0)
    assert np.abs(background[10, 12] - PARTS[0]).max() <= 3
