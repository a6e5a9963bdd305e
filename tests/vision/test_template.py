"""Template tracking on synthetic images: sub-pixel accuracy, loss detection, speed."""

import numpy as np
import pytest

pytest.importorskip("cv2")

from eyefuse.vision.detect import detect_mark
from eyefuse.vision.features import ORANGE_MARK
from eyefuse.vision.template import TemplateTracker, TrackerConfig

pytestmark = pytest.mark.scene  # OpenCV comes with the scene extra

ORANGE = np.array([235.0, 105.0, 12.0])
GREY = np.array([180.0, 178.0, 172.0])


def _image(centre, rng, radius=7.0, amplitude=1.0, size=(480, 640)):
    """A grey image with an anti-aliased orange disc at `centre` (u, v), plus noise."""
    h, w = size
    v, u = np.mgrid[0:h, 0:w]
    r = np.hypot(u - centre[0], v - centre[1])
    alpha = amplitude * np.clip(radius + 0.5 - r, 0.0, 1.0)[..., None]
    image = GREY * (1 - alpha) + ORANGE * alpha + rng.normal(0, 2.0, (h, w, 1))
    return np.clip(image, 0, 255).astype(np.uint8)


def _tracker(rng):
    first = _image((300.3, 200.6), rng)
    blob = detect_mark(first, ORANGE_MARK)
    assert blob is not None
    np.testing.assert_allclose(blob.centre_px, (300.3, 200.6), atol=0.3)
    return TemplateTracker(first, blob.centre_px, blob.size_px, ORANGE_MARK), blob


def test_sub_pixel_displacements_are_measured(rng):
    tracker, blob = _tracker(rng)
    errors = []
    for du, dv in rng.uniform(-15, 15, (20, 2)):
        truth = np.array([300.3 + du, 200.6 + dv])
        result = tracker.track(_image(truth, rng))
        assert result.valid and result.score > 0.9
        errors.append(result.position_px - blob.centre_px - (truth - (300.3, 200.6)))
    assert np.max(np.abs(errors)) < 0.15


def test_a_large_jump_is_reacquired(rng):
    tracker, blob = _tracker(rng)
    result = tracker.track(_image((420.0, 120.0), rng))
    assert result.valid
    np.testing.assert_allclose(result.position_px - blob.centre_px, (119.7, -80.6), atol=0.2)


@pytest.mark.parametrize("amplitude", [0.0, 0.3])
def test_a_lost_or_faint_mark_is_invalid_and_keeps_the_last_position(rng, amplitude):
    tracker, blob = _tracker(rng)
    result = tracker.track(_image((305.0, 204.0), rng, amplitude=amplitude))
    assert not result.valid
    np.testing.assert_array_equal(result.position_px, blob.centre_px)


def test_tracker_config_is_validated():
    from eyefuse.errors import ConfigError

    with pytest.raises(ConfigError, match="min_score"):
        TrackerConfig(min_score=0.0)
