"""A `Bus` stand-in for the page's unit tests: records what is published, delivers by hand."""

from __future__ import annotations

import fnmatch
from collections.abc import Callable
from typing import Any

from eyefuse.nodes.schema import Message, decode, encode
from eyefuse.nodes.transport import Network


class FakeBus:
    """Subscriptions by key pattern (`*` one level); `publish` records the message."""

    def __init__(self, rig: str = "test") -> None:
        self.network = Network(rig)
        self.subscriptions: list[tuple[str, Callable[[str, Message], None]]] = []
        self.sent: list[tuple[str, Message]] = []

    def subscribe(self, key: str, callback: Callable[[str, Message], None]) -> None:
        self.subscriptions.append((key, callback))

    def publish(self, key: str, message: Message) -> None:
        self.sent.append((key, decode(encode(message))))  # as the wire would carry it

    def deliver(self, key: str, message: Any) -> None:
        for pattern, callback in self.subscriptions:
            if fnmatch.fnmatchcase(key, pattern) and key.count("/") == pattern.count("/"):
                callback(key, message)
