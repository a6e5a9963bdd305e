"""The operator's actions, sent from the page's own process with the rig key.

Stop is a signed `Halt` to the robot node on `robot/halt`, published by this process the
moment the page's request arrives: the robot halts the arm (interrupting a move in
progress), unpairs the servo and executes nothing more from it, and answers with a
"halted" `RobotState`, which `RigView` records as the confirmation. It does not go
through the servo, which may be busy or hung. Start, pause, resume and survey are signed
`Operator` actions for the servo (`nodes.operator.OperatorChannel`).

Every message is stamped with `time.time_ns()` and numbered with it too, so that the
numbers grow across restarts of the page (the servo and the robot refuse a number or a
stamp not above the last).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any, Literal

from ..errors import ConfigError
from ..nodes.schema import Halt, Operator, OperatorMark, sign
from ..nodes.transport import Bus
from .view import RigView

__all__ = ["OPERATOR", "Control", "NoKey", "parse_marks"]

OPERATOR = "operator"
"""The sender's name in the page's halts (`Halt.servo`)."""


class NoKey(ConfigError):
    """The page was started without the rig key: it can show the rig but not stop it."""

    def __init__(self) -> None:
        super().__init__(
            "--key-file", "", "the rig key, so that the page can stop the arm and start the run"
        )


def parse_marks(marks: Any, cameras: Sequence[str] | None = None) -> tuple[OperatorMark, ...]:
    """The page's `{camera: [u, v]}` as marks.

    Raises:
        ConfigError: not a mapping of names to two finite pixels >= 0, or a camera not
            among `cameras`.
    """
    if marks is None:
        return ()
    if not isinstance(marks, Mapping):
        raise ConfigError("marks", marks, "an object {camera: [u, v]}")
    out = []
    for name, px in marks.items():
        if cameras is not None and name not in cameras:
            raise ConfigError("marks", name, f"a camera of the rig: {list(cameras)}")
        ok = isinstance(px, Sequence) and len(px) == 2
        ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in px)
        if not ok or not all(math.isfinite(x) and x >= 0 for x in px):
            raise ConfigError(f"marks.{name}", px, "[u, v]: two finite pixels >= 0")
        out.append(OperatorMark(str(name), float(px[0]), float(px[1])))
    return tuple(out)


class Control:
    """Signs and sends the operator's actions.

    Args:
        bus: the UI process's bus.
        key: the rig key (None: view only; every action raises `NoKey`).
        view: where the halt is recorded (its confirmation).
    """

    def __init__(self, bus: Bus, key: bytes | None, view: RigView) -> None:
        if key is not None and len(key) != 32:
            raise ConfigError("key", "<hidden>", "the 32-byte rig key")
        self.bus, self._key, self.view = bus, key, view
        self._lock = threading.Lock()
        self._last = 0

    @property
    def can_act(self) -> bool:
        return self._key is not None

    def _stamp(self) -> int:
        """A `time.time_ns()` above the last one used (seq and stamp of the next message)."""
        with self._lock:
            self._last = max(time.time_ns(), self._last + 1)
            return self._last

    def stop(self, reason: str = "the operator pressed STOP") -> int:
        """Send the robot a signed `Halt` now.

        Returns:
            When it was sent, `time.time_ns()`.
        """
        if self._key is None:
            raise NoKey()
        stamp = self._stamp()
        halt = Halt(servo=OPERATOR, seq=stamp, stamp_ns=stamp, reason=reason)
        self.bus.publish("robot/halt", sign(halt, self._key))
        self.view.halt_sent(stamp, reason)
        return stamp

    def act(
        self,
        action: Literal["start", "pause", "resume", "survey"],
        marks: Sequence[OperatorMark] = (),
    ) -> int:
        """Send the servo a signed `Operator` action; returns its stamp."""
        if self._key is None:
            raise NoKey()
        if action not in ("start", "pause", "resume", "survey"):
            raise ConfigError("action", action, "start, pause, resume, survey or stop")
        stamp = self._stamp()
        message = Operator(action=action, seq=stamp, stamp_ns=stamp, marks=tuple(marks))
        self.bus.publish("operator/command", sign(message, self._key))
        return stamp
