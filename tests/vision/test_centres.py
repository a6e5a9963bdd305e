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


def _ball(centre, radius=6.6, blur=1.5, noise=2.0, seed=0, shape=(80, 80), ball=True):
    """An RGB image of an orange ball whose top a grey shaft hides, on a background that
    is light grey above and dark wood below (what a blurred edge mixes in differs round
    the ball), area-averaged from a supersampled render; and the background alone."""
    h, w = shape
    v, u = np.mgrid[0 : h * SUPER, 0 : w * SUPER]
    u = (u + 0.5) / SUPER - 0.5
    v = (v + 0.5) / SUPER - 0.5
    back = np.where((v < centre[1] + 2.0)[..., None], [200.0, 200, 195], [120.0, 85, 50])
    disc = ((u - centre[0]) ** 2 + (v - centre[1]) ** 2 <= radius**2)[..., None]
    shaft = ((np.abs(u - centre[0]) <= 0.4 * radius) & (v <= centre[1] - 0.8 * radius))[..., None]
    scene = np.where(disc, [250.0, 115, 15], back) if ball else back
    scene = np.where(shaft, [150.0, 155, 165], scene) if ball else scene

    def render(x):
        x = x.reshape(h, SUPER, w, SUPER, 3).mean(axis=(1, 3))
        if blur > 0:
            x = cv2.GaussianBlur(x, (0, 0), blur)
        x = x + np.random.default_rng(seed).normal(0, noise, x.shape)
        return np.clip(np.rint(x), 0, 255).astype(np.uint8)

    return render(scene), render(back)


@pytest.mark.parametrize("blur", [0.0, 1.5])
def test_the_ball_centre_with_its_background_is_sub_pixel(blur):
    from eyefuse.vision.centres import ball_centre
    from eyefuse.vision.features import ORANGE_MARK

    rng = np.random.default_rng(5)
    cover, threshold = [], []
    for k in range(10):
        centre = np.array([40.0, 40.0]) + rng.uniform(-0.5, 0.5, 2)
        image, back = _ball(centre, blur=blur, seed=k)
        start = centre + rng.uniform(-2, 2, 2)  # the template's point, a little off
        with_bg = ball_centre(image, ORANGE_MARK, start, 6.0, back)
        without = ball_centre(image, ORANGE_MARK, start, 6.0)
        assert not isinstance(with_bg, str) and not isinstance(without, str)
        assert with_bg.coverage and not without.coverage
        assert abs(with_bg.radius_px - 6.6) < 0.5
        cover.append(np.linalg.norm(with_bg.centre_px - centre))
        threshold.append(np.linalg.norm(without.centre_px - centre))
    # measured: sharp 0.09 max (threshold model 0.19 mean); blurred by 1.5 px 0.25 max,
    # 0.20 mean (the contrast behind the ball changes within the blur's reach of its
    # edge), the threshold model 1.35 mean
    assert max(cover) < (0.1 if blur == 0 else 0.3)
    if blur > 0:  # the threshold moves with what the blur mixes in: grey above, wood below
        assert np.mean(threshold) > 3 * np.mean(cover)


def test_the_ball_centre_is_refused_without_a_ball_and_the_coverage_needs_a_background():
    from eyefuse.vision.centres import ball_centre
    from eyefuse.vision.features import ORANGE_MARK

    image, back = _ball(np.array([40.2, 39.7]))
    why = ball_centre(back, ORANGE_MARK, np.array([40.0, 40.0]), 6.0)
    assert isinstance(why, str) and "outline" in why
    # a "background" that has the ball in it: no ray measures coverage, threshold model
    fit = ball_centre(image, ORANGE_MARK, np.array([40.0, 40.0]), 6.0, image)
    assert not isinstance(fit, str) and not fit.coverage
    assert isinstance(ball_centre(image, ORANGE_MARK, np.array([5.0, 40.0]), 6.0), str)


CYAN = (0.05, 0.75, 0.85)  # the keyed block's cyan disc (scene.keyed)


def _disc(centre, semi, angle_deg, blur=0.0, noise=2.0, seed=0, shape=(80, 100)):
    """An RGB image of a cyan elliptical disc (semi-axes `semi` (a, b) px, turned by
    `angle_deg`) on a grey surface shaded from left to right, area-averaged from a
    supersampled render, with sensor noise of `noise` grey levels (the same in each
    channel, as the scene's)."""
    h, w = shape
    v, u = np.mgrid[0 : h * SUPER, 0 : w * SUPER]
    u = (u + 0.5) / SUPER - 0.5 - centre[0]
    v = (v + 0.5) / SUPER - 0.5 - centre[1]
    t = np.deg2rad(angle_deg)
    x, y = np.cos(t) * u + np.sin(t) * v, -np.sin(t) * u + np.cos(t) * v
    inside = ((x / semi[0]) ** 2 + (y / semi[1]) ** 2 <= 1).astype(float)
    cover = inside.reshape(h, SUPER, w, SUPER).mean(axis=(1, 3))
    shade = np.linspace(0.8, 1.1, w)[None, :, None]
    grey, cyan = np.array([158.0, 153, 148]) * shade, 255 * np.array(CYAN) * shade
    image = (1 - cover)[..., None] * grey + cover[..., None] * cyan
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur)
    image += np.random.default_rng(seed).normal(0, noise, (h, w, 1))
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("blur", [0.0, 1.5])
def test_the_disc_centre_is_sub_pixel(blur):
    from eyefuse.vision.centres import RAYS, disc_centre
    from eyefuse.vision.features import HueMark

    cyan = HueMark.of("cyan", CYAN)
    rng = np.random.default_rng(11)
    err = []
    for k in range(12):
        centre = np.array([50.0, 40.0]) + rng.uniform(-0.5, 0.5, 2)
        semi = (9.0, 9.0 * rng.uniform(0.55, 0.95))  # a 9 px disc seen at a slant
        image = _disc(centre, semi, rng.uniform(0, 180), blur, noise=rng.uniform(1, 4), seed=k)
        blob = detect_mark(image, cyan)
        assert blob is not None
        start = blob.centre_px + rng.uniform(-1.5, 1.5, 2)  # a rough point, as a tracker's
        fit = disc_centre(image, cyan, start, max(blob.size_px) / 2)
        assert not isinstance(fit, str), fit
        assert fit.points >= RAYS - 4
        np.testing.assert_allclose(sorted(fit.axes_px / 2), sorted(semi), atol=0.6)
        err.append(np.linalg.norm(fit.centre_px - centre))
    assert max(err) < 0.1, err  # measured 0.029 max, 0.018 mean sharp; 0.053, 0.043 blurred


def test_a_partly_hidden_disc_is_fitted_without_the_hidden_part_or_refused():
    from eyefuse.scene.keyed_world import _centroid
    from eyefuse.vision.centres import RAYS, disc_centre
    from eyefuse.vision.features import HueMark

    cyan = HueMark.of("cyan", CYAN)
    centre = np.array([50.3, 40.6])
    image = _disc(centre, (9.0, 6.5), 20.0, blur=1.0)
    blob = detect_mark(image, cyan)
    assert blob is not None
    start, radius = blob.centre_px, max(blob.size_px) / 2
    clean = disc_centre(image, cyan, start, radius)
    assert not isinstance(clean, str) and clean.points == RAYS
    v, u = np.mgrid[0 : image.shape[0], 0 : image.shape[1]]
    arm = image.copy()  # a thin grey arm across the disc: the rays along it are cut short
    arm[np.abs((u - 50) * 0.6 - (v - 38)) < 1] = (90, 90, 95)
    fit = disc_centre(arm, cyan, start, radius)
    assert not isinstance(fit, str), fit
    assert fit.points < RAYS - 6  # the cut rays were dropped, not fitted
    assert np.linalg.norm(fit.centre_px - centre) < 0.1  # measured 0.03
    assert np.linalg.norm(_centroid(cyan, arm, start, blob.size_px) - centre) > 0.2  # 0.31
    wide = image.copy()  # a wide arm across the disc's middle: refused
    wide[np.abs((u - 50) * 0.6 - (v - 38)) < 3] = (90, 90, 95)
    assert isinstance(disc_centre(wide, cyan, start, radius), str)
    hidden = image.copy()  # a third of the disc behind something grey: refused
    hidden[:, 53:] = (90, 90, 95)
    why = disc_centre(hidden, cyan, start, radius)
    assert isinstance(why, str) and f"of {RAYS} rays" in why
    gone = np.full_like(image, 120)  # nothing there at all, and at the border: no crash
    assert isinstance(disc_centre(gone, cyan, start, radius), str)
    assert isinstance(disc_centre(image, cyan, np.array([1.0, 1.0]), radius), str)


GREEN = (0.1, 0.75, 0.2)  # the keyed block's frame around the hole (scene.keyed)


def _square_frame(theta, yaw, roll, offset, blur=0.0, noise=2.0, seed=0, shape=(110, 130)):
    """An RGB image of the keyed block's green square frame (9-22 mm from the centre, a
    dark 7.5 mm hole in it) seen by a 1515 px pinhole 1.5 m away, the plane tilted by
    `theta` degrees, area-averaged from a supersampled render; and the true image of
    the square's centre."""
    from scipy.spatial.transform import Rotation

    h, w = shape
    f, d = 1515.0, 1500.0
    turn = Rotation.from_euler("zxz", [roll, theta, yaw], degrees=True).as_matrix()
    K = np.array([[f, 0, w / 2 + offset[0]], [0, f, h / 2 + offset[1]], [0, 0, 1]])
    H = K @ np.column_stack([turn[:, 0], turn[:, 1], [0, 0, d]])  # plane (x, y, 1) -> image
    v, u = np.mgrid[0 : h * SUPER, 0 : w * SUPER]
    q = np.linalg.inv(H) @ np.stack(
        [((u + 0.5) / SUPER - 0.5).ravel(), ((v + 0.5) / SUPER - 0.5).ravel(), np.ones(u.size)]
    )
    x, y = (q[:2] / q[2]).reshape(2, h * SUPER, w * SUPER)
    m = np.maximum(np.abs(x), np.abs(y))

    def cover(a):
        return a.astype(float).reshape(h, SUPER, w, SUPER).mean(axis=(1, 3))[..., None]

    frame, hole = cover((m >= 9) & (m <= 22)), cover(m < 7.5)
    grey, green, dark = np.array([158.0, 153, 148]), 255 * np.array(GREEN), np.full(3, 25.0)
    image = (1 - frame - hole) * grey + frame * green + hole * dark
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur)
    image += np.random.default_rng(seed).normal(0, noise, (h, w, 1))
    c = H @ [0.0, 0.0, 1.0]
    return np.clip(np.rint(image), 0, 255).astype(np.uint8), c[:2] / c[2]


@pytest.mark.parametrize("blur", [0.0, 1.5])
def test_the_square_centre_is_where_the_diagonals_cross_in_perspective(blur):
    from eyefuse.scene.keyed_world import _centroid
    from eyefuse.vision.centres import square_centre
    from eyefuse.vision.features import HueMark

    green = HueMark.of("green", GREEN)
    rng = np.random.default_rng(1)
    err, centroid = [], []
    for k in range(12):
        angles = rng.uniform(30, 55), rng.uniform(0, 90), rng.uniform(-180, 180)
        image, true = _square_frame(*angles, rng.uniform(-3, 3, 2), blur, rng.uniform(1, 4), k)
        blob = detect_mark(image, green)
        assert blob is not None
        fit = square_centre(image, green, blob.centre_px, blob.size_px.astype(float))
        assert not isinstance(fit, str), fit
        err.append(np.linalg.norm(fit.centre_px - true))
        centroid.append(
            np.linalg.norm(_centroid(green, image, blob.centre_px, blob.size_px) - true)
        )
    # measured: 0.025 mean (0.093 at most) sharp, 0.050 (0.109) blurred; the feature
    # centroid 0.245 and 0.234 mean (the perspective of a 22 mm square)
    assert np.mean(err) < 0.07 and max(err) < 0.15
    assert np.mean(centroid) > 4 * np.mean(err)
    image, _ = _square_frame(40.0, 20.0, 10.0, (0.0, 0.0))
    blob = detect_mark(image, green)
    assert blob is not None
    hidden = image.copy()  # half of it behind something grey: refused, not fitted
    hidden[:, 65:] = (90, 90, 95)
    why = square_centre(hidden, green, blob.centre_px, blob.size_px.astype(float))
    assert isinstance(why, str)
