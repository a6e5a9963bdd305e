"""Headless Debian Chromium driven by Playwright, for the page's browser tests.

Playwright is pointed at the system browser (`/usr/bin/chromium`, the Debian package
that `scripts/system-deps.sh` installs); its own browser download is never used. Each
browser gets a fresh profile in the test's temporary directory and is closed on leaving,
whatever happened.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TIMEOUT_MS = 30_000


@contextmanager
def chromium(profile: Path) -> Iterator[Any]:
    """A page of a fresh headless Chromium (profile in `profile`)."""
    if not CHROMIUM.is_file():
        pytest.skip(f"{CHROMIUM} is missing: scripts/system-deps.sh installs Debian's chromium")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(profile),
            executable_path=str(CHROMIUM),
            headless=True,
            args=ARGS,
            viewport={"width": 1500, "height": 900},
            timeout=TIMEOUT_MS,
        )
        try:
            page = context.new_page()
            page.set_default_timeout(TIMEOUT_MS)
            yield page
        finally:
            context.close()


def screenshot_rgb(element: Any) -> np.ndarray:
    """The element's screenshot as an (H, W, 3) uint8 RGB array."""
    cv2 = pytest.importorskip("cv2")
    png = element.screenshot()
    bgr = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr[..., ::-1])
