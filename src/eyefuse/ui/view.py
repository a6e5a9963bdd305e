"""What the operator's page shows: the rig's messages gathered into one snapshot.

`RigView` subscribes (on the UI process's own `Bus`) to every camera's points and JPEG
images, the servo's `ServoStatus`, the robot's states and commands and every halt, and
keeps the latest of each under one lock. Zenoh calls its handlers on its own threads;
they only store and bump `version`, and tell the page's event loops (`notify`), which
read `snapshot()` (plain JSON-able values) and `image(camera)` (the latest JPEG).

Images reach the page at most `image_hz` per camera: a newer JPEG replaces the stored one
at once, but the snapshot announces it (its `image_seq`) no more often, and the page
loads an image only when its `image_seq` changed.

The servo's survey (`SurveyStatus`, `nodes.survey`) is kept as it last came: its stage
for the page, its camera models for one-view marking (`ui.marking`).

A camera is "lost" when it has sent nothing for `lost_s` while another camera of the rig
has (the servo is asking and it does not answer); when no camera has sent anything for
that long the rig is "quiet" (a triggered camera sends only when the servo asks).
"""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ..nodes.schema import (
    Command,
    Halt,
    Image,
    Message,
    Points,
    RobotState,
    ServoStatus,
    SurveyStatus,
    verify,
)
from ..nodes.transport import Bus

__all__ = ["HISTORY", "RigView"]

HISTORY = 2000
"""Iterations, robot states and commands the view keeps (the first ones)."""


def _finite(x: float) -> float | None:
    """`x` for JSON (None where NaN or infinite)."""
    return float(x) if math.isfinite(x) else None


def _vec(values: Sequence[float]) -> list[float | None]:
    return [_finite(float(v)) for v in values]


@dataclass
class _Camera:
    name: str
    jpeg: bytes = b""
    jpeg_seq: int = -1  # the stored image's Points seq
    jpeg_capture_ns: int = 0  # when it was captured (the camera's clock)
    shown_seq: int = -1  # the image the snapshot announces
    shown_at: float = -math.inf  # monotonic, when it was announced
    image_size: tuple[int, int] = (0, 0)
    points: Points | None = None
    last_mono: float = -math.inf  # anything from it, monotonic


@dataclass
class _Halt:
    sent_ns: int = 0  # our Halt, time.time_ns()
    sent_mono: float = 0.0
    confirmed_ns: int = 0  # the robot's "halted" RobotState.stamp_ns
    received_ns: int = 0  # when that state arrived here, time.time_ns()
    reason: str = ""
    moves_after: int = 0  # "ready" answers to commands sent after the halt
    commands_after: int = 0  # commands seen on the bus after the halt


@dataclass
class _Robot:
    state: RobotState | None = None
    positions: list[list[float | None]] = field(default_factory=list)
    commands: int = 0
    last_mono: float = -math.inf


class RigView:
    """The latest of everything the rig publishes, for the page.

    Args:
        bus: the UI process's bus (the view subscribes; the caller closes the bus).
        cameras: camera names to show from the start (others appear when they send).
        image_hz: images announced per camera per second at most.
        lost_s: a camera silent this long while another is not is "lost", s.
        key: the rig key, if this page holds it: then only robot states, points, the
            servo's status and survey calibrations that verify under it are shown (and
            suggested from), and
            only a verified "halted" state confirms a STOP
            (None: a view-only page shows what the rig's network carries).
    """

    def __init__(
        self,
        bus: Bus,
        cameras: Sequence[str] = (),
        image_hz: float = 5.0,
        lost_s: float = 2.0,
        key: bytes | None = None,
    ) -> None:
        if not (math.isfinite(image_hz) and 0 < image_hz <= 60):
            from ..errors import ConfigError

            raise ConfigError("--image-hz", image_hz, "images per second in (0, 60]")
        self.rig, self._key = bus.network.rig, key
        self.image_hz, self.lost_s = float(image_hz), float(lost_s)
        self._lock = threading.Lock()
        self._cams: dict[str, _Camera] = {n: _Camera(n) for n in cameras}
        self._status: ServoStatus | None = None
        self._status_mono = -math.inf
        self._history: list[dict[str, Any]] = []
        self._robot = _Robot()
        self._halt = _Halt()
        self._halts_seen: list[dict[str, Any]] = []
        self._survey: SurveyStatus | None = None
        self.version = 0
        self._listeners: list[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = []
        bus.subscribe("camera/*/points", self._on_points)
        bus.subscribe("camera/*/image", self._on_image)
        bus.subscribe("servo/status", self._on_status)
        bus.subscribe("robot/state", self._on_state)
        bus.subscribe("robot/command", self._on_command)
        bus.subscribe("robot/halt", self._on_halt)
        bus.subscribe("servo/survey", self._on_survey)

    # --- the page's event loops ----------------------------------------------------------

    def listen(self, loop: asyncio.AbstractEventLoop, event: asyncio.Event) -> None:
        """Set `event` (in `loop`) whenever something changed."""
        with self._lock:
            self._listeners.append((loop, event))

    def unlisten(self, event: asyncio.Event) -> None:
        with self._lock:
            self._listeners = [(lp, e) for lp, e in self._listeners if e is not event]

    def _changed(self) -> None:
        """Under the lock: bump the version and wake the listeners."""
        self.version += 1
        for loop, event in self._listeners:
            try:
                loop.call_soon_threadsafe(event.set)
            except RuntimeError:  # that loop has closed
                pass

    # --- what the operator's actions record -------------------------------------------------

    def halt_sent(self, sent_ns: int, reason: str) -> None:
        """The page's process sent a Halt at `sent_ns` (time.time_ns())."""
        with self._lock:
            self._halt = _Halt(sent_ns=sent_ns, sent_mono=time.monotonic(), reason=reason)
            self._changed()

    # --- handlers (Zenoh's threads) ------------------------------------------------------

    def _camera(self, key: str) -> _Camera | None:
        parts = key.split("/")
        if len(parts) != 3 or not parts[1]:
            return None
        name = parts[1]
        cam = self._cams.get(name)
        if cam is None and len(self._cams) < 64:
            cam = self._cams[name] = _Camera(name)
        return cam

    def _on_points(self, key: str, message: Message) -> None:
        if not isinstance(message, Points) or not self._verified(message):
            return
        with self._lock:
            cam = self._camera(key)
            if cam is None or message.camera != cam.name:
                return
            cam.last_mono = time.monotonic()
            if message.points:  # a probe's answer holds none: keep the last points
                cam.points = message
            self._changed()

    def _on_image(self, key: str, message: Message) -> None:
        if not isinstance(message, Image) or not message.jpeg or not self._verified(message):
            return
        with self._lock:
            cam = self._camera(key)
            if cam is None or message.camera != cam.name:
                return
            cam.last_mono = time.monotonic()
            cam.jpeg, cam.jpeg_seq = bytes(message.jpeg), message.seq
            cam.jpeg_capture_ns = message.capture_ns
            self._changed()

    def _on_status(self, key: str, message: Message) -> None:
        if not isinstance(message, ServoStatus) or not self._verified(message):
            return
        with self._lock:
            if self._status is not None and message.servo == self._status.servo:
                if message.seq <= self._status.seq:
                    return
            self._status, self._status_mono = message, time.monotonic()
            for name in message.cameras:
                if name not in self._cams and len(self._cams) < 64:
                    self._cams[name] = _Camera(name)
            if message.phase in ("coarse", "fine") and len(self._history) < HISTORY:
                error = math.sqrt(sum(x * x for x in message.error_mm))
                self._history.append(
                    {
                        "iteration": message.iteration,
                        "phase": message.phase,
                        "error_mm": _finite(error),
                        "sigma_mm": _finite(message.sigma_mm),
                        "position_mm": _vec(message.position_mm),
                        "command_mm": _vec(message.command_mm),
                    }
                )
            self._changed()

    def _verified(self, message: RobotState | Points | SurveyStatus | ServoStatus | Image) -> bool:
        """Whether to take `message`: it verifies under the key, or this page has none."""
        return self._key is None or verify(message, self._key)

    def _on_state(self, key: str, message: Message) -> None:
        if not isinstance(message, RobotState) or not self._verified(message):
            return
        with self._lock:
            robot, halt = self._robot, self._halt
            last = robot.state
            if last is not None and message.seq == last.seq:
                return  # the periodic re-publication
            if last is not None and message.seq < last.seq and message.stamp_ns <= last.stamp_ns:
                return  # an old one (a restarted robot node numbers from 1 again, later)
            robot.state, robot.last_mono = message, time.monotonic()
            if message.status == "ready" and len(robot.positions) < HISTORY:
                robot.positions.append(_vec(message.position_mm))
            if halt.sent_ns and message.stamp_ns >= halt.sent_ns:
                if message.status == "halted" and not halt.confirmed_ns:
                    halt.confirmed_ns, halt.received_ns = message.stamp_ns, time.time_ns()
                elif message.status == "ready" and halt.confirmed_ns:
                    halt.moves_after += 1
            self._changed()

    def _on_command(self, key: str, message: Message) -> None:
        if not isinstance(message, Command):
            return
        with self._lock:
            self._robot.commands += 1
            if self._halt.confirmed_ns:
                self._halt.commands_after += 1
            self._changed()

    def _on_halt(self, key: str, message: Message) -> None:
        if not isinstance(message, Halt):
            return
        with self._lock:
            if len(self._halts_seen) < 100:
                self._halts_seen.append(
                    {"from": message.servo, "stamp_ns": message.stamp_ns, "reason": message.reason}
                )
            self._changed()

    def _on_survey(self, key: str, message: Message) -> None:
        if not isinstance(message, SurveyStatus) or not self._verified(message):
            return
        with self._lock:
            last = self._survey
            if last is not None and message.servo == last.servo and message.seq <= last.seq:
                return
            self._survey = message
            self._changed()

    # --- reading -------------------------------------------------------------------------

    @property
    def survey(self) -> SurveyStatus | None:
        """The servo's last `SurveyStatus` (None: none heard: the servo makes no survey)."""
        with self._lock:
            return self._survey

    def camera_names(self) -> list[str]:
        """The cameras the page knows, the servo's order first."""
        with self._lock:
            names = list(self._status.cameras) if self._status is not None else []
            return names + [n for n in self._cams if n not in names]

    def images(self) -> dict[str, tuple[int, bytes]]:
        """Every camera's latest JPEG with its capture time (`time.time_ns()`, the
        camera's clock), by name (cameras without one left out)."""
        with self._lock:
            return {n: (c.jpeg_capture_ns, c.jpeg) for n, c in self._cams.items() if c.jpeg}

    def image(self, camera: str) -> tuple[int, bytes] | None:
        """The latest JPEG of `camera` and its seq (None: none yet)."""
        with self._lock:
            cam = self._cams.get(camera)
            if cam is None or not cam.jpeg:
                return None
            return cam.jpeg_seq, cam.jpeg

    def snapshot(self) -> dict[str, Any]:
        """Everything the page shows, as JSON-able values."""
        now = time.monotonic()
        with self._lock:
            status = self._status
            names = list(status.cameras) if status is not None else []
            names += [n for n in self._cams if n not in names]
            alive = [now - c.last_mono < self.lost_s for c in self._cams.values()]
            cameras = [self._camera_json(self._cams[n], status, now, any(alive)) for n in names]
            robot = self._robot
            state = robot.state
            halt = self._halt
            return {
                "rig": self.rig,
                "version": self.version,
                "cameras": cameras,
                "servo": self._status_json(status, now),
                "history": list(self._history),
                "robot": {
                    "status": state.status if state else None,
                    "reason": state.reason if state else "",
                    "position_mm": _vec(state.position_mm) if state else None,
                    "seq": state.seq if state else None,
                    "stamp_ns": state.stamp_ns if state else None,
                    "paired": state.paired if state else "",
                    "age_s": _finite(now - robot.last_mono),
                    "positions": list(robot.positions),
                    "commands": robot.commands,
                },
                "survey": self._survey_json(),
                "halt": {
                    "sent_ns": halt.sent_ns or None,
                    "confirmed_ns": halt.confirmed_ns or None,
                    "received_ns": halt.received_ns or None,
                    "reason": halt.reason,
                    "moves_after": halt.moves_after,
                    "commands_after": halt.commands_after,
                    "seen": list(self._halts_seen),
                },
            }

    def _camera_json(
        self, cam: _Camera, status: ServoStatus | None, now: float, rig_alive: bool
    ) -> dict[str, Any]:
        if cam.jpeg_seq != cam.shown_seq and now - cam.shown_at >= 1.0 / self.image_hz:
            cam.shown_seq, cam.shown_at = cam.jpeg_seq, now
        silent = now - cam.last_mono
        presence = "live" if silent < self.lost_s else ("lost" if rig_alive else "quiet")
        if cam.last_mono == -math.inf:
            presence = "lost" if rig_alive else "waiting"
        points: dict[str, Any] = {}
        size = [0, 0]
        if cam.points is not None:
            size = [cam.points.width, cam.points.height]
            for p in cam.points.points:
                points[p.name] = {"u": _finite(p.u), "v": _finite(p.v), "valid": p.valid}
        out: dict[str, Any] = {
            "name": cam.name,
            "presence": presence,
            "silent_s": _finite(silent),
            "image_seq": cam.shown_seq,
            "size": size,
            "points": points,
            "weight": None,
            "state": None,
            "goal_px": None,
        }
        if status is not None and cam.name in status.cameras:
            j = status.cameras.index(cam.name)
            if j < len(status.weights):
                out["weight"] = _finite(status.weights[j])
            if j < len(status.states):
                out["state"] = status.states[j]
            if j < len(status.goal_px):
                out["goal_px"] = _vec(status.goal_px[j])
        return out

    def _survey_json(self) -> dict[str, Any] | None:
        survey = self._survey
        if survey is None:
            return None
        return {
            "stage": survey.stage,
            "step": survey.step,
            "steps": survey.steps,
            "reason": survey.reason,
            "cameras": {
                c.camera: {"seen": c.seen, "rms_px": _finite(c.rms_px), "reason": c.reason}
                for c in survey.cameras
            },
        }

    def _status_json(self, status: ServoStatus | None, now: float) -> dict[str, Any] | None:
        if status is None:
            return None
        error = math.sqrt(sum(x * x for x in status.error_mm))
        return {
            "servo": status.servo,
            "phase": status.phase,
            "iteration": status.iteration,
            "error_mm": _vec(status.error_mm),
            "error_norm_mm": _finite(error),
            "sigma_mm": _finite(status.sigma_mm),
            "position_mm": _vec(status.position_mm),
            "command_mm": _vec(status.command_mm),
            "goal_mm": _vec(status.goal_mm),
            "message": status.message,
            "age_s": _finite(now - self._status_mono),
        }
