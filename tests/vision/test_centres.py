"""Sub-pixel centre models (vision.centres) on synthetic, anti-aliased ring images."""

import numpy as np
import pytest

pytest.importorskip("cv2")

import cv2

from eyefuse.vision.centres import hole_centre
from eyefuse.vision.detect import detect_mark
from eyefuse.vision.features import GREEN_MARK

pytestmark = pytest.mark.scene  # OpenCV comes with the scene extra

SUPER = 8  # supersampling of the synthetic renders


def _ring(centre, inner, outer, angle_deg, blur=0.0, noise=2.0, seed=0, shape=(120, 160)):
    """An RGB image of a green elliptical ring (semi-axes `inner`, `outer` (a, b) px, turned
    by `angle_deg`) on grey, area-averaged from a supersampled render."""
    h, w = shape
    v, u = np.mgrid[0 : h * SUPER, 0 : w * SUPER]
    u = (u + 0.5) / SUPER - 0.5 - centre[0]  # pixel centres at integers
    v = (v + 0.5) / SUPER - 0.5 - centre[1]
    t = np.deg2rad(angle_deg)
    x, y = np.cos(t) * u + np.sin(t) * v, -np.sin(t) * u + np.cos(t) * v
    r_in = (x / inner[0]) ** 2 + (y / inner[1]) ** 2
    r_out = (x / outer[0]) ** 2 + (y / outer[1]) ** 2
    ring = ((r_in >= 1) & (r_out <= 1)).astype(float)
    hole = (r_in < 1).astype(float)
    cover = ring.reshape(h, SUPER, w, SUPER).mean(axis=(1, 3))
    dark = hole.reshape(h, SUPER, w, SUPER).mean(axis=(1, 3))
    grey, green, black = np.array([170.0, 165, 160]), np.array([40.0, 200, 60]), np.full(3, 25.0)
    image = (1 - cover - dark)[..., None] * grey + cover[..., None] * green
    image += dark[..., None] * black
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur)
    image += np.random.default_rng(seed).normal(0, noise, image.shape)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("blur", [0.0, 1.5])
def test_the_hole_centre_is_sub_pixel_where_the_enclosing_circle_is_not(blur):
    rng = np.random.default_rng(3)
    fit_err, circle_err = [], []
    for k in range(12):
        centre = np.array([80.0, 60.0]) + rng.uniform(-0.5, 0.5, 2)
        squash = rng.uniform(0.55, 0.95)
        angle = rng.uniform(0, 180)
        image = _ring(centre, (8.0, 8.0 * squash), (20.0, 20.0 * squash), angle, blur, seed=k)
        blob = detect_mark(image, GREEN_MARK)
        assert blob is not None
        fit = hole_centre(GREEN_MARK.feature(image), blob.centre_px, max(blob.size_px) / 2)
        assert not isinstance(fit, str), fit
        assert fit.rms < 0.05
        fit_err.append(np.linalg.norm(fit.centre_px - centre))
        circle_err.append(np.linalg.norm(blob.centre_px - centre))
    assert max(fit_err) < 0.1  # measured 0.066 (sharp), 0.064 (blurred); circle 0.33 mean
    assert np.mean(fit_err) < np.mean(circle_err) / 3


def test_a_disc_without_a_hole_or_a_covered_hole_is_refused():
    centre = np.array([80.3, 60.6])
    disc = _ring(centre, (0.01, 0.01), (20.0, 14.0), 10.0)
    blob = detect_mark(disc, GREEN_MARK)
    assert blob is not None
    why = hole_centre(GREEN_MARK.feature(disc), blob.centre_px, max(blob.size_px) / 2)
    assert isinstance(why, str) and "outline" in why
    ring = _ring(centre, (8.0, 5.6), (20.0, 14.0), 10.0)
    covered = ring.copy()
    covered[50:75, 76:100] = (170, 165, 160)  # grey over the hole's right half and the ring
    blob = detect_mark(ring, GREEN_MARK)
    assert blob is not None
    why = hole_centre(GREEN_MARK.feature(covered), blob.centre_px, max(blob.size_px) / 2)
    assert isinstance(why, str) and "outline" in why
