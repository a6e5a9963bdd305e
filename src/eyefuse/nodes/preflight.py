"""`eyefuse node servo --task check`: ask the rig before anything moves.

The servo node waits for the robot and every camera (as for a run), takes one frame, and
asks the robot about each of the procedure's test moves, both ways (`check` commands:
the robot node's workspace box, the arm's reach, the UR controller's safety limits;
`NetworkWorld.can_move`), besides the procedure's own workspace box. Nothing moves. It
prints what it found and writes preflight.json to --out:

- per camera: whether it sees the tool and the target, and where;
- the robot: where it says the tool is, whether that lies in the procedure's box, the
  repeatability it states;
- per test move: which ways the servo could make it (+, −) and, where not, why (the
  box, or the robot's reason);
- the goal as configured (the hole + the goal offset Δc): whether the robot says it can
  move the tool there from the start along a straight line, and why not;
- `ready`: at least two cameras see both marks, the start lies in the box, every test
  move can be made one way at least, and the robot can reach the configured goal;
  `problems` lists what is missing otherwise.

The servo decides the same way when it runs (a test move possible one way only is made
that way; docs/safety.md, "Moves the robot cannot make"); the check only says so before.
What it cannot tell: whether the correction moves towards the target will be reachable
(they depend on the estimate, and the hole's configured position is only roughly where
the hole is), and whether a camera that sees both marks now keeps them in view along the
way.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..core.safety import inside_box

if TYPE_CHECKING:
    from ..scene.config import DemoConfig
    from .world import NetworkWorld

__all__ = ["Preflight", "TestMoveCheck", "preflight"]

MIN_CAMERAS = 2
"""Cameras that must see both marks: the fusion of two views determines a 3D move."""


def _triple(values: Any) -> list[float]:
    return [round(float(v), 2) for v in np.asarray(values, dtype=float).reshape(3)]


@dataclass(frozen=True)
class TestMoveCheck:
    """One test move asked about both ways.

    Attributes:
        move_mm: the test move d_i, task frame, mm.
        plus: whether +d_i can be made from the start (the box and the robot agree).
        minus: the same for −d_i.
        why_not_plus: why +d_i cannot ("" where it can).
        why_not_minus: why −d_i cannot.
    """

    move_mm: list[float]
    plus: bool
    minus: bool
    why_not_plus: str
    why_not_minus: str

    @property
    def ways(self) -> str:
        """ "+", "−", "±" or "neither"."""
        return {(True, True): "±", (True, False): "+", (False, True): "−"}.get(
            (self.plus, self.minus), "neither"
        )


@dataclass(frozen=True)
class Preflight:
    """What the rig answered before the run (`preflight`).

    Attributes:
        cameras: name -> {"tool": seen, "target": seen, "tool_px", "target_px"} (pixels
            None where not seen).
        position_mm: where the robot says the tool is, task frame, mm.
        inside_box: whether that lies in the procedure's workspace box.
        repeatability_mm: what the robot states (the servo's default where it states none).
        test_moves: one per test move.
        goal_mm: the configured goal, hole + Δc, task frame, mm.
        goal_reachable: whether the robot says it can move the tool there from the start.
        why_not_goal: why not ("" where it can).
        problems: what keeps the run from starting as configured (empty: ready).
    """

    cameras: dict[str, dict[str, Any]]
    position_mm: list[float]
    inside_box: bool
    repeatability_mm: float
    test_moves: list[TestMoveCheck]
    goal_mm: list[float]
    goal_reachable: bool
    why_not_goal: str
    problems: list[str]

    @property
    def ready(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        data = asdict(self)
        data["ready"] = self.ready
        for move, check in zip(data["test_moves"], self.test_moves, strict=True):
            move["ways"] = check.ways
        return data

    def text(self) -> str:
        """The printout: cameras, robot, test moves, the verdict."""
        lines = ["camera   tool  target"]
        for name, seen in self.cameras.items():
            tool, target = ("yes" if seen[k] else "NO" for k in ("tool", "target"))
            lines.append(f"{name:8s} {tool:5s} {target}")
        box = "inside" if self.inside_box else "OUTSIDE"
        lines.append(f"robot at {self.position_mm} mm ({box} the procedure's box)")
        lines.append("test move (mm)          ways  why not")
        for c in self.test_moves:
            why = "; ".join(
                f"{sign}: {reason}"
                for sign, reason in (("+", c.why_not_plus), ("−", c.why_not_minus))
                if reason
            )
            lines.append(f"{c.move_mm!s:23s} {c.ways:5s} {why}".rstrip())
        goal = "reachable" if self.goal_reachable else f"NOT reachable: {self.why_not_goal}"
        lines.append(f"goal {self.goal_mm} mm (hole + offset): {goal}")
        if self.ready:
            lines.append("ready: the run can start as configured")
        else:
            lines.append("NOT ready: " + "; ".join(self.problems))
        return "\n".join(lines)


def _ask(world: NetworkWorld, delta: Any) -> tuple[bool, str]:
    """Whether the robot says it can move the tool by `delta` (3,) mm from where it is,
    and why not ("" where it can)."""
    if bool(world.can_move(np.asarray(delta, dtype=float)[None], np.ones(1, dtype=bool))[0]):
        return True, ""
    return False, world.cannot_reason


def preflight(world: NetworkWorld, config: DemoConfig) -> Preflight:
    """Ask the rig `world` (ready: `wait_ready` returned) what the run of `config` needs,
    moving nothing: one frame, a `check` of each test move both ways and of the move
    to the configured goal."""
    safety = config.procedure.safety()
    D = config.procedure.servo_config().D
    frame = world.observe()
    cameras = {}
    for j, name in enumerate(world.cameras):
        tool, target = bool(frame.tool_valid[0, j]), bool(frame.target_valid[0, j])
        cameras[name] = {
            "tool": tool,
            "target": target,
            "tool_px": [float(x) for x in frame.tool_px[0, j]] if tool else None,
            "target_px": [float(x) for x in frame.target_px[0, j]] if target else None,
        }
    position = world.position_mm()  # (1, 3)
    moves = []
    for d in D.T:
        (plus, why_plus), (minus, why_minus) = (
            _ask(world, s * d)
            if inside_box(position + s * d, safety)[0]
            else (False, "the target leaves the procedure's workspace box")
            for s in (1.0, -1.0)
        )
        moves.append(TestMoveCheck(_triple(d), plus, minus, why_plus, why_minus))
    goal = np.asarray(config.scene.hole_mm, float) + np.asarray(config.procedure.goal_offset_mm)
    reach, why_not_goal = _ask(world, goal - position[0])
    problems = []
    both = [n for n, c in cameras.items() if c["tool"] and c["target"]]
    if len(both) < MIN_CAMERAS:
        problems.append(
            f"{len(both)} camera(s) see both the tool and the target "
            f"({', '.join(both) or 'none'}); at least {MIN_CAMERAS} must"
        )
    inside = bool(inside_box(position, safety)[0])
    if not inside:
        problems.append(f"the tool at {_triple(position)} mm is outside the procedure's box")
    for c in moves:
        if c.ways == "neither":
            problems.append(f"the test move {c.move_mm} mm can be made neither way")
    if not reach:
        problems.append(f"the robot cannot reach the goal {_triple(goal)} mm: {why_not_goal}")
    if world.stop_reason:
        problems.append(f"the robot was stopped: {world.stop_reason}")
    return Preflight(
        cameras, _triple(position), inside, float(world.repeatability_mm), moves,
        _triple(goal), reach, why_not_goal, problems,
    )  # fmt: skip
