"""The operator's page in a real browser (headless Debian Chromium) against the simulated rig.

Each test starts the rig of `eyefuse demo --ui` (servo, MuJoCo robot, three rendering
camera nodes as processes, the page in this process), drives the page as an operator
would, and leaves no process behind. Set EYEFUSE_UI_SCREENSHOTS=DIR to keep the
screenshots (docs/ui.png was made so).
"""

from __future__ import annotations

import json
import os
import shutil
import threading
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("playwright")
pytest.importorskip("mujoco")
pytest.importorskip("cv2")

from eyefuse.nodes.schema import Command, Message, RobotState
from eyefuse.nodes.transport import Bus, Network
from eyefuse.ui.demo import RunningRig, UiDemo, ui_rig
from eyefuse.vision.detect import detect_mark
from eyefuse.vision.features import GREEN_MARK

from .browser import chromium, screenshot_rgb

PAGE = UiDemo(port=0, image_hz=5.0, operator_wait_s=120.0)
SLOW = replace(PAGE, robot_pace=4.0)
"""The arm at a quarter of its speed: a 100 mm move takes 0.8 s, so that a click on a busy
machine (Playwright's round trips take up to 0.2 s there) lands while the arm moves."""


def _keep(path: Path) -> None:
    """Copy a screenshot to $EYEFUSE_UI_SCREENSHOTS, if set."""
    keep = os.environ.get("EYEFUSE_UI_SCREENSHOTS")
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(path, Path(keep) / path.name)


def _until(what: str, predicate: Any, timeout_s: float, poll_s: float = 0.05) -> Any:
    end = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not within {timeout_s:g} s")
        time.sleep(poll_s)


def _open(page: Any, running: RunningRig) -> None:
    """Open the page and wait until every camera's tile shows an image."""
    page.goto(running.server.url)
    for name in running.rig.camera_names:
        page.wait_for_selector(f".tile[data-camera='{name}'][data-loaded-seq]")
    assert page.inner_text("#rig-name") == running.rig.rig
    assert running.rig.endpoint in page.inner_text("#rig-endpoints")
    assert page.inner_text("#rights") == "control enabled"


def _target_px(running: RunningRig, camera: str) -> tuple[float, float]:
    """Where the green target annulus is in the camera's latest image, px: where an
    operator looking at the tile would click."""
    import cv2

    got = running.view.image(camera)
    assert got is not None
    bgr = cv2.imdecode(np.frombuffer(got[1], np.uint8), cv2.IMREAD_COLOR)
    blob = detect_mark(np.ascontiguousarray(bgr[..., ::-1]), GREEN_MARK)
    assert blob is not None, f"no target annulus in {camera}'s image"
    return float(blob.centre_px[0]), float(blob.centre_px[1])


def _click_target(page: Any, running: RunningRig, camera: str) -> tuple[float, float]:
    """Click the target in the camera's tile; returns the pixel the page marked."""
    u, v = _target_px(running, camera)
    frame = page.query_selector(f".tile[data-camera='{camera}'] .frame")
    box = frame.bounding_box()
    size = page.evaluate(f"window.eyefuse.tiles['{camera}'].size")
    frame.click(position={"x": u / size[0] * box["width"], "y": v / size[1] * box["height"]})
    marked = page.evaluate(f"window.eyefuse.marks['{camera}']")
    css_px = size[0] / box["width"]  # image px per CSS px: mouse events come in whole CSS px
    assert marked is not None and np.hypot(marked[0] - u, marked[1] - v) < 1.5 * css_px
    return float(marked[0]), float(marked[1])


def _phase(page: Any) -> str:
    return str(page.get_attribute("#phase", "data-phase") or "")


def _pids_gone(pids: list[int]) -> bool:
    return all(not Path(f"/proc/{pid}").exists() for pid in pids)


def _tiles_render(page: Any) -> None:
    tiles = page.query_selector_all(".tile .frame")
    assert len(tiles) == 3
    for tile in tiles:  # rendered views, not blank tiles
        pixels = screenshot_rgb(tile).astype(float)
        assert pixels.std() > 15, "a blank camera tile"
        assert (pixels.max(axis=2) - pixels.min(axis=2)).mean() > 3, "no colour in a tile"


def _run_to_insertion(
    page: Any, running: RunningRig, marks: dict[str, tuple[float, float]], shots: Path, name: str
) -> dict[str, Any]:
    """START with the page's marks, run to the end, screenshots at the start and the end;
    the cameras tracked the targets marked. Returns summary.json."""
    page.screenshot(path=str(shots / f"{name}-start.png"))
    _keep(shots / f"{name}-start.png")
    page.click("#start")
    _until("the servo starts", lambda: _phase(page) not in ("", "waiting"), 20)
    _until("the run ends", lambda: _phase(page) == "done", 180, 0.2)
    code = running.launcher.wait("servo", 60)
    time.sleep(0.5)  # the last snapshot reaches the page
    page.screenshot(path=str(shots / f"{name}-end.png"))
    _keep(shots / f"{name}-end.png")
    summary = json.loads((running.out / "summary.json").read_text())
    assert code == 0, summary
    assert summary["inserted"] is True and summary["status"] in ("IMAGE_STEP", "CART_STEP")
    # the cameras tracked the target marked on the page (each says it took the mark;
    # automatic marking would find nearly the same centre)
    for camera in running.rig.camera_names:
        log = (running.out / "logs" / f"{camera}.log").read_text()
        assert "the operator's target at" in log, camera
    snap = running.view.snapshot()
    for cam in snap["cameras"]:
        target = cam["points"]["target"]
        u, v = marks[cam["name"]]
        assert target["valid"] and np.hypot(target["u"] - u, target["v"] - v) < 1.5
    assert len(snap["history"]) == summary["iterations"]
    assert page.inner_text("#message").startswith(summary["status"])
    return dict(summary)


def test_the_operator_marks_the_target_in_each_view_without_a_survey(tmp_path: Path) -> None:
    """The fallback: no survey asked for, so no suggestion; the page says why, and the
    operator clicks every camera."""
    with ui_rig(out_dir=tmp_path / "rig", page=PAGE) as running, chromium(tmp_path / "p") as page:
        pids = list(running.launcher.pids())
        _open(page, running)
        _tiles_render(page)
        assert _phase(page) == "waiting"
        assert page.get_attribute("#survey-info", "data-stage") == "available"
        names = running.rig.camera_names
        clicks = {names[0]: _click_target(page, running, names[0])}
        for other in names[1:]:  # each says why it has no suggestion
            tile = f".tile[data-camera='{other}']"
            _until("the reason", lambda t=tile: page.get_attribute(t, "data-suggestion"), 10)
            assert "refused: no survey yet" in page.inner_text(f"{tile} .foot")
        clicks |= {name: _click_target(page, running, name) for name in names[1:]}
        _run_to_insertion(page, running, clicks, tmp_path, "ui")
    assert _until("every node ended", lambda: _pids_gone(pids), 10)


def test_one_click_in_one_view_marks_the_target_after_the_survey(tmp_path: Path) -> None:
    """SURVEY, the target clicked in cam0 only, the suggestions in cam1 and cam2
    confirmed, START, the peg goes in. Measures how far each transferred target lies from
    where a click in that camera would put it (the green annulus' centre in its image)."""
    slow_wait = replace(PAGE, operator_wait_s=900.0)
    with (
        ui_rig(out_dir=tmp_path / "rig", page=slow_wait) as running,
        chromium(tmp_path / "p") as page,
    ):
        pids = list(running.launcher.pids())
        _open(page, running)
        names = running.rig.camera_names
        _until("the survey offered", lambda: _phase(page) == "waiting", 30)
        assert page.get_attribute("#survey-info", "data-stage") == "available"
        t0 = time.monotonic()
        page.click("#survey")
        stage = lambda: page.get_attribute("#survey-info", "data-stage")  # noqa: E731
        _until("the survey moves", lambda: stage() in ("moving", "done"), 30)
        _until("the survey ends", lambda: stage() in ("done", "failed"), 600, 0.5)
        survey_s = time.monotonic() - t0
        assert stage() == "done", page.inner_text("#survey-info")
        survey = running.view.survey
        assert survey is not None and [c.reason for c in survey.cameras] == ["", "", ""]
        # every camera's image shows the arm back at the start (what the models describe)
        _until(
            "images after the survey",
            lambda: all(t >= survey.settled_ns for t, _ in running.view.images().values()),
            20,
        )
        for name in names:
            tile = f".tile[data-camera='{name}']"
            _until("calibrated", lambda t=tile: page.get_attribute(t, "data-calibrated"), 10)
            assert page.get_attribute(tile, "data-calibrated") == "true"
        time.sleep(0.5)  # the tiles load the last images
        clicked = _click_target(page, running, names[0])
        for other in names[1:]:
            tile = f".tile[data-camera='{other}']"
            _until("a suggestion", lambda t=tile: page.get_attribute(t, "data-suggestion"), 60)
            assert page.get_attribute(tile, "data-suggestion") == "point", page.inner_text(
                f"{tile} .foot"
            )
        page.screenshot(path=str(tmp_path / "ui-one-view-suggested.png"))
        _keep(tmp_path / "ui-one-view-suggested.png")
        suggested = page.evaluate("window.eyefuse.suggestions")
        # the same transfer from the exact centre (a click lands on whole CSS pixels)
        exact = _target_px(running, names[0])
        from_exact = page.evaluate(
            """async ([camera, px]) => (await (await fetch("/api/suggest", {method: "POST",
                headers: {"Content-Type": "application/json"},
                body: JSON.stringify({camera, px})})).json()).suggestions""",
            [names[0], list(exact)],
        )
        off, off_exact = {}, {}
        for other in names[1:]:
            u, v = _target_px(running, other)  # where a click there would go
            su, sv = suggested[other]["point_px"]
            off[other] = float(np.hypot(su - u, sv - v))
            eu, ev = from_exact[other]["point_px"]
            off_exact[other] = float(np.hypot(eu - u, ev - v))
        numbers = {
            "survey_s": survey_s,
            "calibration_rms_px": {c.camera: c.rms_px for c in survey.cameras},
            "clicked": {names[0]: clicked},
            "clicked_from_centre_px": float(np.hypot(*np.subtract(clicked, exact))),
            "suggested_px": {n: suggested[n]["point_px"] for n in names[1:]},
            "transferred_from_click_target_px": off,
            "transferred_from_exact_centre_px": off_exact,
        }
        print("ONE VIEW:", json.dumps(numbers))
        (tmp_path / "one-view.json").write_text(json.dumps(numbers, indent=1))
        assert all(d < 3.0 for d in off.values()), numbers
        page.click("#confirm-all")
        marks = page.evaluate("window.eyefuse.marks")
        how = page.evaluate("window.eyefuse.markedHow")
        assert set(marks) == set(names) and how == {
            names[0]: "clicked",
            **{n: "confirmed" for n in names[1:]},
        }
        summary = _run_to_insertion(
            page, running, {n: tuple(marks[n]) for n in names}, tmp_path, "ui-one-view"
        )
        print("ONE VIEW RUN:", summary["status"], summary["iterations"], summary["residual_mm"])
    assert _until("every node ended", lambda: _pids_gone(pids), 10)
    # the recording replays exactly: the procedure's commands numbered after the survey's
    from eyefuse.nodes.replay import replay

    report = replay(running.out / "rig.mcap")
    assert report.equal, report.mismatch
    assert (
        report.recorded_commands
        == report.replayed_commands
        < summary["network"]["robot"]["commands"]
    )


class _RobotWatch:
    """The robot's states as a separate subscriber sees them (not the page's view)."""

    def __init__(self, bus: Bus, long_mm: float) -> None:
        self.lock = threading.Lock()
        self.states: list[tuple[int, RobotState]] = []
        self.commands: list[Command] = []
        self.long_mm = long_mm
        self.long_move = threading.Event()  # a correction move of at least `long_mm`
        bus.subscribe("robot/state", self._state)
        bus.subscribe("robot/command", self._command)

    def _state(self, key: str, message: Message) -> None:
        if isinstance(message, RobotState):
            with self.lock:
                self.states.append((time.time_ns(), message))

    def _command(self, key: str, message: Message) -> None:
        if not isinstance(message, Command):
            return
        with self.lock:
            self.commands.append(message)
        if message.seq > 3 and np.linalg.norm(message.delta_mm) >= self.long_mm:
            self.long_move.set()  # after the test moves (commands 1-3)

    def first_halted(self) -> tuple[int, RobotState] | None:
        with self.lock:
            return next(((t, s) for t, s in self.states if s.status == "halted"), None)


def test_stop_mid_motion_halts_the_robot_within_100_ms(tmp_path: Path) -> None:
    with ui_rig(out_dir=tmp_path / "rig", page=SLOW) as running, chromium(tmp_path / "p") as page:
        pids = list(running.launcher.pids())
        network = Network(running.rig.rig, connect=(running.rig.endpoint,))
        with Bus(network) as bus:
            watch = _RobotWatch(bus, long_mm=80.0)  # 0.64 s at a quarter of 0.5 m/s
            _open(page, running)
            page.click("#start")  # no marks: the cameras mark the target themselves
            assert watch.long_move.wait(60), "no correction move of 80 mm or more"
            # the arm is on its way (its moves take real time here); a real mouse click,
            # without Playwright's waiting for the button to be still (it is, and enabled)
            page.locator("#stop").click(force=True)
            click_ms = page.evaluate("window.eyefuse.stopClickMs")
            confirmed = _until(
                "the page shows the robot's confirmation",
                lambda: page.get_attribute("#halt", "data-confirmed-ns"),
                5,
                0.01,
            )
            halted_at, halted = _until("a halted state", watch.first_halted, 5, 0.01)
            assert abs(int(confirmed) - halted.stamp_ns) < 1000  # a JS number: ~0.3 µs steps
            robot_ms = halted.stamp_ns / 1e6 - click_ms  # click -> the robot halted
            arrived_ms = halted_at / 1e6 - click_ms  # click -> its confirmation here
            sent_ns = running.view.snapshot()["halt"]["sent_ns"]
            numbers = {
                "click_to_halt_sent_ms": sent_ns / 1e6 - click_ms,
                "halt_sent_to_robot_halted_ms": (halted.stamp_ns - sent_ns) / 1e6,
                "click_to_robot_halted_ms": robot_ms,
                "click_to_confirmation_received_ms": arrived_ms,
                "click_to_page_showing_it_ms": page.evaluate("window.eyefuse.confirmShownMs")
                - click_ms,
                "interrupted_a_move": "during command" in halted.reason,
                "halt_reason": halted.reason,
            }
            (tmp_path / "stop.json").write_text(json.dumps(numbers, indent=1))
            print("STOP:", json.dumps(numbers))
            assert 0 <= robot_ms < 100, numbers
            assert arrived_ms < 100, numbers
            assert "operator" in halted.reason
            assert "during command" in halted.reason, "the halt did not come mid-motion"
            assert "ROBOT HALTED" in page.inner_text("#halt")
            # no move executes after the halt: the servo stops, its commands are refused
            code = running.launcher.wait("servo", 30)
            time.sleep(0.5)
            with watch.lock:
                after = [s for t, s in watch.states if s.stamp_ns > halted.stamp_ns]
            assert code == 1
            assert all(s.status != "ready" for s in after), [(s.status, s.reason) for s in after]
            moved = [np.subtract(s.position_mm, halted.position_mm) for s in after]
            assert all(np.linalg.norm(d) < 1e-6 for d in moved)
            summary = json.loads((running.out / "summary.json").read_text())
            assert "halted" in summary["stop_reason"] and "operator" in summary["stop_reason"]
            assert running.view.snapshot()["halt"]["moves_after"] == 0
    assert _until("every node ended", lambda: _pids_gone(pids), 10)


def test_a_camera_that_disappears_says_so_on_its_tile(tmp_path: Path) -> None:
    with ui_rig(out_dir=tmp_path / "rig", page=PAGE) as running, chromium(tmp_path / "p") as page:
        pids = list(running.launcher.pids())
        _open(page, running)
        running.launcher.kill("cam2")
        tile = ".tile[data-camera='cam2']"
        _until("cam2 shown lost", lambda: page.get_attribute(tile, "data-presence") == "lost", 10)
        assert "CAMERA LOST" in page.inner_text(f"{tile} .gone")
        for other in ("cam0", "cam1"):
            assert page.get_attribute(f".tile[data-camera='{other}']", "data-presence") == "live"
        page.screenshot(path=str(tmp_path / "ui-camera-lost.png"))
        _keep(tmp_path / "ui-camera-lost.png")
        page.click("#stop")  # leave the arm halted
        _until("halted", lambda: page.get_attribute("#halt", "data-confirmed-ns"), 5)
    assert _until("every node ended", lambda: _pids_gone(pids), 10)
