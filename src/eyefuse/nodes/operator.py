"""The servo node's side of the operator's page (`eyefuse.ui`): live status, start, pause.

`LiveStatus` publishes a `ServoStatus` on `servo/status` at every event of the run: each
test move, each correction iteration (the estimate d_e, its uncertainty, the cameras'
weights and use, the goal's image), the insertion, a pause, the end. It sees the run
through two thin wrappers and nothing else: `LiveEstimator` hands every `update` on to
the procedure's estimator and keeps its frame and estimate; `OperatorWorld` hands every
move on to the rig and publishes what it carries. Neither changes a number the servo
computes (the wrappers return what they are given), so a run with the status on issues
the same commands as one without (`tests/ui/test_operator.py`).

`OperatorChannel` takes the operator's signed `Operator` actions on `operator/command`:
with `--operator` the servo waits for "start" (probing the cameras meanwhile, so that
camera nodes started with `--operator-marks` send preview images to click in), sends
each camera the target the operator clicked (`TargetMark`), and holds before the next
move while paused. A "survey" before the start (a servo with --survey-mm) makes the
survey's moves there and then (`nodes.survey`), and the servo waits for the start again.
Stopping the arm is not the servo's business: the page sends the robot node a signed
`Halt` itself, and the servo stops at its next move when the robot says it halted
(`nodes.world`).

The camera use shown is what the estimate's weights and the frame's validity say
("in_use", "unseen", "weighed_out"); the camera monitor's finer states (rejected,
isolated, blind) are in summary.json's `health` after the run, since the servo loop
hands them to no one during it.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Literal

import numpy as np

from ..core.estimators.base import Estimate, Estimator, Frame
from ..errors import ConfigError, EyefuseError
from ..world import Observation, WorldWrapper
from .schema import (
    Message,
    Operator,
    OperatorMark,
    RobotState,
    ServoStatus,
    TargetMark,
    sign,
    verify,
)
from .transport import Bus

__all__ = ["LiveEstimator", "LiveStatus", "OperatorChannel", "OperatorWorld", "StartRefused"]

log = logging.getLogger(__name__)

Phase = Literal["waiting", "survey", "test_moves", "coarse", "fine", "inserting", "paused", "done"]
_NAN3 = (math.nan, math.nan, math.nan)
_MAX_AGE_NS = 30_000_000_000  # an operator action stamped longer ago than this is refused


class StartRefused(EyefuseError):
    """The operator did not start the run within the time allowed, or the robot halted."""


def _triple(values: Any) -> tuple[float, float, float]:
    a = np.asarray(values, dtype=float).reshape(-1)
    return (float(a[0]), float(a[1]), float(a[2])) if a.size >= 3 else _NAN3


class LiveStatus:
    """Publishes the servo's `ServoStatus` on `servo/status`.

    Once `start`ed, `publish` only builds the message and queues it; a thread of its own
    sends what is queued every `interval_s`, in order, so that the servo's thread never
    waits on the transport for the page (on a busy machine a publication that wakes the
    transport's threads can cost the caller milliseconds: `benchmarks/bench_ui.py`).
    `close` sends what is left and stops the thread. Not started, `publish` sends at once.

    Args:
        bus: the servo's bus.
        servo_id: the servo's id.
        cameras: the camera names in the servo's order.
        goal_mm: (3,) the configured goal (hole + dc), mm.
        enabled: publish (False: the wrappers only hand on, for the benchmark).
        interval_s: how often the thread sends what is queued, s.
        sign: signs each status before it is sent (`NetworkWorld.sign`: a page holding
            the rig key shows only verified ones), in the sending thread, not the servo's;
            None: sent unsigned.
    """

    def __init__(
        self,
        bus: Bus,
        servo_id: str,
        cameras: Sequence[str],
        goal_mm: Any = _NAN3,
        enabled: bool = True,
        interval_s: float = 0.05,
        sign: Callable[[ServoStatus], ServoStatus] | None = None,
    ) -> None:
        self.bus, self.servo_id, self.cameras = bus, servo_id, tuple(cameras)
        self.goal_mm, self.enabled = _triple(goal_mm), enabled
        self.seq = 0
        self.iteration = 0
        self.retests = -1  # sets of test moves the estimator was told of, less the first
        self.frame: Frame | None = None  # the last estimate's, until its move is made
        self.estimate: Estimate | None = None
        self.observation: Observation | None = None
        self.publish_ns = 0  # the servo thread's time in `publish` (the benchmark reads it)
        self._last: dict[str, Any] = {}  # the last estimate's fields, until the next
        self.interval_s = interval_s
        self._sign = sign
        self._outbox: deque[ServoStatus] = deque()
        self._stop = threading.Event()
        self._sender: threading.Thread | None = None

    def start(self) -> LiveStatus:
        """Send from a thread of its own from now on."""
        if self._sender is None and self.enabled:
            self._sender = threading.Thread(target=self._send, name="status", daemon=True)
            self._sender.start()
        return self

    def close(self) -> None:
        """Send what is queued; stop the thread."""
        if self._sender is not None:
            self._stop.set()
            self._sender.join(timeout=5.0)
            self._sender = None
        self._drain()

    def _send(self) -> None:
        while not self._stop.wait(self.interval_s):
            self._drain()

    def _drain(self) -> None:
        while self._outbox:
            message = self._outbox.popleft()
            try:
                self._send_one(message)
            except Exception:  # the session closing: the page misses the last status
                log.debug("status not sent", exc_info=True)
                return

    def _send_one(self, message: ServoStatus) -> None:
        self.bus.publish("servo/status", message if self._sign is None else self._sign(message))

    def publish(
        self, phase: Phase, world: Any = None, command_mm: Any = None, **extra: Any
    ) -> None:
        """Send one status: `phase`, with the last estimate's numbers where there is one."""
        if not self.enabled:
            return
        t0 = time.perf_counter_ns()
        self.seq += 1
        if self.frame is not None and self.estimate is not None:  # a new estimate
            self._last = self._estimate_fields(self.frame, self.estimate)
        fields = dict(self._last)
        if world is not None:
            fields["position_mm"] = _triple(world.position_mm())
        if command_mm is not None:
            fields["command_mm"] = _triple(command_mm)
        message = ServoStatus(
            servo=self.servo_id,
            seq=self.seq,
            stamp_ns=time.time_ns(),
            phase=phase,
            iteration=self.iteration,
            cameras=self.cameras,
            goal_mm=self.goal_mm,
            **(fields | extra),
        )
        if self._sender is not None:
            self._outbox.append(message)
        else:
            self._send_one(message)
        self.publish_ns += time.perf_counter_ns() - t0

    def _estimate_fields(self, frame: Frame, est: Estimate) -> dict[str, Any]:
        weights = np.asarray(frame.weights, dtype=float)[0]
        seen = (
            np.asarray(self.observation.valid)[0]
            if self.observation is not None
            else np.isfinite(frame.tool_px[0]).all(axis=-1)
        )
        states = tuple(
            "in_use" if w > 0 else ("weighed_out" if ok else "unseen")
            for w, ok in zip(weights, seen, strict=True)
        )
        sigma = math.nan
        if est.covariance_mm2 is not None:
            trace = float(np.trace(np.asarray(est.covariance_mm2)[0]))
            sigma = math.sqrt(trace) if trace >= 0 else math.nan
        goal = np.asarray(frame.goal_px, dtype=float)[0]
        return {
            "error_mm": _triple(np.asarray(est.error_mm)[0]),
            "sigma_mm": sigma,
            "weights": tuple(float(w) for w in weights),
            "states": states,
            "goal_px": tuple((float(u), float(v)) for u, v in goal),
        }

    @property
    def phase(self) -> Phase:
        """The approach's phase: coarse with the first test moves' H, fine after new ones."""
        return "coarse" if self.retests <= 0 else "fine"


class LiveEstimator(Estimator):
    """The procedure's estimator, handing every call on; keeps the last frame and estimate
    for `LiveStatus` (it returns the inner estimator's estimate unchanged).

    Args:
        inner: the estimator the procedure made.
        live: the status to tell.
    """

    def __init__(self, inner: Estimator, live: LiveStatus) -> None:
        self.inner, self.live = inner, live

    def __getattr__(self, name: str) -> Any:
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    def reset(self, n_runs: int, n_cameras: int) -> None:
        self.inner.reset(n_runs, n_cameras)
        self.live.retests = -1

    def new_test_moves(self, H: Any, D: Any, moved_mm: Any, goal_shift_px: Any) -> None:
        self.inner.new_test_moves(H, D, moved_mm, goal_shift_px)
        self.live.retests += 1
        self.live.frame = self.live.estimate = None

    def update(self, frame: Frame) -> Estimate:
        estimate = self.inner.update(frame)
        self.live.frame, self.live.estimate = frame, estimate
        return estimate


class OperatorWorld(WorldWrapper):
    """The rig as the servo sees it, publishing each move's status and holding while the
    operator paused.

    A move made right after an estimate is the iteration's correction (its status has the
    estimate); any other is a test move. A pause holds before the next move, with the
    heartbeats going on, until "resume" or until the robot reports it halted (the move is
    then refused by the rig without being sent).

    Args:
        world: the rig (`NetworkWorld`; `guarded_move` for the insertion).
        live: the status.
        channel: the operator's actions (None: no pause).
    """

    def __init__(self, world: Any, live: LiveStatus, channel: OperatorChannel | None = None):
        super().__init__(world)
        self.live, self.channel = live, channel

    def observe(self) -> Observation:
        seen = self.world.observe()
        self.live.observation = seen
        return seen

    def move(self, delta_mm: Any, active: Any) -> None:
        self._hold()
        live = self.live
        if live.frame is not None:  # the correction after an estimate
            live.iteration += 1
            live.publish(live.phase, self.world, delta_mm)
            live.frame = None
        else:
            live.publish("test_moves", self.world, delta_mm)
        self.world.move(delta_mm, active)

    def guarded_move(self, delta_mm: Any, force_n: float) -> Any:
        self._hold()
        self.live.publish("inserting", self.world, delta_mm)
        world: Any = self.world
        return world.guarded_move(delta_mm, force_n)

    def _hold(self) -> None:
        channel = self.channel
        if channel is None or not channel.paused:
            return
        log.warning("paused by the operator")
        while channel.wait_resumed(0.5) is False:
            self.live.publish("paused", self.world)
        log.info("resumed by the operator")


class OperatorChannel:
    """The operator's signed actions on `operator/command`, and the robot's halts.

    Actions signed with another key, stamped more than 30 s ago or ahead, or with a seq
    not above the sender's last are refused (logged, counted in `refused`).

    Args:
        bus: the servo's bus.
        key: the rig key.
        cameras: the servo's camera names (marks for others are refused).
    """

    def __init__(self, bus: Bus, key: bytes, cameras: Sequence[str]) -> None:
        self.bus, self._key, self.cameras = bus, key, tuple(cameras)
        self._cond = threading.Condition()
        self._last_seq = -1
        self.started: Operator | None = None
        self.surveys = 0  # "survey" actions taken (each asks for one survey)
        self.paused = False
        self.halted = ""  # the robot's reason once it reported halted or a fault
        self.refused: list[str] = []
        bus.subscribe("operator/command", self._on_action)
        bus.subscribe("robot/state", self._on_state)

    def _on_action(self, key: str, message: Message) -> None:
        why = self._refusal(message)
        with self._cond:
            if why:
                self.refused.append(why)
                log.warning("refused an operator action: %s", why)
                return
            assert isinstance(message, Operator)
            self._last_seq = message.seq
            if message.action == "start" and self.started is None:
                self.started = message
            elif message.action == "survey" and self.started is None:
                self.surveys += 1
            elif message.action == "pause":
                self.paused = True
            elif message.action == "resume":
                self.paused = False
            self._cond.notify_all()

    def _refusal(self, message: Message) -> str:
        if not isinstance(message, Operator):
            return f"a {type(message).__name__} on operator/command"
        if not verify(message, self._key):
            return f"an unsigned or badly signed {message.action!r}"
        if abs(time.time_ns() - message.stamp_ns) > _MAX_AGE_NS:
            return f"a {message.action!r} stamped {message.stamp_ns}, not within 30 s of now"
        if message.seq <= self._last_seq:
            return f"a {message.action!r} with seq {message.seq} <= {self._last_seq} (a replay?)"
        for mark in message.marks:
            if mark.camera not in self.cameras:
                return f"a mark for camera {mark.camera!r}, not one of {list(self.cameras)}"
            if not (math.isfinite(mark.u) and math.isfinite(mark.v)) or min(mark.u, mark.v) < 0:
                return f"a mark ({mark.u}, {mark.v}) px: pixels must be finite and >= 0"
        return ""

    def _on_state(self, key: str, message: Message) -> None:
        if not isinstance(message, RobotState) or not verify(message, self._key):
            return
        if message.status in ("halted", "fault"):
            with self._cond:
                if not self.halted:
                    self.halted = message.reason or message.status
                self.paused = False  # nothing to hold for: the next move is refused
                self._cond.notify_all()

    def wait_resumed(self, timeout_s: float) -> bool:
        """Whether the pause ended (resumed, or the robot halted) within `timeout_s`."""
        with self._cond:
            return self._cond.wait_for(lambda: not self.paused, timeout_s)

    def wait_start(
        self,
        world: Any,
        live: LiveStatus,
        timeout_s: float,
        survey: Any = None,
    ) -> tuple[OperatorMark, ...]:
        """Wait for the operator's "start"; meanwhile probe the cameras every 0.5 s (their
        previews) and publish "waiting", and make the survey each time the operator asks
        for one (`survey`, a `nodes.survey.Survey`: called to survey, `republish`ed while
        waiting; None: this servo makes none, a request is logged and ignored).
        Then send every camera its `TargetMark` (NaN where the operator clicked none: that
        camera marks the target automatically).

        Returns:
            The operator's marks.

        Raises:
            StartRefused: no start within `timeout_s`, or the robot halted meanwhile.
        """
        if not 0 < timeout_s <= 86_400:
            raise ConfigError("--operator-wait-s", timeout_s, "seconds in (0, 86400]")
        end = time.monotonic() + timeout_s
        log.info("waiting for the operator's start (at most %.0f s)", timeout_s)
        surveyed = 0
        while True:
            with self._cond:
                started, halted, asked = self.started, self.halted, self.surveys
            if halted:
                raise StartRefused(f"the robot halted before the start: {halted}")
            if started is not None:
                break
            if asked > surveyed:
                surveyed = asked
                if survey is None:
                    log.warning("the operator asked for a survey: this servo makes none")
                else:
                    survey()
                continue
            if survey is not None:
                survey.republish()
            if time.monotonic() > end:
                raise StartRefused(f"the operator did not start the run within {timeout_s:g} s")
            world.probe()
            live.publish("waiting", world)
            with self._cond:
                self._cond.wait(timeout=0.5)
        clicked = {m.camera: (m.u, m.v) for m in started.marks}
        for name in self.cameras:  # NaN: mark automatically (a free-running camera waits)
            px = clicked.get(name, (math.nan, math.nan))
            self.bus.publish(
                f"camera/{name}/mark",
                sign(TargetMark(camera=name, px=px, stamp_ns=time.time_ns()), self._key),
            )
        log.info(
            "started by the operator; target marked in %s",
            ", ".join(m.camera for m in started.marks) or "no camera (automatic marking)",
        )
        return started.marks
