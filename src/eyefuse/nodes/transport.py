"""The transport: Zenoh sessions on explicit endpoints, and a bus of schema messages.

Every node opens one Zenoh session in peer mode with multicast scouting off, so nothing
is sent anywhere but to the endpoints it is given. One node of the rig (the servo, by
default) listens on the rig's endpoint, `tcp/127.0.0.1:7447`; every other node connects
to it and listens on an ephemeral loopback port of its own. Zenoh's gossip (which travels
only over links already open) tells each node the others' endpoints, so camera → servo
traffic goes over a direct link, not through the hub. Endpoints outside loopback are
refused unless the node is told `allow_remote` (`--allow-remote`), and may then use TLS
(`tls/HOST:PORT` endpoints with `TlsFiles`; `docs/nodes.md` says how to make the files).

`Bus` wraps a session with typed publish/subscribe under the rig's key prefix
`eyefuse/<rig>/`: it encodes and decodes `schema` messages, and drops (and counts, and
logs once per key) everything that does not decode, so garbage never reaches a node's logic.

Each message type has its own congestion control (`QOS`): what controls the arm
(halts, commands, heartbeats, the robot's state, triggers, tracked points) blocks rather
than being dropped when a link is congested; camera previews and the live status are
dropped. Halts alone go at real-time priority, ahead of everything; the rest share one
priority, so that a camera never sees a trigger overtake the robot state it names.
Zenoh's default for every put is "drop": a burst of previews then also drops commands
(tests/nodes/test_transport.py shows both).
"""

from __future__ import annotations

import ipaddress
import json
import logging
import re
import threading
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._optional import import_zenoh
from ..errors import ConfigError
from .schema import Message, SchemaError, decode, encode

__all__ = [
    "DEFAULT_ENDPOINT",
    "Bus",
    "Network",
    "TlsFiles",
    "open_session",
]

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
"""The endpoint the rig's hub listens on unless told otherwise."""

QOS: dict[str, tuple[str, str]] = {
    "halt": ("REAL_TIME", "BLOCK"),
    "command": ("DATA", "BLOCK"),
    "heartbeat": ("DATA", "BLOCK"),
    "robot_state": ("DATA", "BLOCK"),
    "operator": ("DATA", "BLOCK"),
    "trigger": ("DATA", "BLOCK"),
    "points": ("DATA", "BLOCK"),
    "target_mark": ("DATA", "BLOCK"),
    "frame": ("DATA", "BLOCK"),
    "servo_status": ("DATA", "DROP"),
    "image": ("DATA", "DROP"),
}
"""Zenoh priority and congestion control (names in `zenoh.Priority`,
`zenoh.CongestionControl`) by message tag; a type not listed gets Zenoh's defaults."""

_ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/(\[[0-9a-fA-F:]+\]|[^:/\[\]]+):(\d{1,5})$")
_RIG = re.compile(r"^[A-Za-z0-9_-]{1,64}$")


@dataclass(frozen=True)
class TlsFiles:
    """The PEM files of a TLS link (Zenoh's `transport/link/tls` settings).

    Attributes:
        root_ca: the certificate authority that signed every node's certificate.
        certificate: this node's certificate.
        private_key: this node's private key.
        mutual: require a certificate from the other side too (mTLS).
    """

    root_ca: Path
    certificate: Path
    private_key: Path
    mutual: bool = True

    def __post_init__(self) -> None:
        for name in ("root_ca", "certificate", "private_key"):
            path = Path(getattr(self, name))
            if not path.is_file():
                raise ConfigError(f"tls.{name}", str(path), "an existing PEM file")


@dataclass(frozen=True)
class Network:
    """Where a node's session listens and connects, and the rig it belongs to.

    Attributes:
        rig: the rig's name: every key is under `eyefuse/<rig>/`.
        listen: endpoints to listen on, e.g. "tcp/127.0.0.1:7447".
        connect: endpoints to connect to (the hub's).
        allow_remote: accept endpoints outside loopback (the node is exposed).
        tls: the TLS files for `tls/` endpoints (None: no TLS).
    """

    rig: str = "rig"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    allow_remote: bool = False
    tls: TlsFiles | None = None

    def __post_init__(self) -> None:
        if not _RIG.match(self.rig):
            raise ConfigError("rig", self.rig, "1-64 letters, digits, '_' or '-'")
        for kind in ("listen", "connect"):
            for endpoint in getattr(self, kind):
                self._check(kind, endpoint)

    def _check(self, kind: str, endpoint: str) -> None:
        match = _ENDPOINT.match(endpoint)
        allowed = "PROTO/HOST:PORT with PROTO tcp, tls, udp or quic, e.g. tcp/127.0.0.1:7447"
        if match is None or not 0 <= int(match.group(3)) <= 65535:
            raise ConfigError(kind, endpoint, allowed)
        host = match.group(2).strip("[]")
        if not self.allow_remote and not _is_loopback(host):
            raise ConfigError(
                kind,
                endpoint,
                "a loopback address (127.0.0.1, ::1, localhost) unless "
                "the node is started with --allow-remote",
            )
        if match.group(1) == "tls" and self.tls is None:
            raise ConfigError(kind, endpoint, "a tls/ endpoint needs the TLS files (--tls-*)")

    @property
    def prefix(self) -> str:
        """The rig's key prefix, `eyefuse/<rig>`."""
        return f"eyefuse/{self.rig}"

    def key(self, *parts: str) -> str:
        """The key `eyefuse/<rig>/<parts...>`."""
        return "/".join((self.prefix, *parts))

    def hub(self) -> Network:
        """This network as the rig's hub: listening on its connect endpoints instead."""
        return Network(self.rig, self.connect, (), self.allow_remote, self.tls)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _zenoh_config(network: Network) -> Any:
    zenoh = import_zenoh()
    config = zenoh.Config()
    listen = list(network.listen)
    if not listen:  # an ephemeral port, so that gossip can give the others a direct link
        listen = ["tcp/127.0.0.1:0"] if not network.allow_remote else ["tcp/0.0.0.0:0"]
    settings: dict[str, Any] = {
        "mode": "peer",
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": True,
        "listen/endpoints": listen,
        "connect/endpoints": list(network.connect),
    }
    if network.tls is not None:
        tls = network.tls
        settings |= {
            "transport/link/tls/root_ca_certificate": str(tls.root_ca),
            "transport/link/tls/listen_certificate": str(tls.certificate),
            "transport/link/tls/listen_private_key": str(tls.private_key),
            "transport/link/tls/connect_certificate": str(tls.certificate),
            "transport/link/tls/connect_private_key": str(tls.private_key),
            "transport/link/tls/enable_mtls": tls.mutual,
        }
    for path, value in settings.items():
        config.insert_json5(path, json.dumps(value))
    return config


def open_session(network: Network) -> Any:
    """A Zenoh session on `network`'s endpoints (peer mode, no multicast scouting).

    Raises:
        ConfigError: zenoh refused the endpoints (e.g. a port in use).
    """
    zenoh = import_zenoh()
    try:
        return zenoh.open(_zenoh_config(network))
    except zenoh.ZError as error:
        raise ConfigError(
            "listen", list(network.listen), f"endpoints zenoh can open ({error})"
        ) from None


@dataclass
class _Stats:
    sent: Counter[str] = field(default_factory=Counter)
    received: Counter[str] = field(default_factory=Counter)
    refused: Counter[str] = field(default_factory=Counter)


class Bus:
    """Typed publish/subscribe of schema messages under one rig's prefix.

    Use as a context manager; `close` undeclares everything and closes the session.

    Args:
        network: endpoints and rig.
        session: an open Zenoh session to use (None: open one on `network`).
    """

    def __init__(self, network: Network, session: Any | None = None) -> None:
        self.network = network
        self.session = session if session is not None else open_session(network)
        self._own_session = session is None
        self._publishers: dict[str, Any] = {}
        self._subscribers: list[Any] = []
        self._lock = threading.Lock()
        self.stats = _Stats()
        """Messages sent, received and refused (undecodable), per key."""

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Undeclare every publisher and subscriber; close the session if it is ours."""
        with self._lock:
            for entity in [*self._subscribers, *self._publishers.values()]:
                try:
                    entity.undeclare()
                except Exception:  # closing must not fail halfway
                    log.debug("undeclare failed", exc_info=True)
            self._subscribers.clear()
            self._publishers.clear()
        if self._own_session:
            self.session.close()

    def publish(self, key: str, message: Message) -> None:
        """Send `message` on `eyefuse/<rig>/<key>`, with its type's `QOS` (the first
        message on a key sets the key's)."""
        self.publish_bytes(key, encode(message), QOS.get(str(type(message).__struct_config__.tag)))

    def publish_bytes(self, key: str, data: bytes, qos: tuple[str, str] | None = None) -> None:
        """Send raw bytes on `eyefuse/<rig>/<key>` (tests send garbage this way).

        Args:
            key: the key below the rig's prefix.
            data: the payload.
            qos: (priority, congestion control) of the key's publisher if this is its first
                message (None: Zenoh's defaults).
        """
        with self._lock:
            publisher = self._publishers.get(key)
            if publisher is None:
                options: dict[str, Any] = {}
                if qos is not None:
                    zenoh = import_zenoh()
                    options = {
                        "priority": getattr(zenoh.Priority, qos[0]),
                        "congestion_control": getattr(zenoh.CongestionControl, qos[1]),
                    }
                publisher = self.session.declare_publisher(self.network.key(key), **options)
                self._publishers[key] = publisher
        publisher.put(data)
        self.stats.sent[key] += 1

    def subscribe(self, key: str, callback: Callable[[str, Message], None]) -> None:
        """Call `callback(key, message)` for every message on `eyefuse/<rig>/<key>`.

        `key` may hold Zenoh wildcards (`camera/*/points`, `**`). The callback runs on
        Zenoh's thread: keep it short (put the message in a queue). Undecodable messages
        never reach it: they are counted in `stats.refused` and logged once per key.
        """
        prefix = self.network.prefix + "/"

        def on_sample(sample: Any) -> None:
            full = str(sample.key_expr)
            short = full[len(prefix) :] if full.startswith(prefix) else full
            try:
                message = decode(sample.payload.to_bytes())
            except SchemaError as error:
                self.stats.refused[short] += 1
                if self.stats.refused[short] == 1:
                    log.warning("refused a message on %s: %s", full, error)
                return
            self.stats.received[short] += 1
            try:
                callback(short, message)
            except Exception:  # a node's bug must not kill Zenoh's thread silently
                log.exception("handling a message on %s failed", full)

        subscriber = self.session.declare_subscriber(self.network.key(key), on_sample)
        with self._lock:
            self._subscribers.append(subscriber)
