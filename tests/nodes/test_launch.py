"""The launcher: nodes start, an early exit is reported, and no process outlives it —
not after stop(), not after Ctrl-C, not after the launcher itself is killed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from eyefuse.nodes.launch import Launcher, NodeExited, NodeSpec

SLEEPER = (
    sys.executable,
    "-c",
    "import sys, time; print('up', flush=True); time.sleep(float(sys.argv[1]))",
)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead for our purpose
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except OSError:
        return False


def _gone(pids: list[int], seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if not any(_alive(p) for p in pids):
            return True
        time.sleep(0.05)
    return False


def test_stop_ends_every_node_and_logs_are_kept(tmp_path: Path) -> None:
    with Launcher(tmp_path, command=SLEEPER) as launcher:
        launcher.start(NodeSpec("a", ("60",)))
        launcher.start(NodeSpec("b", ("60",)))
        pids = list(launcher.pids())
        time.sleep(0.5)
        launcher.check()
    assert _gone(pids)
    assert (tmp_path / "a.log").read_text().strip() == "up"


def test_an_essential_node_that_exits_is_reported_with_its_log(tmp_path: Path) -> None:
    with Launcher(tmp_path, command=SLEEPER) as launcher:
        launcher.start(NodeSpec("long", ("60",)))
        launcher.start(NodeSpec("short", ("0",)))
        with pytest.raises(NodeExited, match="short exited with code 0"):
            launcher.wait("long", timeout_s=20)
        pids = list(launcher.pids())
    assert _gone(pids)


def test_the_key_reaches_nodes_in_the_environment_not_the_command_line(tmp_path: Path) -> None:
    show = (sys.executable, "-c", "import os; print(os.environ['EYEFUSE_RIG_KEY'])")
    key = bytes(range(32))
    with Launcher(tmp_path, key=key, command=show) as launcher:
        launcher.start(NodeSpec("k", ()))
        assert launcher.wait("k", timeout_s=20) == 0
    assert (tmp_path / "k.log").read_text().strip() == key.hex()


@pytest.mark.parametrize("how", [signal.SIGINT, signal.SIGKILL])
def test_no_orphans_after_ctrl_c_or_a_killed_launcher(tmp_path: Path, how: int) -> None:
    script = textwrap.dedent(
        f"""
        import signal, sys, time
        from pathlib import Path
        signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal (a
        # background job of a shell starts with SIGINT ignored)
        from eyefuse.nodes.launch import Launcher, NodeSpec
        with Launcher(Path({str(tmp_path)!r}), command={SLEEPER!r}) as launcher:
            launcher.start(NodeSpec("a", ("60",)))
            launcher.start(NodeSpec("b", ("60",)))
            print(*launcher.pids(), flush=True)
            time.sleep(60)
        """
    )
    errors = (tmp_path / "launcher.err").open("w")
    parent = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=errors,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    try:
        assert parent.stdout is not None
        pids = [int(p) for p in parent.stdout.readline().split()]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        parent.send_signal(how)
        # the launcher's stop takes at most 5 s of grace + 10 s; once, in CI on a machine at
        # load 15+ (2026-12-23), it had not exited after 20 s (cause not found: its stderr
        # is shown if it happens again)
        try:
            parent.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail("the launcher did not exit: " + (tmp_path / "launcher.err").read_text())
        assert _gone(pids), "a node outlived its launcher"
    finally:
        parent.kill()
        parent.wait(timeout=10)
        errors.close()
