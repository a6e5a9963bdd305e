"""Start, watch and stop a rig's nodes as separate OS processes, leaving no orphans.

Every node is a child process (`python -m eyefuse.cli node ...`) in a process group of its
own, writing its output to `LOG_DIR/NAME.log`. Linux's parent-death signal
(`prctl(PR_SET_PDEATHSIG, SIGTERM)`) ends a child whose launcher died, even by SIGKILL;
`stop` (also on Ctrl-C, an exception, or a node that exits early) sends SIGTERM to each
group, waits, and sends SIGKILL to what is left. The rig key reaches the children in their
environment (`EYEFUSE_RIG_KEY`), never on a command line, where `ps` would show it.

Hand-written rather than a process manager's (supervisord, circus): a rig's launcher needs
only these few lines, and a run of the demo must not depend on a daemon.
"""

from __future__ import annotations

import ctypes
import functools
import logging
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from ..errors import EyefuseError
from .cli import KEY_ENV

__all__ = ["Launcher", "NodeExited", "NodeSpec"]

log = logging.getLogger(__name__)

_PR_SET_PDEATHSIG = 1


class NodeExited(EyefuseError):
    """A node the rig needs exited before the run was over; the message names it."""


@dataclass(frozen=True)
class NodeSpec:
    """One node to start.

    Attributes:
        name: a short unique name (its log is NAME.log).
        args: the arguments after `eyefuse`, e.g. ("node", "camera", "--name", "cam0").
        essential: the rig cannot go on without it (its early exit stops the rig).
        nice: added to its scheduling niceness (> 0: it yields the CPU to the others; the
            simulated rig's rendering cameras do, so that a halt never waits behind them).
    """

    name: str
    args: tuple[str, ...]
    essential: bool = True
    nice: int = 0


def _die_with_parent(nice: int = 0) -> None:  # pragma: no cover - runs in the child
    """In the child before exec: SIGTERM when the launcher dies; a process group of its own;
    `nice` added to its niceness."""
    os.setpgrp()
    if nice > 0:
        os.nice(nice)
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):  # not Linux: stop() still ends the children
        pass


@dataclass
class _Running:
    spec: NodeSpec
    process: subprocess.Popen[bytes]
    log_file: IO[bytes]
    started: float = field(default_factory=time.monotonic)


class Launcher:
    """The rig's processes. Use as a context manager: leaving it stops every node.

    Args:
        log_dir: where each node's output goes (created).
        key: the rig key the nodes share (None: the children get no key).
        command: what runs a node: `NodeSpec.args` are appended (default: this
            interpreter's `python -m eyefuse.cli`).
    """

    def __init__(
        self,
        log_dir: Path,
        key: bytes | None = None,
        command: Sequence[str] = (sys.executable, "-m", "eyefuse.cli"),
    ) -> None:
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._env = dict(os.environ)
        if key is not None:
            self._env[KEY_ENV] = key.hex()
        self._command = tuple(command)
        self.nodes: dict[str, _Running] = {}

    def __enter__(self) -> Launcher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self, spec: NodeSpec) -> subprocess.Popen[bytes]:
        """Start `spec` as a child process; its output goes to LOG_DIR/NAME.log."""
        if spec.name in self.nodes:
            raise ValueError(f"a node named {spec.name!r} is already running")
        log_file = open(self.log_dir / f"{spec.name}.log", "wb")  # open while the node runs
        process = subprocess.Popen(
            [*self._command, *spec.args],
            stdin=subprocess.DEVNULL,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            env=self._env,
            preexec_fn=functools.partial(_die_with_parent, spec.nice),
        )
        self.nodes[spec.name] = _Running(spec, process, log_file)
        log.info("started %s (pid %d): %s", spec.name, process.pid, " ".join(spec.args))
        return process

    def check(self) -> None:
        """Raise `NodeExited` if an essential node has exited (the tail of its log in it)."""
        for running in self.nodes.values():
            code = running.process.poll()
            if code is not None and running.spec.essential:
                raise NodeExited(
                    f"node {running.spec.name} exited with code {code}:\n"
                    + self.tail(running.spec.name)
                )

    def wait(self, name: str, timeout_s: float) -> int:
        """Wait for node `name` to exit while the essential others keep running.

        Returns:
            Its exit code.

        Raises:
            NodeExited: another essential node exited first.
            TimeoutError: it did not exit within `timeout_s`.
        """
        target = self.nodes[name].process
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            code = target.poll()
            if code is not None:
                return code
            for other, running in self.nodes.items():
                if other != name and running.spec.essential and running.process.poll() is not None:
                    self.check()
            time.sleep(0.05)
        raise TimeoutError(f"node {name} did not finish within {timeout_s:.0f} s")

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send `sig` to node `name`'s process group (the fault tests kill nodes)."""
        process = self.nodes[name].process
        if process.poll() is None:
            os.killpg(process.pid, sig)
            process.wait(timeout=10)

    def stop(self, grace_s: float = 5.0) -> None:
        """SIGTERM every node, wait up to `grace_s`, SIGKILL what is left; close the logs."""
        for running in self.nodes.values():
            if running.process.poll() is None:
                _signal_group(running.process, signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for running in self.nodes.values():
            try:
                running.process.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                log.warning("%s ignored SIGTERM; killing it", running.spec.name)
                _signal_group(running.process, signal.SIGKILL)
                running.process.wait(timeout=10)
            running.log_file.close()
        self.nodes.clear()

    def tail(self, name: str, lines: int = 20) -> str:
        """The last `lines` lines of node `name`'s log."""
        path = self.log_dir / f"{name}.log"
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def pids(self) -> Sequence[int]:
        """The process ids of the nodes started (running or not)."""
        return [r.process.pid for r in self.nodes.values()]


def _signal_group(process: subprocess.Popen[bytes], sig: int) -> None:
    try:
        os.killpg(process.pid, sig)
    except ProcessLookupError:
        pass
