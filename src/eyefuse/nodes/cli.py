"""`eyefuse node KIND`: the command line every node shares (network, key, logging).

Each node kind is a module with `add_arguments(parser)` and `run(args) -> int`; this
module adds the options every node takes and builds the `Network` and the rig key.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from .transport import DEFAULT_ENDPOINT, Network, TlsFiles

__all__ = [
    "KEY_ENV",
    "NODES",
    "add_parser",
    "load_key",
    "network_from_args",
    "numbers",
    "run",
]

KEY_ENV = "EYEFUSE_RIG_KEY"
"""The environment variable that may hold the rig key (hex), instead of --key-file."""

NODES: dict[str, tuple[str, str]] = {
    "camera": ("camera", "one camera: capture frames, track the marks, publish points"),
    "robot": ("robot", "execute the paired servo's signed moves on an arm, within limits"),
    "servo": ("servo", "the fusing servo (the hub): the procedure over the rig, summary.json"),
}
"""Node kind -> (module in eyefuse.nodes, one-line help)."""


def numbers(count: int, what: str) -> Callable[[str], tuple[float, ...]]:
    """An argparse type: `count` finite comma-separated numbers, e.g. "X,Y,Z".

    Args:
        count: how many.
        what: what they are, for the error ("X,Y,Z in mm").
    """

    def parse(text: str) -> tuple[float, ...]:
        try:
            values = tuple(float(x) for x in text.split(","))
        except ValueError:
            values = ()
        if len(values) != count or not all(math.isfinite(x) for x in values):
            raise argparse.ArgumentTypeError(f"{text!r} is not allowed: {what}")
        return values

    return parse


def _module(kind: str) -> Any:
    return importlib.import_module(f"{__package__}.{NODES[kind][0]}")


def add_network_arguments(parser: argparse.ArgumentParser, hub: bool = False) -> None:
    """The options every node takes: rig, endpoints, TLS, key, log level."""
    net = parser.add_argument_group("network")
    net.add_argument("--rig", default="rig", help="the rig's name (key prefix eyefuse/RIG/)")
    net.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="listen on ENDPOINT (repeatable)"
        + (
            f"; default {DEFAULT_ENDPOINT}: this node is the hub"
            if hub
            else "; default an ephemeral loopback port"
        ),
    )
    net.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="connect to ENDPOINT (repeatable)"
        + ("; default none" if hub else f"; default {DEFAULT_ENDPOINT} (the hub)"),
    )
    net.add_argument(
        "--allow-remote",
        action="store_true",
        help="accept endpoints outside loopback (exposes the node: use TLS, docs/nodes.md)",
    )
    net.add_argument("--tls-ca", type=Path, help="TLS: the CA certificate (PEM)")
    net.add_argument("--tls-cert", type=Path, help="TLS: this node's certificate (PEM)")
    net.add_argument("--tls-key", type=Path, help="TLS: this node's private key (PEM)")
    net.add_argument(
        "--key-file",
        type=Path,
        help=f"the rig key (64 hex digits) that signs what the nodes act on; default ${KEY_ENV}",
    )
    net.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])
    parser.set_defaults(hub=hub)


def network_from_args(args: argparse.Namespace) -> Network:
    """The `Network` the options describe.

    Raises:
        ConfigError: a bad endpoint, rig name or TLS file; or only some TLS files.
    """
    tls_files = (args.tls_ca, args.tls_cert, args.tls_key)
    tls = None
    if any(f is not None for f in tls_files):
        if not all(f is not None for f in tls_files):
            raise ConfigError("--tls-ca/--tls-cert/--tls-key", tls_files, "all three or none")
        tls = TlsFiles(args.tls_ca, args.tls_cert, args.tls_key)
    if args.hub:
        listen = tuple(args.listen or (DEFAULT_ENDPOINT,))
        connect = tuple(args.connect or ())
    else:
        listen = tuple(args.listen or ())
        connect = tuple(args.connect or (DEFAULT_ENDPOINT,))
    return Network(args.rig, listen, connect, args.allow_remote, tls)


def load_key(path: Path | None) -> bytes:
    """The rig key from `path`, else from $EYEFUSE_RIG_KEY (64 hex digits either way).

    Raises:
        ConfigError: no key, an unreadable file, or not 64 hex digits.
    """
    if path is not None:
        try:
            text = Path(path).read_text(encoding="ascii").strip()
        except (OSError, UnicodeDecodeError) as error:
            raise ConfigError("--key-file", str(path), f"a readable key file ({error})") from None
        source = "--key-file"
    else:
        text = os.environ.get(KEY_ENV, "").strip()
        source = f"${KEY_ENV}"
        if not text:
            raise ConfigError(
                source,
                "",
                f"the rig key: give --key-file FILE or set ${KEY_ENV} "
                "(`eyefuse node key` prints a new one)",
            )
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise ConfigError(source, "<hidden>", "64 hex digits (32 random bytes)")
    return key


def add_parser(sub: Any) -> None:
    """Add `node KIND` to the top-level subparsers `sub`."""
    node = sub.add_parser(
        "node",
        help="run one node of a networked rig (camera, robot, servo; docs/nodes.md)",
        description="One process of a networked rig: each camera, the robot and the servo "
        "run as separate nodes over Zenoh, on one machine or several (docs/nodes.md).",
    )
    kinds = node.add_subparsers(dest="node", required=True, metavar="KIND")
    kinds.add_parser("key", help="print a new random rig key (for --key-file)")
    for kind, (_, text) in NODES.items():
        parser = kinds.add_parser(
            kind,
            help=text,
            description=_module(kind).__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        _module(kind).add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run the node the parsed `args` name."""
    if args.node == "key":
        from .schema import new_key

        print(new_key().hex())
        return 0
    logging.basicConfig(
        level=args.log_level, format=f"%(asctime)s {args.node} %(levelname)s %(message)s"
    )
    result: int = _module(args.node).run(args)
    return result
