"""`eyefuse ui` as its own process: it serves, says which rig, and ends on SIGTERM."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("zenoh")

from eyefuse.nodes.rig import free_endpoint


def test_the_command_serves_the_page_view_only_without_a_key(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("EYEFUSE_RIG_KEY",)}
    endpoint = free_endpoint()  # no hub there: the page shows an empty rig
    process = subprocess.Popen(
        [sys.executable, "-m", "eyefuse.cli", "ui", "--rig", "cell7", "--port", "0",
         "--connect", endpoint],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        assert process.stdout is not None
        line = ""
        end = time.monotonic() + 60
        while "http://" not in line and time.monotonic() < end:
            line = process.stdout.readline()
            if not line and process.poll() is not None:
                break
        url = re.search(r"http://\S+/", line)
        assert url, line
        assert "view only" in line and "cell7" in line
        info = json.load(urllib.request.urlopen(url.group(0) + "api/info", timeout=10))
        assert info["rig"] == "cell7" and info["has_key"] is False
        assert info["endpoints"] == [endpoint]
        html = urllib.request.urlopen(url.group(0), timeout=10).read().decode()
        assert "app.js" in html
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=20) == 0
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
