"""The transport: endpoint checks and a bus round trip on loopback."""

from __future__ import annotations

import socket
import threading
import time

import pytest

pytest.importorskip("zenoh")

from eyefuse.errors import ConfigError
from eyefuse.nodes.schema import Points, TrackedPoint, encode
from eyefuse.nodes.transport import Bus, Network


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    "endpoint", ["tcp/10.0.0.5:7447", "tcp/0.0.0.0:7447", "tcp/example.com:7447"]
)
def test_remote_endpoints_need_allow_remote(endpoint: str) -> None:
    with pytest.raises(ConfigError, match="allow-remote"):
        Network(listen=(endpoint,))
    Network(listen=(endpoint,), allow_remote=True)  # told otherwise: accepted


@pytest.mark.parametrize("endpoint", ["127.0.0.1:7447", "tcp/127.0.0.1", "ftp/127.0.0.1:1"])
def test_malformed_endpoints_are_refused(endpoint: str) -> None:
    with pytest.raises(ConfigError, match="PROTO/HOST:PORT"):
        Network(connect=(endpoint,))


def test_rig_names_are_checked() -> None:
    with pytest.raises(ConfigError, match="rig"):
        Network(rig="a/b")


def test_two_leaves_talk_through_the_hub_and_garbage_is_counted() -> None:
    hub_endpoint = f"tcp/127.0.0.1:{free_port()}"
    net = Network("t", (), (hub_endpoint,))
    got: list[Points] = []
    arrived = threading.Event()

    def on_points(key: str, message: object) -> None:
        assert key == "camera/a/points"
        got.append(message)  # type: ignore[arg-type]
        arrived.set()

    with Bus(net.hub()), Bus(net) as sender, Bus(net) as receiver:
        receiver.subscribe("camera/*/points", on_points)
        deadline = time.monotonic() + 10.0
        message = Points(
            camera="a",
            seq=0,
            capture_ns=1,
            trigger=-1,
            points=(TrackedPoint("tool", 1.0, 2.0, True, 0.5),),
        )
        while not arrived.is_set() and time.monotonic() < deadline:  # until the links are up
            sender.publish_bytes("camera/a/points", b"not a message")
            sender.publish("camera/a/points", message)
            arrived.wait(0.2)
        assert got and encode(got[0]) == encode(message)
        # the link is up now: garbage sent on it is refused and counted, never delivered
        while not receiver.stats.refused["camera/a/points"] and time.monotonic() < deadline:
            sender.publish_bytes("camera/a/points", b"not a message")
            time.sleep(0.05)
        assert receiver.stats.refused["camera/a/points"] >= 1
        assert all(isinstance(m, Points) for m in got)


def test_commands_are_not_dropped_when_previews_congest_the_link() -> None:
    """A burst of camera previews to a slow subscriber congests the link: previews are
    dropped (their QoS), commands never are (they block). With Zenoh's defaults for both,
    about two commands in three were lost in this burst (67 of 200 arrived, 2026-12-23)."""
    from eyefuse.nodes.schema import Command, Image

    net = Network("qos", (), (f"tcp/127.0.0.1:{free_port()}",))
    got = {"Image": 0, "Command": 0}

    def on_message(key: str, message: object) -> None:
        got[type(message).__name__] += 1
        if isinstance(message, Image):
            time.sleep(0.002)  # a subscriber slower than the burst

    def command(seq: int) -> Command:
        return Command(seq=seq, servo="s", deadline_ns=0, delta_mm=(0.0, 0.0, 0.0))

    with Bus(net.hub()) as sender, Bus(net) as receiver:
        receiver.subscribe("**", on_message)
        deadline = time.monotonic() + 10.0
        while not got["Command"] and time.monotonic() < deadline:  # until the link is up
            sender.publish("robot/command", command(-1))
            time.sleep(0.1)
        got["Command"] = 0
        jpeg, sent = b"\xff" * 200_000, 0
        for i in range(1500):
            sender.publish("camera/a/image", Image(camera="a", seq=i, capture_ns=i, jpeg=jpeg))
            if i % 10 == 0:
                sender.publish("robot/command", command(i))
                sent += 1
        while got["Command"] < sent and time.monotonic() < deadline + 20:
            time.sleep(0.05)
        assert got["Image"] < 1500  # the link was congested: previews were dropped
        assert got["Command"] == sent
