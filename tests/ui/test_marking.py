"""One-view marking without a browser: the survey's models and the cameras' images (as the
page has them, JPEG) turn a click in one view into points in the others, or reasons."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("cv2")

import cv2

from eyefuse.nodes.schema import Image, ServoStatus, SurveyCamera, SurveyStatus
from eyefuse.nodes.survey import model_of
from eyefuse.ui.marking import EpipolarSuggester
from eyefuse.ui.view import RigView

from .fake_bus import FakeBus

NAMES = ("cam0", "cam1", "cam2")
W, H, F = 640, 480, 700.0
TARGET_MM = np.array([20.0, -10.0, 0.0])
"""The target, in the survey's frame (relative to the tool's start), mm."""


def _camera(azimuth_deg: float, elevation_deg: float, distance_mm: float = 900.0) -> np.ndarray:
    """(3, 4) P of a pinhole looking at the origin, px."""
    a, e = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    centre = distance_mm * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]])
    return K @ np.hstack([R, (-R @ centre)[:, None]])


P = [_camera(0, 40), _camera(70, 35), _camera(-60, 50)]


def _project(Pj: np.ndarray, X: np.ndarray) -> np.ndarray:
    x = Pj @ np.append(X, 1.0)
    return x[:2] / x[2]


def _jpeg(Pj: np.ndarray) -> bytes:
    """A grey floor with a textured pattern and the green annulus at the target."""
    rng = np.random.default_rng(0)
    image = np.full((H, W, 3), 110, np.uint8)
    image += rng.integers(0, 20, (H, W, 1), dtype=np.uint8)
    u, v = _project(Pj, TARGET_MM)
    depth = (Pj @ np.append(TARGET_MM, 1.0))[2] / np.linalg.norm(Pj[2, :3])
    radius = F * 12.0 / depth  # a 12 mm annulus
    centre = (round(u * 16), round(v * 16))
    cv2.circle(image, centre, round(radius * 16), (30, 200, 40), -1, cv2.LINE_AA, 4)
    cv2.circle(image, centre, round(radius * 0.45 * 16), (40, 40, 40), -1, cv2.LINE_AA, 4)
    ok, data = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 80])
    assert ok
    return bytes(data)


def _survey(settled_ns: int, calibrated: tuple[bool, ...] = (True, True, True)) -> SurveyStatus:
    cams = tuple(
        SurveyCamera(n, 33, 0.3, P=tuple(Pj.ravel()), scale_px=F)
        if ok
        else SurveyCamera(n, 2, float("nan"), "not calibrated: 2 points")
        for n, Pj, ok in zip(NAMES, P, calibrated, strict=True)
    )
    return SurveyStatus(
        servo="s", seq=1, stamp_ns=settled_ns, stage="done", steps=33, step=33,
        cameras=cams, settled_ns=settled_ns,
    )  # fmt: skip


def _view(images_at_ns: int) -> tuple[FakeBus, RigView]:
    bus = FakeBus()
    view = RigView(bus, NAMES)
    bus.deliver(
        "servo/status", ServoStatus(servo="s", seq=1, stamp_ns=1, phase="waiting", cameras=NAMES)
    )
    for j, (name, Pj) in enumerate(zip(NAMES, P, strict=True)):
        bus.deliver(
            f"camera/{name}/image",
            Image(camera=name, seq=j, capture_ns=images_at_ns, jpeg=_jpeg(Pj)),
        )
    return bus, view


def test_a_click_in_one_view_is_found_in_the_others() -> None:
    now = time.time_ns()
    bus, view = _view(now)
    bus.deliver("servo/survey", _survey(now - 1))
    click = _project(P[0], TARGET_MM)
    found = EpipolarSuggester(view).suggest("cam0", (float(click[0]), float(click[1])))
    assert set(found) == {"cam1", "cam2"}
    for j, name in ((1, "cam1"), (2, "cam2")):
        s = found[name]
        assert s.reason == "" and s.point_px is not None, s
        assert np.hypot(*(np.subtract(s.point_px, _project(P[j], TARGET_MM)))) < 1.5
        a, b, c = s.line  # the true projection lies on the line (no distortion here)
        u, v = _project(P[j], TARGET_MM)
        assert abs(a * u + b * v + c) < 1e-6
        assert len(s.curve_px) > 2


def test_without_a_usable_survey_each_camera_says_why() -> None:
    now = time.time_ns()
    bus, view = _view(now)
    click = tuple(float(x) for x in _project(P[0], TARGET_MM))
    suggester = EpipolarSuggester(view)
    found = suggester.suggest("cam0", click)  # no survey heard
    assert {s.reason for s in found.values()} == {
        "no survey: this servo makes none (started without --survey-mm)"
    }
    assert all(s.point_px is None for s in found.values())
    available = SurveyStatus(servo="s", seq=1, stamp_ns=now, stage="available", steps=33)
    bus.deliver("servo/survey", available)
    assert "SURVEY" in suggester.suggest("cam0", click)["cam1"].reason
    # cam2 not calibrated: cam1 still gets its point, cam2 the calibration's reason
    bus.deliver("servo/survey", msgspec_replace(_survey(now - 1, (True, True, False)), seq=2))
    found = suggester.suggest("cam0", click)
    assert found["cam2"].reason == "not calibrated: 2 points" and found["cam2"].point_px is None
    assert found["cam1"].point_px is not None
    # the clicked camera not calibrated: nothing to carry over
    found = suggester.suggest("cam2", tuple(float(x) for x in _project(P[2], TARGET_MM)))
    assert all("the clicked camera cam2 is not calibrated" in s.reason for s in found.values())
    # images from before the survey ended show another pose: refused
    bus.deliver("servo/survey", msgspec_replace(_survey(now + 10**9), seq=3))
    found = suggester.suggest("cam0", click)
    assert all("since the survey ended" in s.reason for s in found.values())


def test_a_published_calibration_round_trips_and_a_broken_one_is_no_model() -> None:
    cam = _survey(0).cameras[1]
    model = model_of(cam)
    assert model is not None
    np.testing.assert_allclose(model.project(TARGET_MM), _project(P[1], TARGET_MM), atol=1e-9)
    assert model_of(SurveyCamera("x", P=(float("nan"),) * 12)) is None
    assert model_of(SurveyCamera("x", P=(1.0,) * 5)) is None
    assert model_of(_survey(0, (False, True, True)).cameras[0]) is None


def msgspec_replace(message: SurveyStatus, **fields: object) -> SurveyStatus:
    import msgspec

    return msgspec.structs.replace(message, **fields)
