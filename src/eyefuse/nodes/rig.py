"""The simulated rig as separate processes: what `eyefuse demo --nodes` starts.

`SimulatedRig` names the nodes of a rig on one machine — the servo (the hub), the robot
(the MuJoCo PUMA, or the kinematic point arm) and one camera node per camera (rendering the
scene's camera j, or a pinhole camera) — and `run_rig` starts them with a fresh rig key
through `Launcher`, waits for the servo to finish and stops the others. Every node gets
the same seed and configuration as the in-process demo, so the servo sees the images the
in-process `SceneWorld` renders, and ends where it ends.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from ..errors import EyefuseError
from .launch import Launcher, NodeSpec
from .schema import new_key

__all__ = ["RigFailed", "SimulatedRig", "free_endpoint", "run_rig"]


class RigFailed(EyefuseError):
    """The rig's servo did not finish with a summary; the message holds its log's tail."""


def free_endpoint() -> str:
    """A loopback TCP endpoint on a port free at the moment of asking."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


@dataclass(frozen=True)
class SimulatedRig:
    """The nodes of a simulated rig on this machine.

    Attributes:
        n_cameras: camera nodes cam0..cam{J-1} (the scene config's cameras for `scene`).
        source: "scene" (camera j of the MuJoCo scene, rendered at the robot's joints) or
            "pinhole" (a simulated pinhole camera, no images).
        driver: "scene" (the MuJoCo PUMA) or "kinematic" (a point arm).
        seed: the image-noise seed, as `eyefuse demo --seed`.
        config: the scene TOML every node reads (None: the defaults).
        rig: the rig's name (its key prefix).
        endpoint: the hub's endpoint (the servo listens; the others connect).
        frame_deadline_ms: the servo's `--frame-deadline-ms`. The simulated rig renders
            every camera on the servo's own cores, so under load a frame comes later than
            the servo node's default 500 ms (meant for cameras with computers of their own)
            allows; a frame missed in two cameras at a test move leaves H undetermined and
            the servo refuses to move. 2000 ms keeps the simulated rig deterministic on a
            loaded two-core machine; the fault tests set shorter ones.
        servo_args: more arguments of the servo node (e.g. --record FILE, --method).
        robot_args: more arguments of the robot node.
        camera_args: more arguments of every camera node.
    """

    n_cameras: int = 3
    source: Literal["scene", "pinhole"] = "scene"
    driver: Literal["scene", "kinematic"] = "scene"
    seed: int = 1
    config: Path | None = None
    rig: str = "demo"
    endpoint: str = "tcp/127.0.0.1:7447"
    frame_deadline_ms: float = 2000.0
    servo_args: tuple[str, ...] = ()
    robot_args: tuple[str, ...] = ()
    camera_args: tuple[str, ...] = ()

    @property
    def camera_names(self) -> list[str]:
        return [f"cam{j}" for j in range(self.n_cameras)]

    def _common(self, hub: bool) -> list[str]:
        args = ["--rig", self.rig, "--listen" if hub else "--connect", self.endpoint]
        if self.config is not None:
            args += ["--config", str(self.config)]
        return args

    def servo(self, out: Path) -> NodeSpec:
        """The servo node, writing summary.json into `out`."""
        args = ["node", "servo", *self._common(hub=True), "--out", str(out)]
        args += ["--cameras", ",".join(self.camera_names)]
        args += ["--frame-deadline-ms", f"{self.frame_deadline_ms:g}", *self.servo_args]
        return NodeSpec("servo", tuple(args))

    def robot(self) -> NodeSpec:
        """The robot node."""
        args = ["node", "robot", "--driver", self.driver, *self._common(hub=False)]
        return NodeSpec("robot", (*args, *self.robot_args))

    def camera(self, j: int) -> NodeSpec:
        """Camera node j."""
        args = ["node", "camera", "--name", f"cam{j}", "--source", self.source]
        args += ["--index", str(j), "--seed", str(self.seed), *self._common(hub=False)]
        return NodeSpec(f"cam{j}", (*args, *self.camera_args), essential=False)

    def nodes(self, out: Path) -> list[NodeSpec]:
        """Every node, the hub first."""
        return [self.servo(out), self.robot(), *(self.camera(j) for j in range(self.n_cameras))]


def run_rig(
    rig: SimulatedRig,
    out: Path,
    timeout_s: float = 600.0,
    launcher: Launcher | None = None,
    extra: Sequence[NodeSpec] = (),
) -> tuple[int, dict[str, Any]]:
    """Start `rig`'s nodes, wait for the servo to finish, stop the rest.

    Args:
        rig: the nodes.
        out: the servo's summary.json goes here; the nodes' logs into out/logs.
        timeout_s: the longest the servo may take.
        launcher: a launcher to use (the fault tests keep it to kill nodes); None: a new
            one with a fresh rig key, stopped on return.
        extra: more nodes to start after the rig's.

    Returns:
        The servo's exit status and its summary.json.

    Raises:
        RigFailed: the servo wrote no summary (its log's tail in the message).
    """
    out = Path(out)
    own = launcher is None
    launcher = launcher or Launcher(out / "logs", key=new_key())
    try:
        for spec in [*rig.nodes(out), *extra]:
            launcher.start(spec)
        code = launcher.wait("servo", timeout_s)
    finally:
        if own:
            launcher.stop()
    summary_path = out / "summary.json"
    if not summary_path.is_file():
        raise RigFailed(
            f"the rig's servo exited with code {code} and wrote no {summary_path}:\n"
            + launcher.tail("servo")
        )
    summary: dict[str, Any] = json.loads(summary_path.read_text(encoding="utf-8"))
    return code, summary
