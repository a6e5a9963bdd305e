"""The colour channels learnt for a tool found by its motion (vision.learnt)."""

import numpy as np
import pytest

pytest.importorskip("cv2")

import cv2

from eyefuse.vision.centres import ball_centre
from eyefuse.vision.learnt import LearntColour, learn_colour

pytestmark = pytest.mark.scene  # OpenCV comes with the scene extra

SUPER = 8
SHAPE = (96, 128)
RADIUS = 6.6


def _scene(centre=None, blur=1.0, noise=2.0, seed=0):
    """An RGB image of a grey table (left) and wood (right) and, at `centre`, an orange
    ball lit from above: its top bright (red saturated), its lower edge darker."""
    h, w = SHAPE
    v, u = np.mgrid[0 : h * SUPER, 0 : w * SUPER]
    u = (u + 0.5) / SUPER - 0.5
    v = (v + 0.5) / SUPER - 0.5
    image = np.where((u < 64)[..., None], [170.0, 168, 160], [130.0, 90, 55])
    if centre is not None:
        du, dv = u - centre[0], v - centre[1]
        disc = du**2 + dv**2 <= RADIUS**2
        shade = 1.0 - 0.35 * np.clip(dv / RADIUS, -1, 1)  # 1.35 at the top, 0.65 below
        ball = np.clip(shade[..., None] * [230.0, 105, 12], 0, 255)
        image = np.where(disc[..., None], ball, image)
    image = image.reshape(h, SUPER, w, SUPER, 3).mean(axis=(1, 3))
    image = cv2.GaussianBlur(image, (0, 0), blur)
    image = image + np.random.default_rng(seed).normal(0, noise, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def test_the_outline_channel_does_not_see_the_balls_shading():
    rng = np.random.default_rng(4)
    centres = np.column_stack([rng.uniform(20, 108, 12), rng.uniform(20, 76, 12)])
    images = [_scene(c, seed=k) for k, c in enumerate(centres)]
    colour = learn_colour(images, centres, np.full(len(centres), RADIUS), None)
    assert colour.outline_weights is not None
    tracking = LearntColour(colour.name, colour.weights, colour.threshold, colour.offset)
    back = _scene(None, seed=99)
    errors = {"outline": [], "tracking": []}
    for k, c in enumerate(rng.uniform([24, 24], [104, 72], (10, 2))):
        image = _scene(c, seed=100 + k)
        for name, col in (("outline", colour), ("tracking", tracking)):
            fit = ball_centre(image, col, c + rng.uniform(-1, 1, 2), 6.0, back)
            assert not isinstance(fit, str) and fit.coverage
            errors[name].append(fit.centre_px - c)
    outline, track = np.array(errors["outline"]), np.array(errors["tracking"])
    # the shading pulls the tracking channel's outline up (v < 0): measured -0.55 px
    # mean in v, the outline channel's -0.39 (this ball's red saturates on its upper
    # half only, so no one linear channel cancels all of its shading; in the scene's
    # survey frames, seed 2: -0.22 and -0.03 in the sharp cameras)
    assert track[:, 1].mean() < -0.4
    assert abs(outline[:, 1].mean()) < 0.8 * abs(track[:, 1].mean())
    assert np.linalg.norm(outline, axis=1).mean() < 0.8 * np.linalg.norm(track, axis=1).mean()
    # the tracking channel itself is what it was: the ball bright, the scene dark
    assert colour.feature(images[0]).max() > 150 and np.median(colour.feature(back)) == 0
