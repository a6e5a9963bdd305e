"""`eyefuse ui`: the operator's page beside a running rig, and the server under it.

The page's process joins the rig as one more Zenoh node (it connects to the hub, like a
camera node), shows what the rig publishes (`RigView`) and, holding the rig key, sends
the robot its halts and the servo the operator's start and pause (`Control`).

Binding: 127.0.0.1 by default. Any other address (another interface, 0.0.0.0) is refused
unless the page has a token (`--token-file`, or $EYEFUSE_UI_TOKEN): then every control
action must carry it, and a browser without it sees the rig but cannot act. The token
goes to the browser in the address's fragment (`http://HOST:PORT/#token=...`), which
the browser does not send to any server; the page keeps it for the tab's session. The
server speaks plain HTTP: on a network that is not trusted put it behind TLS (a reverse
proxy) or reach it through an SSH tunnel to its loopback port (`docs/ui.md`).
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

from ..errors import ConfigError, EyefuseError

__all__ = ["TOKEN_ENV", "PageServer", "add_arguments", "check_binding", "load_token", "run"]

log = logging.getLogger(__name__)

TOKEN_ENV = "EYEFUSE_UI_TOKEN"
"""The environment variable that may hold the page's token, instead of --token-file."""

DEFAULT_PORT = 8765


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def load_token(path: Path | None) -> str | None:
    """The page's token from `path`, else from $EYEFUSE_UI_TOKEN (None: neither).

    Raises:
        ConfigError: unreadable, or not 16 to 256 printable ASCII characters without spaces.
    """
    if path is not None:
        try:
            text = Path(path).read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError) as error:
            raise ConfigError(
                "--token-file", str(path), f"a readable token file ({error})"
            ) from None
        source = "--token-file"
    else:
        text = os.environ.get(TOKEN_ENV, "").strip()
        source = f"${TOKEN_ENV}"
        if not text:
            return None
    if not (16 <= len(text) <= 256 and text.isascii() and text.isprintable() and " " not in text):
        raise ConfigError(
            source,
            "<hidden>",
            "16 to 256 printable characters without spaces (`eyefuse node key` prints one)",
        )
    return text


def check_binding(host: str, token: str | None) -> None:
    """Refuse to serve outside loopback without a token.

    Raises:
        ConfigError: naming --host.
    """
    if not host:
        raise ConfigError("--host", host, "an address to bind, e.g. 127.0.0.1")
    if not _is_loopback(host) and token is None:
        raise ConfigError(
            "--host",
            host,
            "a loopback address (127.0.0.1, ::1, localhost) unless the page has a token "
            f"(--token-file FILE or ${TOKEN_ENV}): every control action must then carry it",
        )


class PageServer:
    """uvicorn serving `app` on a thread of its own; `start` returns once it listens.

    Args:
        app: the ASGI app.
        host: the address to bind.
        port: the port (0: a free one; `port` holds it after `start`).
    """

    def __init__(self, app: Any, host: str = "127.0.0.1", port: int = DEFAULT_PORT) -> None:
        import uvicorn

        if not 0 <= port <= 65535:
            raise ConfigError("--port", port, "a TCP port in [0, 65535] (0: a free one)")
        self.host, self.port = host, port
        config = uvicorn.Config(app, host=host, port=port, log_level="warning", lifespan="off")
        self.server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self.server.run, name="page", daemon=True)

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self, timeout_s: float = 15.0) -> PageServer:
        """Serve; raise `EyefuseError` if it does not listen within `timeout_s`."""
        self._thread.start()
        end = time.monotonic() + timeout_s
        while not self.server.started:
            if not self._thread.is_alive() or time.monotonic() > end:
                raise EyefuseError(
                    f"the page could not serve on {self.host}:{self.port} (in use? see the log)"
                )
            time.sleep(0.02)
        for server in self.server.servers:
            for sock in server.sockets:
                self.port = int(sock.getsockname()[1])
                break
        return self

    def stop(self, timeout_s: float = 10.0) -> None:
        """Stop serving (open WebSockets are closed) and wait for the thread."""
        self.server.should_exit = True
        self._thread.join(timeout=timeout_s)
        if self._thread.is_alive():
            self.server.force_exit = True
            self._thread.join(timeout=timeout_s)


def add_page_arguments(parser: argparse.ArgumentParser) -> None:
    """Where the page serves (`eyefuse ui` and `eyefuse demo --ui`)."""
    page = parser.add_argument_group("the page")
    page.add_argument("--host", default="127.0.0.1", help="the address to bind (127.0.0.1)")
    page.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"the port (default {DEFAULT_PORT}; 0: free)"
    )
    page.add_argument(
        "--token-file",
        type=Path,
        help=f"the page's token (needed to bind outside loopback); default ${TOKEN_ENV}",
    )
    page.add_argument(
        "--image-hz", type=float, default=5.0, help="images per camera per second at most (5)"
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`eyefuse ui`'s options: the page's and the network's (a node that connects)."""
    from ..nodes.cli import add_network_arguments

    parser.add_argument(
        "--cameras", help="the camera names to show from the start, comma-separated"
    )
    add_page_arguments(parser)
    add_network_arguments(parser)


def _key(path: Path | None) -> bytes | None:
    """The rig key if one is given (file or environment), else None: the page is view-only."""
    from ..nodes.cli import KEY_ENV, load_key

    if path is None and not os.environ.get(KEY_ENV, "").strip():
        return None
    return load_key(path)


def run(args: argparse.Namespace) -> int:
    """Serve the page beside the rig until SIGINT or SIGTERM."""
    from ..nodes.cli import network_from_args
    from ..nodes.transport import Bus
    from .app import PageSettings, make_app
    from .control import Control
    from .marking import EpipolarSuggester
    from .view import RigView

    logging.basicConfig(level=args.log_level, format="%(asctime)s ui %(levelname)s %(message)s")
    token = load_token(args.token_file)
    check_binding(args.host, token)
    key = _key(args.key_file)
    network = network_from_args(args)
    cameras = [c.strip() for c in args.cameras.split(",")] if args.cameras else []
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with Bus(network) as bus:
            view = RigView(bus, cameras, image_hz=args.image_hz, key=key)
            settings = PageSettings(token=token, endpoints=network.connect)
            app = make_app(view, Control(bus, key, view), settings, EpipolarSuggester(view))
            page = PageServer(app, args.host, args.port).start()
            print(
                f"the operator's page of rig '{network.rig}': {page.url}"
                + ("#token=<the token>" if token else "")
                + ("" if key else " (view only: no rig key given)"),
                flush=True,
            )
            try:
                stop.wait()
            finally:
                page.stop()
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    return 0
