"""The MCAP recording: every message on the wire, bit for bit; JSON for the viewers; a file
a crash leaves behind is readable as far as it was flushed."""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path

import pytest

pytest.importorskip("zenoh")
pytest.importorskip("mcap")

from mcap.reader import make_reader

from eyefuse.nodes.record import Recorder, RecordingError, read_recording
from eyefuse.nodes.schema import (
    SCHEMA_VERSION,
    Command,
    Image,
    Points,
    RobotState,
    TrackedPoint,
    encode,
    new_key,
    sign,
)

from .fake_rig import eventually, loopback_rig


def _points(seq: int) -> Points:
    return Points(
        camera="cam0",
        seq=seq,
        capture_ns=1_000 + seq,
        trigger=seq,
        points=(
            TrackedPoint("tool", 0.1 + seq, 1 / 3, True, 0.9),
            TrackedPoint("target", math.nan, math.nan, False),
        ),
    )


def test_every_message_is_recorded_as_it_came_over_the_wire(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent = [
        ("camera/cam0/points", encode(_points(1))),
        ("robot/command", encode(sign(Command(seq=1, servo="s", deadline_ns=5,
                                              delta_mm=(0.1, -2.5, 1e-17)), new_key()))),
        ("robot/state", encode(RobotState(seq=1, stamp_ns=2, settled_ns=3,
                                          position_mm=(1.0, 2.0, 3.0)))),
        ("camera/cam0/points", b"garbage that is not a message"),
    ]  # fmt: skip
    with loopback_rig() as (servo_bus, rig_bus):
        with Recorder(servo_bus, path, {"config": json.dumps({"a": 1})}) as recorder:
            assert recorder.part.exists() and not path.exists()
            for _ in range(100):  # until the link is up and the first message arrives
                rig_bus.publish_bytes("camera/cam0/points", encode(_points(0)))
                if eventually(lambda: recorder.count > 0, 0.1):
                    break
            for key, data in sent:
                rig_bus.publish_bytes(key, data)
            servo_bus.publish_bytes("servo/frame", b"\x80")  # the recorder's own session too
            assert eventually(lambda: recorder.count >= 6)
    assert path.exists() and not recorder.part.exists()
    rec = read_recording(path)
    assert rec.complete
    got = [(m.key, m.data) for m in rec.messages if m.data != encode(_points(0))]
    assert [m for m in got if m[0] != "servo/frame"] == sent  # in the order sent
    assert ("servo/frame", b"\x80") in got
    assert rec.metadata["schema_version"] == str(SCHEMA_VERSION)
    assert rec.setting("config") == {"a": 1}
    with pytest.raises(RecordingError, match="no 'method'"):
        rec.setting("method")
    # the viewers' side: one JSON channel per key with a JSON Schema; NaN written as null
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        json_points = topics["/camera/cam0/points"]
        assert json_points.message_encoding == "json"
        assert summary.schemas[json_points.schema_id].encoding == "jsonschema"
        assert topics["/wire/camera/cam0/points"].message_encoding == "msgpack"
        views = [
            (summary.schemas[c.schema_id], json.loads(m.data))
            for _, c, m in reader.iter_messages()
            if c.message_encoding == "json"
        ]
    shown = [v for _, v in views if v.get("type") == "points" and v["seq"] == 1]
    assert shown[0]["points"][1]["u"] is None and shown[0]["points"][0]["u"] == 1.1
    jsonschema = pytest.importorskip("jsonschema")
    for schema, view in views:  # every JSON view conforms to its channel's schema
        jsonschema.validate(view, json.loads(schema.data))


def test_foxglove_sees_the_previews_as_images_and_the_points_as_annotations(
    tmp_path: Path,
) -> None:
    import base64

    path = tmp_path / "run.mcap"
    jpeg = bytes([0xFF, 0xD8, 0xFF, 0xE0]) + b"preview" + bytes([0xFF, 0xD9])
    image = Image(camera="cam0", seq=3, capture_ns=2_500_000_123, jpeg=jpeg)
    with loopback_rig() as (servo_bus, rig_bus):
        with Recorder(servo_bus, path) as recorder:
            for _ in range(100):  # until the link is up
                rig_bus.publish("camera/cam0/points", _points(1))
                if eventually(lambda: recorder.count > 0, 0.1):
                    break
            rig_bus.publish("camera/cam0/image", image)
            assert eventually(lambda: recorder.count >= 2)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        views = {}
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                views[channel.topic] = (schema, json.loads(message.data))
    schema, shown = views["/camera/cam0/image"]
    assert schema.name == "foxglove.CompressedImage"
    assert base64.b64decode(shown["data"]) == jpeg and shown["format"] == "jpeg"
    assert shown["timestamp"] == {"sec": 2, "nsec": 500_000_123}
    schema, marks = views["/camera/cam0/annotations"]
    assert schema.name == "foxglove.ImageAnnotations"
    assert [t["text"] for t in marks["texts"]] == ["tool"]  # the target was not found
    assert marks["circles"][0]["position"] == {"x": 1.1, "y": 1 / 3}
    jsonschema = pytest.importorskip("jsonschema")
    for schema, view in views.values():
        jsonschema.validate(view, json.loads(schema.data))


def test_a_crash_leaves_a_file_readable_up_to_the_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with loopback_rig() as (servo_bus, _rig_bus):
        recorder = Recorder(servo_bus, path, flush_s=0.05)
        try:
            for seq in range(1, 400):
                servo_bus.publish("camera/cam0/points", _points(seq))
            assert eventually(lambda: recorder.count == 399)
            time.sleep(0.3)  # past flush_s: on disk
            crashed = tmp_path / "crashed.mcap"
            shutil.copy(recorder.part, crashed)  # the file as a crash now would leave it
            cut = tmp_path / "cut.mcap"
            data = crashed.read_bytes()
            cut.write_bytes(data[: len(data) - 7])  # and one cut in the middle of a record
        finally:
            recorder.close()
    for partial in (crashed, cut):
        rec = read_recording(partial)
        assert not rec.complete
        seqs = [m.decode().seq for m in rec.messages]  # type: ignore[union-attr]
        assert seqs == list(range(1, len(seqs) + 1)) and len(seqs) > 300
    assert len(read_recording(crashed).messages) == 399
    assert read_recording(path).complete


def test_what_is_not_a_recording_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    with pytest.raises(RecordingError, match="not an MCAP recording"):
        read_recording(bad)
    with pytest.raises(RecordingError, match="cannot read"):
        read_recording(tmp_path / "missing.mcap")
