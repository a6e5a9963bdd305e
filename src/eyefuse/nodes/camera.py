"""`eyefuse node camera`: one camera of the rig: capture, track both marks, publish points.

Free-running sources (`video:DEVICE|FILE|URL`, `folder:DIR`) publish every frame with
`trigger = -1`, stamped when the frame was grabbed. Triggered sources (`scene`,
`pinhole`) answer each `Trigger` (on `servo/trigger`) with one frame showing robot state
`state_seq` or a later one: the node waits up to `--state-timeout` for that state on
`robot/state`, and without it answers with invalid points. The marks are found in the
first image that shows both in full (`vision.marks.MarkTracker`), or given with
`--mark-tool U,V --mark-target U,V --mark-size PX`. Points go to `camera/NAME/points`
(per point its validity and match score), JPEG images at `--image-rate` to
`camera/NAME/image`. An image in which the marks are not found, or that is black,
corrupt or of another size, gives invalid points, never a crash; SIGINT and SIGTERM stop
the node, which closes the bus and releases the source.

With `--operator-marks` (the operator's page, `eyefuse ui`) the camera cuts the target's
template where the servo's `TargetMark` says the operator clicked (`nodes.operator_target`): a
triggered camera answers the servo's probes before the run with a preview image to click
in; a free-running one sends its images as always and marks nothing until the mark (or
the word to mark automatically) comes with the operator's start. Before it has marked, a
camera answers the survey's triggers (`Trigger.survey`, `nodes.survey`) with the tool
found by its colour in that frame and no target (a free-running camera waiting for the
start does the same with every frame).

A fault for the rig's fault tests: `--delay-ms MS` (from the `--delay-after`-th captured
frame on) publishes every `Points` MS later than it would, with its true capture time (a
camera behind a congested link or a slow driver).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import queue
import re
import secrets
import signal
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._optional import import_cv2
from ..errors import ConfigError
from ..vision.marks import ManualMarks, Marks, MarkTracker
from .cli import add_network_arguments, load_key, network_from_args, numbers
from .operator_target import OperatorTarget, survey_marks
from .schema import Image, Message, Points, RobotState, TrackedPoint, Trigger, sign, verify
from .sources import SPECS, Capture, Source, SourceError, open_source
from .transport import Bus

__all__ = ["CameraNode", "CameraSettings", "add_arguments", "run"]

log = logging.getLogger(__name__)

_NAME = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_FUTURE_NS = 10_000_000_000  # a message stamped further ahead of this clock is refused
_POLL_S = 0.05  # how often a waiting loop looks at the stop event


@dataclass(frozen=True)
class CameraSettings:
    """What a camera node does besides tracking.

    Attributes:
        name: the camera's name, unique in the rig (its keys are `camera/<name>/...`).
        image_rate_hz: JPEG images published per second at most (0: none).
        jpeg_quality: JPEG quality, 1 to 100.
        state_timeout_s: how long a triggered camera waits for the robot state a trigger
            asks for, s.
        max_frames: stop after capturing this many frames (None: no limit; answers to
            the servo's probes capture nothing and do not count).
        duration_s: stop after this many seconds (None: no limit).
        delay_s: a fault: publish every `Points` this much later, s (0: at once).
        delay_after: ... once this many frames were captured.
        operator_marks: previews before the run, and the target where the operator
            clicked (`TargetMark`).
    """

    name: str
    image_rate_hz: float = 1.0
    jpeg_quality: int = 80
    state_timeout_s: float = 1.0
    max_frames: int | None = None
    duration_s: float | None = None
    delay_s: float = 0.0
    delay_after: int = 0
    operator_marks: bool = False

    def __post_init__(self) -> None:
        if not _NAME.match(self.name):
            raise ConfigError("--name", self.name, "1-64 letters, digits, '_' or '-'")
        if not (math.isfinite(self.image_rate_hz) and self.image_rate_hz >= 0):
            raise ConfigError("--image-rate", self.image_rate_hz, "images per second >= 0")
        if not 1 <= self.jpeg_quality <= 100:
            raise ConfigError("--jpeg-quality", self.jpeg_quality, "an integer in [1, 100]")
        if not (math.isfinite(self.state_timeout_s) and self.state_timeout_s > 0):
            raise ConfigError("--state-timeout", self.state_timeout_s, "seconds > 0")
        if self.max_frames is not None and self.max_frames < 1:
            raise ConfigError("--max-frames", self.max_frames, "an integer >= 1")
        if self.duration_s is not None and not self.duration_s > 0:
            raise ConfigError("--duration", self.duration_s, "seconds > 0")
        if not (math.isfinite(self.delay_s) and 0 <= self.delay_s <= 60):
            raise ConfigError("--delay-ms", self.delay_s * 1000, "milliseconds in [0, 60000]")
        if self.delay_after < 0:
            raise ConfigError("--delay-after", self.delay_after, "an integer >= 0")


class _Inbox:
    """The triggers and robot states the bus delivers (on Zenoh's threads), for the loop.

    Keeps the newest robot state and the newest trigger not yet answered: a trigger that
    another supersedes before the camera took it is dropped (the servo has moved on),
    and so is one stamped no later than the last accepted (a duplicate or out of order).
    Triggers and states that do not verify under the rig `key` are dropped and counted.
    """

    def __init__(self, key: bytes) -> None:
        self._key = key
        self._cond = threading.Condition()
        self._trigger: Trigger | None = None
        self._trigger_ns = -1
        self.state: RobotState | None = None
        self.dropped: Counter[str] = Counter()

    def on_message(self, key: str, message: Message) -> None:
        now = time.time_ns()
        with self._cond:
            if isinstance(message, Trigger | RobotState) and not verify(message, self._key):
                self.dropped[f"a {type(message).__name__} not signed with the rig key"] += 1
                return
            if isinstance(message, Trigger):
                if message.stamp_ns > now + _FUTURE_NS:
                    self.dropped["trigger from the future"] += 1
                    return
                if message.stamp_ns <= self._trigger_ns:
                    self.dropped["stale trigger"] += 1
                    return
                if self._trigger is not None:
                    self.dropped["superseded trigger"] += 1
                self._trigger, self._trigger_ns = message, message.stamp_ns
            elif isinstance(message, RobotState):
                if message.stamp_ns > now + _FUTURE_NS:
                    self.dropped["state from the future"] += 1
                    return
                if self.state is not None and message.stamp_ns < self.state.stamp_ns:
                    self.dropped["stale state"] += 1
                    return
                self.state = message
            else:
                self.dropped[f"a {type(message).__name__} on {key}"] += 1
                return
            self._cond.notify_all()

    def take_trigger(self, timeout_s: float) -> Trigger | None:
        """The newest unanswered trigger, waiting up to `timeout_s` for one."""
        with self._cond:
            self._cond.wait_for(lambda: self._trigger is not None, timeout_s)
            trigger, self._trigger = self._trigger, None
            return trigger

    def wait_state(self, seq: int, timeout_s: float) -> RobotState | None:
        """The newest robot state if its seq is `seq` or later, waiting up to `timeout_s`."""
        with self._cond:
            if self._cond.wait_for(
                lambda: self.state is not None and self.state.seq >= seq, timeout_s
            ):
                return self.state
            return None


class _Delayed:
    """Publishes each message `delay_s` after it was handed over, in order, from a thread
    of its own (the camera goes on answering triggers meanwhile)."""

    def __init__(self, bus: Bus, delay_s: float) -> None:
        self.bus, self.delay_s = bus, delay_s
        self._queue: queue.Queue[tuple[float, str, Message] | None] = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="delayed", daemon=True)
        self._thread.start()

    def publish(self, key: str, message: Message) -> None:
        self._queue.put((time.monotonic() + self.delay_s, key, message))

    def close(self) -> None:
        """Send what is waiting, each when due (within `delay_s`); then stop."""
        self._queue.put(None)
        self._thread.join(timeout=self.delay_s + 5.0)

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            due, key, message = item
            time.sleep(max(0.0, due - time.monotonic()))
            self.bus.publish(key, message)


class CameraNode:
    """One camera on the bus: its source, its marks, its loop.

    Args:
        bus: the rig's bus (the caller closes it).
        source: the frames (the caller closes it).
        settings: name, image rate, limits.
        tracker: the marks (None: automatic marking with the default tracking).
    """

    def __init__(
        self,
        bus: Bus,
        source: Source,
        settings: CameraSettings,
        tracker: MarkTracker | None = None,
        *,
        key: bytes,
    ) -> None:
        self.bus, self.source, self.settings, self._key = bus, source, settings, key
        self.tracker = tracker or MarkTracker()
        self.seq = 0
        """Messages published so far (the next `Points.seq`)."""
        self.frames = 0
        """Frames captured and published so far (probe answers not counted)."""
        self.instance = secrets.randbits(63)
        """This start of the node (`Points.instance`): a restart numbers from 0 again."""
        self.inbox = _Inbox(key)
        self._problem: str | None = None
        self._image_at = -math.inf
        self._points_key = f"camera/{settings.name}/points"
        self._delayed: _Delayed | None = None
        self._image_key = f"camera/{settings.name}/image"
        if source.triggered:
            bus.subscribe("servo/trigger", self.inbox.on_message)
            bus.subscribe("robot/state", self.inbox.on_message)
        self.operator: OperatorTarget | None = None
        self._previewed: tuple[tuple[int, int], float] = ((-1, -1), -math.inf)  # state, when
        if settings.operator_marks:
            self.operator = OperatorTarget(settings.name, key)
            bus.subscribe(f"camera/{settings.name}/mark", self.operator.on_message)

    def run(self, stop: threading.Event | None = None) -> int:
        """Capture and publish until `stop`, the limits, or the source's end.

        Returns:
            0 (stopped or ended), 1 (the source failed: logged with its name).
        """
        stop = stop or threading.Event()
        s = self.settings
        end = math.inf if s.duration_s is None else time.monotonic() + s.duration_s
        mode = "triggered" if self.source.triggered else "free-running"
        log.info("camera %s: %s, %s", s.name, self.source.name, mode)
        try:
            while not stop.is_set() and time.monotonic() < end:
                if s.max_frames is not None and self.frames >= s.max_frames:
                    break
                if self.source.triggered:
                    self._answer(min(_POLL_S, max(end - time.monotonic(), 0.0)))
                elif not self._free():
                    log.info(
                        "camera %s: %s ended after %d frames", s.name, self.source.name, self.frames
                    )
                    break
        except SourceError as error:
            log.error("camera %s: %s", s.name, error)
            return 1
        finally:
            if self._delayed is not None:
                self._delayed.close()
        log.info(
            "camera %s: stopped after %d frames (dropped: %s; undecodable: %s)",
            s.name,
            self.frames,
            dict(self.inbox.dropped) or "none",
            dict(self.bus.stats.refused) or "none",
        )
        return 0

    def _free(self) -> bool:
        """Publish the source's next frame; False once it has ended."""
        capture = self.source.capture(None)
        if capture is None:
            return False
        self._publish(capture, -1)
        return True

    def _answer(self, wait_s: float) -> None:
        """Answer the newest trigger, if one comes within `wait_s`."""
        trigger = self.inbox.take_trigger(wait_s)
        if trigger is None:
            return
        if trigger.probe:  # who is there: answer, capture nothing
            seq = self._send_points(time.time_ns(), trigger.seq, (), 0, 0)
            self._preview(seq)
            return
        state = self.inbox.wait_state(trigger.state_seq, self.settings.state_timeout_s)
        if state is None:
            problem = f"no robot state {trigger.state_seq} or later within "
            problem += f"{self.settings.state_timeout_s:g} s"
            self._publish(Capture(time.time_ns(), problem=problem), trigger.seq)
            return
        if trigger.survey and self.tracker.frames == 0:  # the tool only; no marking yet
            capture = self.source.capture(state)
            if capture is not None:
                self._publish(capture, trigger.seq, survey_marks(capture))
            return
        if self.operator is not None and self.tracker.frames == 0:
            if not self.operator.wait(self.settings.state_timeout_s):
                log.warning(
                    "camera %s: no target mark came with the start within %g s (is the "
                    "servo started with --operator?): marking automatically",
                    self.settings.name,
                    self.settings.state_timeout_s,
                )
            self.tracker = self.operator.tracker(self.tracker)
        if self.source.mark_first and self.tracker.frames == 0:
            first = self.source.capture(state)  # an image of its own, as SceneWorld marks
            if first is not None and first.image is not None:
                self.tracker.mark(first.image)
        capture = self.source.capture(state)
        if capture is not None:
            self._publish(capture, trigger.seq)

    def _preview(self, seq: int) -> None:
        """With --operator-marks, before marking: an image to click in (a probe's answer
        captures it at the robot's latest state: when that state is new, else every 2 s;
        at most at --image-rate)."""
        state = self.inbox.state
        if self.operator is None or self.tracker.frames or state is None:
            return
        now = time.monotonic()
        if (state.seq, state.stamp_ns) == self._previewed[0] and now - self._previewed[1] < 2.0:
            return
        if not self._image_due():
            return
        self._previewed = ((state.seq, state.stamp_ns), now)
        capture = self.source.capture(state)
        if capture is not None and capture.image is not None:
            self._send_image(seq, capture.capture_ns, capture.image)

    def _marks(self, capture: Capture) -> Marks:
        if self.operator is not None and self.tracker.frames == 0 and capture.image is not None:
            if not (self.source.triggered or self.operator.decided):  # free-running: wait
                self._report("waiting for the operator's start (the target's mark)")
                return survey_marks(capture)  # the tool for a survey meanwhile
            self.tracker = self.operator.tracker(self.tracker)
        if capture.marks is not None:
            self._report(None)
            return capture.marks
        if capture.image is None:
            self._report(capture.problem or "no image")
            return Marks.invalid()
        try:
            marks = self.tracker.track(capture.image)
        except Exception as error:  # nothing in an image may stop the camera
            log.exception("camera %s: tracking failed", self.settings.name)
            self._report(f"tracking failed ({error})")
            return Marks.invalid()
        self._report(self.tracker.problem)
        return marks

    def _report(self, problem: str | None) -> None:
        """Log a problem when it starts and when it ends (not every frame)."""
        if problem != self._problem:
            name = self.settings.name
            if problem is None:
                log.info("camera %s: frame %d usable again", name, self.seq)
            else:
                log.warning("camera %s: frame %d: %s", name, self.seq, problem)
            self._problem = problem

    def _publish(self, capture: Capture, trigger: int, marks: Marks | None = None) -> None:
        marks = self._marks(capture) if marks is None else marks
        image = capture.image
        h, w = image.shape[:2] if image is not None else (0, 0)
        points = (
            _point("tool", marks.tool_px, marks.tool_valid, marks.tool_score),
            _point("target", marks.target_px, marks.target_valid, marks.target_score),
        )
        seq = self._send_points(capture.capture_ns, trigger, points, int(w), int(h))
        self.frames += 1
        if image is not None and self._image_due():
            self._send_image(seq, capture.capture_ns, image)

    def _send_points(
        self, capture_ns: int, trigger: int, points: tuple[TrackedPoint, ...], w: int, h: int
    ) -> int:
        """Publish one `Points` message; returns its seq."""
        seq, self.seq = self.seq, self.seq + 1
        message = Points(
            camera=self.settings.name,
            seq=seq,
            capture_ns=capture_ns,
            trigger=trigger,
            points=points,
            width=w,
            height=h,
            instance=self.instance,
        )
        message = sign(message, self._key)
        s = self.settings
        if s.delay_s > 0 and self.frames >= s.delay_after:
            if self._delayed is None:
                log.warning("camera %s: a fault: points go out %g ms late", s.name, s.delay_s * 1e3)
                self._delayed = _Delayed(self.bus, s.delay_s)
            self._delayed.publish(self._points_key, message)
        else:
            self.bus.publish(self._points_key, message)
        return seq

    def _image_due(self) -> bool:
        rate = self.settings.image_rate_hz
        now = time.monotonic()
        if rate <= 0 or now - self._image_at < 1.0 / rate:
            return False
        self._image_at = now
        return True

    def _send_image(self, seq: int, capture_ns: int, image: np.ndarray[Any, Any]) -> None:
        """Publish `image` as a signed JPEG preview (nothing if it does not encode)."""
        cv2 = import_cv2()
        bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
        ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, self.settings.jpeg_quality])
        if ok:
            preview = Image(
                camera=self.settings.name, seq=seq, capture_ns=capture_ns, jpeg=bytes(data)
            )
            self.bus.publish(self._image_key, sign(preview, self._key))


def _point(name: str, px: np.ndarray[Any, Any], valid: bool, score: float) -> TrackedPoint:
    return TrackedPoint(name, float(px[0]), float(px[1]), bool(valid), float(score))


# --- the command --------------------------------------------------------------------------


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The camera node's options (and the network's)."""
    parser.add_argument("--name", required=True, help="the camera's name, unique in the rig")
    parser.add_argument("--source", required=True, metavar="SPEC", help=f"the frames: {SPECS}")
    parser.add_argument(
        "--index", type=int, default=0, metavar="J", help="scene/pinhole: camera j (default 0)"
    )
    parser.add_argument(
        "--seed", type=int, default=1, help="scene/pinhole: the rig's noise seed (default 1)"
    )
    parser.add_argument(
        "--config",
        type=Path,
        help="scene TOML ([scene] for the scene source, [tracking] for every image source)",
    )
    marks = parser.add_argument_group("marking (default: automatic, in the first full view)")
    marks.add_argument(
        "--mark-tool",
        type=numbers(2, "U,V pixels"),
        metavar="U,V",
        help="the tool point in the first image, px",
    )
    marks.add_argument(
        "--mark-target",
        type=numbers(2, "U,V pixels"),
        metavar="U,V",
        help="the target point in the first image, px",
    )
    marks.add_argument(
        "--mark-size",
        type=int,
        default=15,
        metavar="PX",
        help="the given marks' size, px (default 15)",
    )
    pinhole = parser.add_argument_group("pinhole source")
    pinhole.add_argument(
        "--target-mm",
        type=numbers(3, "X,Y,Z in mm"),
        default=(0.0, 0.0, 0.0),
        metavar="X,Y,Z",
        help="the target point, task frame (default 0,0,0)",
    )
    pinhole.add_argument(
        "--noise-px",
        type=float,
        default=float(np.sqrt(5.0)),
        help="pixel noise σ (default √5, the paper's)",
    )
    out = parser.add_argument_group("output and limits")
    out.add_argument(
        "--image-rate",
        type=float,
        default=1.0,
        metavar="HZ",
        help="JPEG images per second on camera/NAME/image (0: none; default 1)",
    )
    out.add_argument("--jpeg-quality", type=int, default=80, metavar="Q", help="1-100 (80)")
    out.add_argument(
        "--state-timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="triggered: wait this long for the robot state asked for (1 s)",
    )
    out.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")
    out.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    out.add_argument(
        "--operator-marks",
        action="store_true",
        help="the target where the operator clicked, with a servo started with --operator "
        "(triggered: previews before the run; free-running: no marking before the start)",
    )
    fault = parser.add_argument_group("faults (for the rig's fault tests)")
    fault.add_argument(
        "--delay-ms",
        type=float,
        default=0.0,
        metavar="MS",
        help="publish every Points MS late, with its true capture time (default 0)",
    )
    fault.add_argument(
        "--delay-after",
        type=int,
        default=0,
        metavar="N",
        help="... from the N-th captured frame on (default 0: from the start)",
    )
    add_network_arguments(parser)


@contextlib.contextmanager
def _stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT and SIGTERM set `stop` (in the main thread; elsewhere nothing changes)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    for sig in previous:
        signal.signal(sig, lambda *_: stop.set())
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def run(args: argparse.Namespace, stop: threading.Event | None = None) -> int:
    """Run a camera node as `args` say, until `stop`, a signal, a limit or the source's end.

    Raises:
        ConfigError: a bad option.
        SourceError: the source cannot be opened.
    """
    settings = CameraSettings(
        args.name,
        args.image_rate,
        args.jpeg_quality,
        args.state_timeout,
        args.max_frames,
        args.duration,
        args.delay_ms / 1000.0,
        args.delay_after,
        args.operator_marks,
    )
    manual = None
    if (args.mark_tool is None) != (args.mark_target is None):
        raise ConfigError(
            "--mark-tool/--mark-target", (args.mark_tool, args.mark_target), "both or neither"
        )
    if args.mark_tool is not None:
        manual = ManualMarks(args.mark_tool, args.mark_target, args.mark_size)
    config = None
    if args.config is not None:
        from ..scene.config import load_demo_config

        config = load_demo_config(args.config)
    key = load_key(args.key_file)  # refused before any source opens
    network = network_from_args(args)
    stop = stop or threading.Event()
    with _stop_on_signals(stop):
        source = open_source(
            args.source, args.index, args.seed, config, args.target_mm, args.noise_px
        )
        try:
            with Bus(network) as bus:
                tracker = MarkTracker(config.tracking if config else None, manual)
                return CameraNode(bus, source, settings, tracker, key=key).run(stop)
        finally:
            source.close()
