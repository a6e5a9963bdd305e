"""The page's server without a browser: what it serves, who may act, what it refuses."""

from __future__ import annotations

import json
import math

import pytest

pytest.importorskip("starlette")
pytest.importorskip("httpx")

from starlette.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from eyefuse.errors import ConfigError
from eyefuse.nodes.schema import (
    Halt,
    Image,
    Operator,
    Points,
    RobotState,
    ServoStatus,
    SurveyStatus,
    TrackedPoint,
    new_key,
    sign,
    verify,
)
from eyefuse.ui.app import TOKEN_HEADER, PageSettings, make_app
from eyefuse.ui.control import Control
from eyefuse.ui.server import check_binding, load_token
from eyefuse.ui.view import RigView

from .fake_bus import FakeBus

HOST = {"host": "testserver"}
TOKEN = "a-token-of-some-length-0123456789"


def page(token: str | None = None, key: bytes | None = b"k" * 32):
    bus = FakeBus("cell1")
    view = RigView(bus, ["cam0", "cam1"], image_hz=50.0, key=key)  # as `eyefuse ui` makes it
    control = Control(bus, key, view)
    client = TestClient(make_app(view, control, PageSettings(token=token, push_s=0.0)))
    return bus, view, client


def test_the_page_and_its_assets_are_served_from_here_only() -> None:
    _, _, client = page()
    html = client.get("/").text
    assert "/static/app.js" in html and "/static/style.css" in html
    for asset in ("/static/app.js", "/static/style.css"):
        assert client.get(asset).status_code == 200
    # nothing is fetched from elsewhere: every src/href is a path of this server
    js = client.get("/static/app.js").text
    for text in (html, js):
        assert "http://" not in text.replace("http://HOST", "") and "https://" not in text
        assert "//cdn" not in text


def test_info_names_the_rig_and_who_may_act() -> None:
    _, _, client = page()
    info = client.get("/api/info").json()
    assert info["rig"] == "cell1" and info["has_key"] and info["authorised"]
    _, _, viewer = page(key=None)
    assert viewer.get("/api/info").json()["has_key"] is False


def test_stop_is_a_signed_halt_to_the_robot_from_this_process() -> None:
    key = new_key()
    bus, _view, client = page(key=key)
    reply = client.post("/api/control", json={"action": "stop"}, headers=HOST)
    assert reply.status_code == 200, reply.text
    ((topic, halt),) = bus.sent
    assert topic == "robot/halt" and isinstance(halt, Halt)
    assert halt.servo == "operator" and verify(halt, key)
    assert halt.stamp_ns == reply.json()["sent_ns"]
    # the robot's "halted" answer is the confirmation; a "ready" state after it a move
    halted = RobotState(
        seq=5, stamp_ns=halt.stamp_ns + 1000, settled_ns=0, position_mm=(1.0, 2.0, 3.0),
        status="halted", reason="halt from 'operator'",
    )  # fmt: skip
    bus.deliver("robot/state", halted)  # unsigned: no confirmation from a forger
    bus.deliver("robot/state", sign(halted, new_key()))
    assert not client.get("/api/state").json()["halt"]["confirmed_ns"]
    bus.deliver("robot/state", sign(halted, key))
    snap = client.get("/api/state").json()
    assert snap["halt"]["confirmed_ns"] == halt.stamp_ns + 1000
    assert snap["halt"]["moves_after"] == 0
    bus.deliver(
        "robot/state",
        sign(RobotState(seq=6, stamp_ns=halt.stamp_ns + 2000, settled_ns=0,
                        position_mm=(1.0, 2.0, 4.0), status="ready"), key),
    )  # fmt: skip
    assert client.get("/api/state").json()["halt"]["moves_after"] == 1


def test_start_carries_the_clicked_marks_signed() -> None:
    key = new_key()
    bus, _, client = page(key=key)
    marks = {"cam0": [100.5, 200.0], "cam1": [3, 4]}
    reply = client.post("/api/control", json={"action": "start", "marks": marks}, headers=HOST)
    assert reply.status_code == 200, reply.text
    ((topic, message),) = bus.sent
    assert topic == "operator/command" and isinstance(message, Operator)
    assert verify(message, key) and message.action == "start"
    assert {(m.camera, m.u, m.v) for m in message.marks} == {
        ("cam0", 100.5, 200.0),
        ("cam1", 3.0, 4.0),
    }


@pytest.mark.parametrize(
    "body, named",
    [
        ({"action": "jump"}, "jump"),
        ({"action": "start", "marks": {"cam0": [1.0]}}, "marks.cam0"),
        (b'{"action": "start", "marks": {"cam0": [1e999, 1.0]}}', "marks.cam0"),
        (b'{"action": "start", "marks": {"cam0": [NaN, 1.0]}}', "marks.cam0"),
        ({"action": "start", "marks": {"cam0": [-1.0, 1.0]}}, "marks.cam0"),
        ({"action": "start", "marks": [1, 2]}, "marks"),
    ],
)
def test_bad_actions_are_refused_naming_the_value(body: dict | bytes, named: str) -> None:
    bus, _, client = page()
    if isinstance(body, bytes):
        reply = client.post("/api/control", content=body, headers=HOST)
    else:
        reply = client.post("/api/control", json=body, headers=HOST)
    assert reply.status_code == 400 and named in reply.json()["error"]
    assert bus.sent == []


def test_not_json_is_refused() -> None:
    _, _, client = page()
    reply = client.post("/api/control", content=b"\xff{", headers=HOST)
    assert reply.status_code == 400 and "JSON" in reply.json()["error"]


def test_with_a_token_actions_need_it_and_viewing_does_not() -> None:
    bus, _, client = page(token=TOKEN)
    assert client.get("/api/state").status_code == 200
    assert client.get("/api/info").json()["authorised"] is False
    refused = client.post("/api/control", json={"action": "stop"}, headers=HOST)
    assert refused.status_code == 403 and "view-only" in refused.json()["error"]
    wrong = client.post(
        "/api/control", json={"action": "stop"}, headers=HOST | {TOKEN_HEADER: TOKEN[:-1] + "x"}
    )
    assert wrong.status_code == 403 and bus.sent == []
    right = client.post(
        "/api/control", json={"action": "stop"}, headers=HOST | {TOKEN_HEADER: TOKEN}
    )
    assert right.status_code == 200 and len(bus.sent) == 1
    assert client.get("/api/info", headers={TOKEN_HEADER: TOKEN}).json()["authorised"]


def test_requests_from_another_site_are_refused() -> None:
    bus, _, client = page()
    reply = client.post(
        "/api/control", json={"action": "stop"}, headers=HOST | {"origin": "http://evil.example"}
    )
    assert reply.status_code == 403 and bus.sent == []
    with (
        pytest.raises(WebSocketDisconnect),
        client.websocket_connect("/ws", headers={"origin": "http://evil.example"}) as ws,
    ):
        ws.receive_text()


def test_without_the_rig_key_the_page_cannot_act_and_says_why() -> None:
    bus, _, client = page(key=None)
    reply = client.post("/api/control", json={"action": "stop"}, headers=HOST)
    assert reply.status_code == 409 and "--key-file" in reply.json()["error"]
    assert bus.sent == []


def test_the_websocket_pushes_the_snapshot_as_the_rig_publishes() -> None:
    bus, _, client = page()
    with client.websocket_connect("/ws", headers={"origin": "http://testserver"}) as ws:
        first = ws.receive_json()
        assert [c["name"] for c in first["cameras"]] == ["cam0", "cam1"]
        status = ServoStatus(servo="s", seq=1, stamp_ns=1, phase="coarse", iteration=3,
                             error_mm=(3.0, 4.0, 0.0), sigma_mm=0.5, cameras=("cam0", "cam1"),
                             weights=(1.0, 0.0), states=("in_use", "unseen"),
                             goal_px=((10.0, 20.0), (math.nan, math.nan)))  # fmt: skip
        bus.deliver("servo/status", sign(status, b"k" * 32))  # the page holds the rig key
        snap = ws.receive_json()
        while snap["servo"] is None:
            snap = ws.receive_json()
    servo = snap["servo"]
    assert servo["phase"] == "coarse" and servo["iteration"] == 3
    assert servo["error_norm_mm"] == pytest.approx(5.0) and servo["sigma_mm"] == 0.5
    cam0, cam1 = snap["cameras"]
    assert cam0["weight"] == 1.0 and cam0["state"] == "in_use" and cam0["goal_px"] == [10, 20]
    assert cam1["state"] == "unseen" and cam1["goal_px"] == [None, None]  # NaN -> null
    assert snap["history"][0]["error_mm"] == pytest.approx(5.0)


def test_images_and_points_reach_the_tile() -> None:
    bus, _view, client = page()
    assert client.get("/api/image/cam0").status_code == 404
    image = Image(camera="cam0", seq=7, capture_ns=1, jpeg=b"\xff\xd8jpeg")
    bus.deliver("camera/cam0/image", image)  # unsigned: not where the operator marks
    bus.deliver("camera/cam0/image", sign(image, new_key()))  # another rig's key
    assert client.get("/api/image/cam0").status_code == 404
    bus.deliver("camera/cam0/image", sign(image, b"k" * 32))
    points = (
        TrackedPoint("tool", 1.0, 2.0, True),
        TrackedPoint("target", math.nan, math.nan, False),
    )
    tracked = Points(
        camera="cam0", seq=8, capture_ns=1, trigger=1, points=points, width=640, height=480
    )
    bus.deliver("camera/cam0/points", tracked)  # unsigned: this page holds the key, not shown
    assert client.get("/api/state").json()["cameras"][0]["points"] == {}
    bus.deliver("camera/cam0/points", sign(tracked, b"k" * 32))
    got = client.get("/api/image/cam0")
    assert got.content == b"\xff\xd8jpeg" and got.headers["x-seq"] == "7"
    cam0 = client.get("/api/state").json()["cameras"][0]
    assert cam0["image_seq"] == 7 and cam0["size"] == [640, 480]
    assert cam0["points"]["tool"] == {"u": 1.0, "v": 2.0, "valid": True}
    assert cam0["points"]["target"]["valid"] is False and cam0["presence"] == "live"
    # a camera named in the key but not in the message is not believed
    misnamed = Image(camera="cam0", seq=9, capture_ns=1, jpeg=b"x")
    bus.deliver("camera/cam1/image", sign(misnamed, b"k" * 32))
    assert client.get("/api/image/cam1").status_code == 404
    _bus, _view, view_only = page(key=None)  # a view-only page shows what the network carries
    _bus.deliver("camera/cam0/image", image)
    assert view_only.get("/api/image/cam0").content == b"\xff\xd8jpeg"


def test_a_page_with_the_key_takes_only_a_signed_survey() -> None:
    bus, view, _client = page()
    done = SurveyStatus(servo="s", seq=1, stamp_ns=1, stage="done", steps=33, step=33)
    bus.deliver("servo/survey", done)  # unsigned: the page suggests nothing from it
    bus.deliver("servo/survey", sign(done, new_key()))  # another rig's key
    assert view.survey is None
    bus.deliver("servo/survey", sign(done, b"k" * 32))
    assert view.survey is not None and view.survey.stage == "done"
    bus, view, _client = page(key=None)  # a view-only page shows what the network carries
    bus.deliver("servo/survey", done)
    assert view.survey is not None


def test_a_page_with_the_key_shows_only_a_signed_status() -> None:
    bus, view, _client = page()
    done = ServoStatus(servo="s", seq=1, stamp_ns=1, phase="done", message="inserted")
    bus.deliver("servo/status", done)  # unsigned: a forged "done" is not shown
    bus.deliver("servo/status", sign(done, new_key()))  # another rig's key
    assert view.snapshot()["servo"] is None
    bus.deliver("servo/status", sign(done, b"k" * 32))
    assert view.snapshot()["servo"]["phase"] == "done"
    bus, view, _client = page(key=None)  # a view-only page shows what the network carries
    bus.deliver("servo/status", done)
    assert view.snapshot()["servo"]["phase"] == "done"


def test_a_silent_camera_is_lost_while_another_speaks() -> None:
    bus, view, _ = page()
    view.lost_s = 0.05
    points = sign(Points(camera="cam0", seq=1, capture_ns=1, trigger=-1, points=()), b"k" * 32)
    bus.deliver("camera/cam0/points", points)
    bus.deliver(
        "camera/cam1/points",
        sign(Points(camera="cam1", seq=1, capture_ns=1, trigger=-1, points=()), b"k" * 32),
    )
    import time

    time.sleep(0.08)
    bus.deliver(
        "camera/cam0/points",
        sign(Points(camera="cam0", seq=2, capture_ns=2, trigger=-1, points=()), b"k" * 32),
    )
    presence = {c["name"]: c["presence"] for c in view.snapshot()["cameras"]}
    assert presence == {"cam0": "live", "cam1": "lost"}
    time.sleep(0.08)
    assert {c["presence"] for c in view.snapshot()["cameras"]} == {"quiet"}


def test_serving_outside_loopback_needs_a_token(tmp_path, monkeypatch) -> None:
    monkeypatch.delenv("EYEFUSE_UI_TOKEN", raising=False)
    check_binding("127.0.0.1", None)
    check_binding("::1", None)
    for host in ("0.0.0.0", "192.168.10.10"):
        with pytest.raises(ConfigError, match="--host"):
            check_binding(host, None)
        check_binding(host, TOKEN)
    assert load_token(None) is None
    short = tmp_path / "short"
    short.write_text("abc")
    with pytest.raises(ConfigError, match="--token-file"):
        load_token(short)
    good = tmp_path / "good"
    good.write_text(TOKEN + "\n")
    assert load_token(good) == TOKEN
    monkeypatch.setenv("EYEFUSE_UI_TOKEN", TOKEN)
    assert load_token(None) == TOKEN


def test_stop_on_the_websocket_needs_the_token_too() -> None:
    bus, _, client = page(token=TOKEN)
    with client.websocket_connect("/ws", headers={"origin": "http://testserver"}) as ws:
        ws.receive_json()  # the first snapshot
        ws.send_text(json.dumps({"action": "stop"}))
        reply = _reply(ws)
        assert reply["type"] == "error" and "token" in reply["error"] and bus.sent == []
        ws.send_text(json.dumps({"action": "start"}))
        assert _reply(ws)["type"] == "error" and bus.sent == []  # only STOP goes this way
        ws.send_text(json.dumps({"action": "stop", "token": TOKEN}))
        reply = _reply(ws)
    assert reply["type"] == "stopped"
    ((topic, halt),) = bus.sent
    assert topic == "robot/halt" and halt.stamp_ns == reply["sent_ns"]


def _reply(ws) -> dict:
    """The next message that is not a snapshot."""
    while "type" not in (message := ws.receive_json()):
        pass
    return message
