"""The scene driver: the MuJoCo PUMA 560 of `eyefuse.scene`, without its cameras.

The arm is built and started exactly as `SceneWorld` builds it (the same MJCF, the peg
vertical, the tool point at `start_mm` after inverse kinematics from `Q_SEED`, settled),
so a camera node that renders the scene at the joints this driver reports
(`RobotState.joints`, the whole `qpos`) sees what `SceneWorld` would. A move is
`Arm.move_by` (a straight set-point path, then settling); a guarded move is
`Arm.guarded_move` along the delta's direction for at most its length. Speeds are in
simulated time; a move takes as much wall time as the physics needs, or, with
`--scene-pace K` (the operator's page: a person watches and may press STOP), K times as
long as it takes in simulated time (paced between physics steps; K = 1: real time). A
halt is checked between physics steps (`Arm.interrupted`): the arm holds where it is.
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..._optional import import_mujoco
from ...errors import ConfigError
from ...scene.arm import Q_SEED, Arm, IKError
from ...scene.config import DemoConfig, SceneConfig, load_demo_config
from ...scene.frames import R_TASK, task_to_world, world_to_task
from ...scene.mjcf import build_mjcf
from ...servo.test_moves import DEFAULT_REPEATABILITY_MM
from .base import DriverError, MoveKind, as_delta

__all__ = ["INSERT_TRAVEL_MM", "SceneDriver", "add_arguments", "from_args", "workspace_box"]

FloatArray = NDArray[np.float64]

INSERT_TRAVEL_MM = 120.0
"""The insertion's longest travel (`SceneWorld.insert`'s), mm."""

INSERT_START_MARGIN_MM = 20.0
"""How far below the goal the insertion may start: the approach stops near the goal, not
on it (its stopping rule's few millimetres; the demo's approach ends 0.3 mm low)."""


def workspace_box(config: DemoConfig) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The robot node's default box for the scene: the procedure's, deepened for the insertion.

    The procedure's box keeps the ball above the cube while the servo approaches; the
    insertion is a guarded move straight down, of up to `INSERT_TRAVEL_MM`, from where
    the approach stopped near the goal (hole + dc), so the box's z reaches that far below
    the goal and `INSERT_START_MARGIN_MM` more. (A guarded move is judged by its whole
    travel: the robot node refuses one that would leave the box if nothing stopped it.)
    """
    lo = tuple(config.procedure.workspace_min_mm)
    hi = list(config.procedure.workspace_max_mm)
    goal_z = config.scene.hole_mm[2] + config.procedure.goal_offset_mm[2]
    hi[2] = max(hi[2], goal_z + INSERT_TRAVEL_MM + INSERT_START_MARGIN_MM)
    return lo, tuple(hi)


class SceneDriver:
    """The simulated PUMA as a `Driver`.

    Its encoders are exact, but its moves are not: inverse kinematics and settling leave
    the tool point within about a micrometre of the commanded one, so it states the
    servo's default repeatability (`DEFAULT_REPEATABILITY_MM`), as the in-process
    `SceneWorld`, which states none, is judged by; stating 0 would make the motion check
    stop the first test move for a 0.0005 mm difference.

    Args:
        config: the scene (its arm, hole and start; the cameras are not rendered here).
        guarded_speed_mm_s: the set-point speed of a guarded move, mm/s.
        pace: wall seconds per simulated second during moves (0: unpaced).
    """

    name = "scene"
    repeatability_mm = DEFAULT_REPEATABILITY_MM

    def __init__(
        self, config: SceneConfig, guarded_speed_mm_s: float = 20.0, pace: float = 0.0
    ) -> None:
        if not (0.0 <= pace <= 100.0):
            raise ConfigError("--scene-pace", pace, "wall seconds per simulated second in [0, 100]")
        mj = import_mujoco()
        self.config = config
        self.model = mj.MjModel.from_xml_string(build_mjcf(config))
        self.data = mj.MjData(self.model)
        self.arm = Arm(mj, self.model, self.data)
        self.arm.orientation = R_TASK.copy()  # peg down, tool axes along the task axes
        start_w = task_to_world(config.start_mm, config.task_origin_mm)
        self.arm.reset(self.arm.ik(start_w, Q_SEED))
        self.arm.settle()
        self.guarded_speed_mm_s = guarded_speed_mm_s
        self._halted = threading.Event()
        self.pace = float(pace)
        self._paced_from = (0.0, 0.0)  # (simulated, wall) time the move started
        self.arm.interrupted = self._interrupted if pace > 0 else self._halted.is_set

    def _interrupted(self) -> bool:
        """Between two physics steps: wait until the wall clock has caught up with the
        simulation (a halt ends the wait at once); whether to stop."""
        sim0, wall0 = self._paced_from
        ahead = self.pace * (float(self.data.time) - sim0) - (time.monotonic() - wall0)
        if ahead > 0:
            self._halted.wait(ahead)
        return self._halted.is_set()

    def _pace(self) -> None:
        self._paced_from = (float(self.data.time), time.monotonic())

    def position_mm(self) -> FloatArray:
        return world_to_task(self.arm.tool_point_m(), self.config.task_origin_mm)

    def move(self, delta_mm: FloatArray) -> None:
        delta = as_delta(delta_mm)
        if self._halted.is_set():
            return
        self._pace()
        try:
            self.arm.move_by(R_TASK @ delta / 1000.0)
        except IKError as error:
            raise DriverError(str(error)) from None

    def guarded_move(self, delta_mm: FloatArray, force_n: float) -> float:
        delta = as_delta(delta_mm)
        length = float(np.linalg.norm(delta))
        if length == 0.0:
            raise DriverError("a guarded move needs a direction: the delta is 0 mm long")
        if self._halted.is_set():
            return float(self.arm.contact_force_n())
        self._pace()
        try:
            result = self.arm.guarded_move(
                R_TASK @ (delta / length),
                length / 1000.0,
                force_n,
                speed_m_s=self.guarded_speed_mm_s / 1000.0,
            )
        except IKError as error:
            raise DriverError(str(error)) from None
        return float(result.force_n)

    def reach_problem(self, delta_mm: FloatArray) -> str | None:
        delta = as_delta(delta_mm)
        if self.arm.can_move_by(R_TASK @ delta / 1000.0):
            return None
        target = np.round(self.position_mm() + delta, 2).tolist()
        return f"the arm cannot reach {target} mm along a straight line (inverse kinematics)"

    def speed_mm_s(self, delta_mm: FloatArray, kind: MoveKind) -> float:
        return self.guarded_speed_mm_s if kind == "guarded" else self.arm.speed_m_s * 1000.0

    def halt(self) -> None:
        self._halted.set()

    def resume(self) -> None:
        self._halted.clear()

    def joints(self) -> tuple[float, ...]:
        return tuple(float(q) for q in self.data.qpos)

    def close(self) -> None:
        self.halt()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The scene driver's options."""
    group = parser.add_argument_group("--driver scene")
    group.add_argument(
        "--config",
        type=Path,
        metavar="TOML",
        help="the demo's TOML file (its [scene]; default: the defaults of examples/scene.toml)",
    )
    group.add_argument(
        "--scene-pace",
        type=float,
        default=0.0,
        metavar="K",
        help="a move takes K times its simulated time on the wall clock (1: real time; "
        "default 0: as fast as it computes)",
    )


def from_args(args: argparse.Namespace) -> SceneDriver:
    """The scene driver the options describe.

    Raises:
        ConfigError: the config file is unreadable or holds a bad value.
    """
    return SceneDriver(load_demo_config(args.config).scene, pace=args.scene_pace)
