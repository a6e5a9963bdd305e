"""What headless Chromium spends showing the operator's page, by what the page is sent.

    python benchmarks/bench_ui_browser.py [--seconds 20]

The page's server runs in this process over a stand-in bus (no rig). Four cases, one
after another, each in a fresh browser: `idle` (nothing sent), `status` (three cameras'
points and a servo status every 0.33 s), `images` (a 640x480 JPEG per camera every
0.33 s, what the simulated rig's triggered cameras send at about three frames a
second) and `all` (both). Prints the browser's CPU seconds per wall second (all its
processes, counted from /proc as `bench_ui.py` counts them).
"""

from __future__ import annotations

import argparse
import fnmatch
import tempfile
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from eyefuse._optional import import_cv2
from eyefuse.nodes.schema import Image, Message, Points, ServoStatus, TrackedPoint
from eyefuse.nodes.transport import Network
from eyefuse.ui.app import PageSettings, make_app
from eyefuse.ui.control import Control
from eyefuse.ui.server import PageServer
from eyefuse.ui.view import RigView

from bench_ui import ARGS, CHROMIUM, _browser_pids, _cpu_s  # isort: skip

CAMERAS = ("cam0", "cam1", "cam2")


class _Bus:
    """Delivers what the benchmark feeds to the view's subscriptions (no network)."""

    def __init__(self) -> None:
        self.network = Network("bench")
        self.subscriptions: list[tuple[str, Callable[[str, Message], None]]] = []

    def subscribe(self, key: str, callback: Callable[[str, Message], None]) -> None:
        self.subscriptions.append((key, callback))

    def publish(self, key: str, message: Message) -> None:
        pass

    def deliver(self, key: str, message: Message) -> None:
        for pattern, callback in self.subscriptions:
            if fnmatch.fnmatchcase(key, pattern):
                callback(key, message)


def _feed(bus: _Bus, case: str, jpeg: bytes, stop: threading.Event) -> None:
    k = 0
    while not stop.wait(0.33):
        k += 1
        for name in CAMERAS:
            if case in ("images", "all"):
                image = Image(camera=name, seq=k, capture_ns=k, jpeg=jpeg)
                bus.deliver(f"camera/{name}/image", image)
            if case in ("status", "all"):
                tool = TrackedPoint("tool", 100.0 + k % 50, 100.0, True)
                target = TrackedPoint("target", 300.0, 200.0, True)
                points = Points(
                    camera=name, seq=k, capture_ns=k, trigger=k, points=(tool, target),
                    width=640, height=480,
                )  # fmt: skip
                bus.deliver(f"camera/{name}/points", points)
        if case in ("status", "all"):
            status = ServoStatus(
                servo="s", seq=k, stamp_ns=k, phase="coarse", iteration=k,
                error_mm=(10.0 / k, 1.0, 1.0), sigma_mm=1.0, cameras=CAMERAS,
                weights=(1.0, 1.0, 1.0), states=("in_use",) * 3, goal_px=((1.0, 2.0),) * 3,
                position_mm=(float(k), 0.0, 0.0), command_mm=(1.0, 0.0, 0.0),
            )  # fmt: skip
            bus.deliver("servo/status", status)


def _case(case: str, seconds: float, jpeg: bytes) -> float:
    from playwright.sync_api import sync_playwright

    bus = _Bus()
    view = RigView(bus, CAMERAS)  # type: ignore[arg-type]
    server = PageServer(make_app(view, Control(bus, None, view), PageSettings()), port=0)  # type: ignore[arg-type]
    server.start()
    stop = threading.Event()
    feeder = threading.Thread(target=_feed, args=(bus, case, jpeg, stop), daemon=True)
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as playwright:
            context = playwright.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, headless=True, args=ARGS
            )
            try:
                page = context.new_page()
                page.goto(server.url)
                page.wait_for_selector(".tile")
                pids = _browser_pids([])  # every descendant: no rig here
                feeder.start()
                time.sleep(2.0)
                cpu0, wall0 = _cpu_s(pids), time.monotonic()
                time.sleep(seconds)
                return (_cpu_s(pids) - cpu0) / (time.monotonic() - wall0)
            finally:
                stop.set()
                context.close()
    finally:
        server.stop()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="per case (20)")
    args = parser.parse_args()
    cv2 = import_cv2()
    rng = np.random.default_rng(0)
    picture = cv2.GaussianBlur(rng.integers(0, 255, (480, 640, 3)).astype(np.uint8), (15, 15), 5)
    jpeg = bytes(cv2.imencode(".jpg", picture)[1])
    results: dict[str, Any] = {}
    for case in ("idle", "status", "images", "all"):
        results[case] = _case(case, args.seconds, jpeg)
        print(f"{case:7} the browser: {100 * results[case]:.1f} % of a core", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
