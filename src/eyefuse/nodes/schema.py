"""The messages the nodes exchange: versioned msgspec structs, MessagePack on the wire.

Every message is a tagged struct (`type` names it) carrying the schema version `v`.
`decode` refuses anything else (bytes that are not MessagePack, an unknown type, a wrong
version, a missing or mistyped field) with a `SchemaError` naming what was wrong; it
never raises anything else, so a node that receives garbage logs it, counts it and goes on.

Every message a node acts on is signed (`Signed`): commands, heartbeats and halts, the
operator's actions, the robot's state, the servo's triggers and target marks, the
cameras' points, the survey's calibrations (the page suggests targets from them) and the
servo's status (the operator decides on what it shows), and the cameras' image previews
(the operator marks the target in them, and the page matches the mark into the other views
from them).
`sign(message, key)` puts an HMAC-SHA256 of the message's encoding (with an empty
`signature`) into `signature`; a node acts only on what `verify(message, key)`
accepts, so a process that does not hold the rig's key can neither move the arm nor feed
the servo pixels or positions. The key is 32 random bytes per rig (`new_key`), given to
every node in a file or in the environment, never on a command line. Not signed: what is
only recorded (`Frame`, the servo's account of each frame).

Times are `time.time_ns()` of the machine that stamped them (nanoseconds since the epoch);
between machines they are comparable only as well as the clocks are synchronised (NTP or
PTP; `docs/nodes.md`). Positions are in the robot's task frame, mm, as in `World`.

| key (under `eyefuse/<rig>/`) | message | from → to |
|---|---|---|
| `camera/<name>/points` | `Points` | camera → servo, recorder |
| `camera/<name>/image` | `Image` | camera → viewers (a low rate) |
| `servo/trigger` | `Trigger` | servo → triggered cameras |
| `servo/frame` | `Frame` | servo → recorder (what the servo used) |
| `robot/command` | `Command` | servo → robot |
| `robot/heartbeat` | `Heartbeat` | servo → robot |
| `robot/halt` | `Halt` | servo or operator → robot |
| `robot/state` | `RobotState` | robot → servo, cameras, recorder |
| `servo/status` | `ServoStatus` | servo → the operator's page (one per event) |
| `operator/command` | `Operator` | the operator's page → servo (signed) |
| `camera/<name>/mark` | `TargetMark` | servo → camera (the operator's click) |
| `servo/survey` | `SurveyStatus` | servo → the operator's page (the survey, the calibrations) |
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
from typing import Literal, TypeVar

import msgspec

from ..errors import EyefuseError

__all__ = [
    "SCHEMA_VERSION",
    "Command",
    "Frame",
    "Halt",
    "Heartbeat",
    "Image",
    "Message",
    "Operator",
    "OperatorMark",
    "Points",
    "RobotState",
    "SchemaError",
    "ServoStatus",
    "SurveyCamera",
    "SurveyStatus",
    "TargetMark",
    "TrackedPoint",
    "Trigger",
    "decode",
    "encode",
    "new_key",
    "sign",
    "verify",
]

SCHEMA_VERSION = 2
"""Bumped on every change a node of the previous version would misread. 2 (2026-12-25):
the "check" kind of `Command` and `RobotState.feasible` (a version-1 robot node cannot
decode a check; a version-1 recording's servo asked none, so it would not replay)."""


class SchemaError(EyefuseError):
    """A message that is not one of this schema's (garbage, unknown type, wrong version)."""


class _Message(msgspec.Struct, frozen=True, tag_field="type", kw_only=True):
    v: int = SCHEMA_VERSION


class TrackedPoint(msgspec.Struct, frozen=True):
    """One tracked point in one image.

    Attributes:
        name: which point ("tool", "target").
        u: column, px (right), NaN where not found.
        v: row, px (down), NaN where not found.
        valid: the tracker found the point in this image.
        score: the tracker's match score (normalised correlation, 1 is perfect).
    """

    name: str
    u: float
    v: float
    valid: bool
    score: float = math.nan


class Points(_Message, frozen=True, tag="points"):
    """The points one camera tracked in one image.

    Attributes:
        camera: the camera's name (unique in the rig).
        seq: message sequence number of this camera instance, from 0, +1 per message
            (per captured frame, and per answer to a probe).
        capture_ns: when the image was captured (exposure), `time.time_ns()`.
        trigger: the `Trigger.seq` this frame answers (-1: free-running camera).
        points: the tracked points.
        width: image width, px.
        height: image height, px.
        instance: random per start of the camera node: a new instance numbers its frames
            from 0 again (a restarted camera is not taken for one sending old frames).
        signature: as in `Command`.
    """

    camera: str
    seq: int
    capture_ns: int
    trigger: int
    points: tuple[TrackedPoint, ...]
    width: int = 0
    height: int = 0
    instance: int = 0
    signature: bytes = b""


class Image(_Message, frozen=True, tag="image"):
    """One camera image for viewing (JPEG), sent at a low rate.

    Attributes:
        camera: the camera's name.
        seq: the frame's sequence number (as in `Points`).
        capture_ns: capture time, `time.time_ns()`.
        jpeg: the JPEG-encoded image.
        signature: as in `Command` (a page that holds the rig key shows and matches only
            images that verify: a forged image must not be where the operator marks).
    """

    camera: str
    seq: int
    capture_ns: int
    jpeg: bytes
    signature: bytes = b""


class Trigger(_Message, frozen=True, tag="trigger"):
    """The servo asks triggered cameras for one frame.

    Attributes:
        seq: trigger sequence number, +1 per request.
        state_seq: the `RobotState.seq` the frame must show (the arm has settled there).
        stamp_ns: when the servo sent it.
        probe: only asks who is there: a camera answers at once with `Points` holding no
            points and captures nothing (a simulated camera's noise stream, like a real
            camera's exposure count, advances only with the frames the servo uses).
        survey: a frame of the survey (`nodes.survey`): a camera that has not marked yet
            answers with the tool found by its colour and no target, and does not mark.
        signature: as in `Command`.
    """

    seq: int
    state_seq: int
    stamp_ns: int
    probe: bool = False
    survey: bool = False
    signature: bytes = b""


class Command(_Message, frozen=True, tag="command"):
    """A relative Cartesian move for the robot node to execute.

    Attributes:
        seq: command sequence number of this servo, strictly increasing.
        servo: the sending servo's id.
        deadline_ns: the robot refuses the command after this time, `time.time_ns()`.
        delta_mm: (3,) move of the tool point, task frame, mm.
        kind: "move" (a Cartesian move, then settle), "guarded" (move along `delta_mm`
            until the contact force exceeds `force_n` or the whole delta is travelled) or
            "check" (move nothing; answer whether the robot would make the move `delta_mm`
            from where it is now: `RobotState.feasible`; the servo asks before each test
            move, `World.can_move`).
        force_n: the contact force that ends a guarded move, N.
        signature: HMAC-SHA256 of the message with an empty signature (`sign`).
    """

    seq: int
    servo: str
    deadline_ns: int
    delta_mm: tuple[float, float, float]
    kind: Literal["move", "guarded", "check"] = "move"
    force_n: float = 0.0
    signature: bytes = b""


class Heartbeat(_Message, frozen=True, tag="heartbeat"):
    """The servo is alive; the robot halts when these stop (its watchdog).

    Attributes:
        servo: the servo's id.
        seq: heartbeat sequence number.
        stamp_ns: when it was sent.
        signature: as in `Command`.
    """

    servo: str
    seq: int
    stamp_ns: int
    signature: bytes = b""


class Halt(_Message, frozen=True, tag="halt"):
    """Stop the arm now and execute nothing more until a new servo pairs.

    Attributes:
        servo: who asks (a servo's id, or "operator").
        seq: sequence number of the sender.
        stamp_ns: when it was sent.
        reason: why, for the log.
        signature: as in `Command`.
    """

    servo: str
    seq: int
    stamp_ns: int
    reason: str = ""
    signature: bytes = b""


class RobotState(_Message, frozen=True, tag="robot_state"):
    """Where the robot says it is, published after each command has settled.

    Attributes:
        seq: state sequence number, +1 per published state.
        stamp_ns: when it was published.
        settled_ns: when the arm came to rest at `position_mm` (frames captured earlier
            may show it moving).
        position_mm: (3,) tool point from the encoders, task frame, mm.
        command_seq: the last command this state answers (-1: none yet).
        servo: the id of the servo whose command `command_seq` is ("": none; "?": a
            command whose signature did not verify, its sender unknown), so that a servo
            never takes the robot's answer to another sender's command for its own.
        status: "ready" (executed, at rest), "refused" (not executed: `reason`),
            "halted" (stopped by a halt or the watchdog), "fault" (the driver failed).
        reason: why a command was refused, or what halted or failed.
        force_n: the contact force at rest (a guarded move's end), N (NaN: no sensor).
        joints: the joint positions (the simulated rig's cameras render them), rad.
        paired: the servo whose commands the robot executes ("": none; a servo pairs
            with its first signed heartbeat).
        repeatability_mm: the arm's stated repeatability (ISO 9283 RP), mm, for the
            servo's motion check (`World.repeatability_mm`; NaN: not stated).
        feasible: in the answer to a "check" command, whether the robot would make its
            move now (False: `reason` says why not: the workspace box, the arm's reach or
            the controller's safety limits); nothing moved either way. True otherwise.
        signature: as in `Command`.
    """

    seq: int
    stamp_ns: int
    settled_ns: int
    position_mm: tuple[float, float, float]
    command_seq: int = -1
    servo: str = ""
    status: Literal["ready", "refused", "halted", "fault"] = "ready"
    reason: str = ""
    force_n: float = math.nan
    joints: tuple[float, ...] = ()
    paired: str = ""
    repeatability_mm: float = math.nan
    feasible: bool = True
    signature: bytes = b""


class Frame(_Message, frozen=True, tag="frame"):
    """What the servo fed its loop for one `observe()`: the record replay re-runs.

    Attributes:
        seq: observe() call number, from 0.
        state_seq: the robot state the frame follows.
        cameras: (J,) camera names in the servo's order.
        used: (J,) the `Points.seq` used per camera (-1: none in time: invalid).
        tool_px: (J, 2) tool pixels as the loop saw them (NaN where invalid).
        target_px: (J, 2) target pixels.
        tool_valid: (J,) tool validity.
        target_valid: (J,) target validity.
        position_mm: (3,) the robot's position the servo read with this frame.
        complete_ns: when the frame's last camera message arrived at the servo.
        repeatability_mm: the arm's repeatability the servo's motion check uses, mm (the
            robot's `RobotState.repeatability_mm`, NaN: not stated, the default applies).
    """

    seq: int
    state_seq: int
    cameras: tuple[str, ...]
    used: tuple[int, ...]
    tool_px: tuple[tuple[float, float], ...]
    target_px: tuple[tuple[float, float], ...]
    tool_valid: tuple[bool, ...]
    target_valid: tuple[bool, ...]
    position_mm: tuple[float, float, float]
    complete_ns: int
    repeatability_mm: float = math.nan


# --- the operator's page (`eyefuse.ui`): additions of version 1 ------------------------------


class ServoStatus(_Message, frozen=True, tag="servo_status"):
    """What the servo is doing, for the operator's page (`nodes.operator.LiveStatus`).

    Attributes:
        servo: the servo's id.
        seq: status sequence number, +1 per message.
        stamp_ns: when it was sent.
        phase: "waiting" (for the operator's start), "survey" (its moves, before the
            start), "test_moves", "coarse" (before the new test moves near the target),
            "fine", "inserting", "paused", "done".
        iteration: correction iterations so far.
        error_mm: (3,) the estimated remaining error d_e = m - g, mm (NaN: none yet).
        sigma_mm: its uncertainty, sqrt(trace of its covariance), mm (NaN: the estimator
            keeps none).
        cameras: (J,) the camera names in the servo's order.
        weights: (J,) each camera's weight in the last estimate (0: not used).
        states: (J,) each camera's use in the last estimate: "in_use", "unseen" (no valid
            points) or "weighed_out" (seen, weight 0: rejected, isolated or blind).
        goal_px: (J, 2) the goal's image (target + the image of dc), px, NaN where unknown.
        position_mm: (3,) where the robot reported the tool point, mm.
        command_mm: (3,) the last commanded move, mm (NaN: none yet).
        goal_mm: (3,) the configured goal (hole + dc), task frame, mm (NaN: not known).
        message: a line for the operator ("" none), e.g. why the servo stopped.
        signature: as in `Command` (a page that holds the rig key shows only a status
            that verifies: a forged "done" or error must not reach the operator).
    """

    servo: str
    seq: int
    stamp_ns: int
    phase: Literal[
        "waiting", "survey", "test_moves", "coarse", "fine", "inserting", "paused", "done"
    ]
    iteration: int = 0
    error_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    sigma_mm: float = math.nan
    cameras: tuple[str, ...] = ()
    weights: tuple[float, ...] = ()
    states: tuple[str, ...] = ()
    goal_px: tuple[tuple[float, float], ...] = ()
    position_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    command_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    goal_mm: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    message: str = ""
    signature: bytes = b""


class OperatorMark(msgspec.Struct, frozen=True):
    """The target as the operator clicked it in one camera's image.

    Attributes:
        camera: the camera's name.
        u: column, px (right).
        v: row, px (down).
    """

    camera: str
    u: float
    v: float


class Operator(_Message, frozen=True, tag="operator"):
    """An operator's action on the servo, from the operator's page (signed: the page holds
    the rig key; stopping the arm is a `Halt` to the robot, not this).

    Attributes:
        action: "start" (with the marks), "pause" (after the move in progress), "resume",
            or "survey" (before the start: the survey's moves, `nodes.survey`).
        seq: sequence number of the sender.
        stamp_ns: when it was sent.
        marks: the target clicked per camera (cameras not named mark automatically).
        signature: as in `Command`.
    """

    action: Literal["start", "pause", "resume", "survey"]
    seq: int
    stamp_ns: int
    marks: tuple[OperatorMark, ...] = ()
    signature: bytes = b""


class TargetMark(_Message, frozen=True, tag="target_mark"):
    """The servo tells a camera where the operator marked the target in its image.

    A camera node started with `--operator-marks` takes it before it marks (its first
    frame of the run): the target's template is cut at `px` instead of at the detected
    annulus. A camera that has marked already ignores it.

    Attributes:
        camera: the camera's name.
        px: (u, v) the target, px (column right, row down).
        stamp_ns: when the servo sent it.
        signature: as in `Command`.
    """

    camera: str
    px: tuple[float, float]
    stamp_ns: int
    signature: bytes = b""


class SurveyCamera(msgspec.Struct, frozen=True):
    """One camera as the survey calibrated it (`core.selfcal.CameraModel`'s fields).

    Attributes:
        camera: its name.
        seen: survey frames in which its tool was found.
        rms_px: the calibration's reprojection rms, px (NaN: none).
        reason: why it was not calibrated ("" it was).
        P: (12,) the projection matrix row by row, on points relative to the survey's
            start, mm -> undistorted px (empty: not calibrated).
        k: (2,) radial distortion; c: (2,) its centre, px; scale_px: its radius unit.
    """

    camera: str
    seen: int = 0
    rms_px: float = math.nan
    reason: str = ""
    P: tuple[float, ...] = ()
    k: tuple[float, float] = (0.0, 0.0)
    c: tuple[float, float] = (0.0, 0.0)
    scale_px: float = 1.0


class SurveyStatus(_Message, frozen=True, tag="survey_status"):
    """The survey's progress and, once done, every camera's calibration (`nodes.survey`).

    Attributes:
        servo: the servo's id.
        seq: +1 per message.
        stamp_ns: when it was sent.
        stage: "available" (the servo surveys on the operator's request, `steps` frames),
            "moving" (frame `step` of `steps`), "done" (back at the start, the cameras
            calibrated or not, each says), "failed" (`reason`: the survey stopped).
        step: survey frames taken so far.
        steps: survey frames in all.
        cameras: per camera, its calibration (empty while moving).
        settled_ns: done: when the robot settled back at the start (images captured
            since show the pose the models are calibrated about).
        reason: why the survey failed ("" it did not).
        signature: as in `Command` (a page that holds the rig key suggests targets only
            from calibrations that verify).
    """

    servo: str
    seq: int
    stamp_ns: int
    stage: Literal["available", "moving", "done", "failed"]
    step: int = 0
    steps: int = 0
    cameras: tuple[SurveyCamera, ...] = ()
    settled_ns: int = 0
    reason: str = ""
    signature: bytes = b""


Message = (
    Points
    | Image
    | Trigger
    | Command
    | Heartbeat
    | Halt
    | RobotState
    | Frame
    | ServoStatus
    | Operator
    | TargetMark
    | SurveyStatus
)

_encoder = msgspec.msgpack.Encoder()
_decoder = msgspec.msgpack.Decoder(Message)


class _Header(msgspec.Struct):
    v: int = -1
    type: str = ""


_header = msgspec.msgpack.Decoder(_Header)


def encode(message: Message) -> bytes:
    """The message as MessagePack bytes."""
    return _encoder.encode(message)


def decode(data: bytes | bytearray | memoryview) -> Message:
    """The message in `data`.

    Raises:
        SchemaError: not MessagePack, not a map, an unknown `type`, a `v` other than
            `SCHEMA_VERSION`, or a field missing or of the wrong type; the message says
            which.
    """
    try:
        header = _header.decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as error:
        raise SchemaError(f"not an eyefuse message ({error})") from None
    if header.v != SCHEMA_VERSION:
        raise SchemaError(
            f"schema version {header.v} of a {header.type or 'untyped'!r} message is not "
            f"accepted: this node speaks version {SCHEMA_VERSION} (update the older node)"
        )
    try:
        return _decoder.decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError) as error:
        raise SchemaError(f"malformed {header.type!r} message: {error}") from None


Signed = (
    Command
    | Heartbeat
    | Halt
    | Operator
    | RobotState
    | Trigger
    | TargetMark
    | Points
    | SurveyStatus
    | ServoStatus
    | Image
)
"""The messages a node acts on only if they verify under the rig key."""
S = TypeVar(
    "S",
    Command,
    Heartbeat,
    Halt,
    Operator,
    RobotState,
    Trigger,
    TargetMark,
    Points,
    SurveyStatus,
    ServoStatus,
    Image,
)


def new_key() -> bytes:
    """A fresh random rig key (32 bytes)."""
    return secrets.token_bytes(32)


def _mac(message: Signed, key: bytes) -> bytes:
    unsigned = msgspec.structs.replace(message, signature=b"")
    return hmac.new(key, encode(unsigned), hashlib.sha256).digest()


def sign(message: S, key: bytes) -> S:
    """`message` with its HMAC-SHA256 under `key` in `signature`."""
    return msgspec.structs.replace(message, signature=_mac(message, key))


def verify(message: Signed, key: bytes) -> bool:
    """Whether `message` was signed with `key` and not changed since (constant time)."""
    return hmac.compare_digest(message.signature, _mac(message, key))
