"""`eyefuse demo --ui`: the simulated rig of `demo --nodes`, run from the operator's page.

The servo node starts with `--operator` (it waits for the page's START) and
`--survey-mm` (the operator's SURVEY before it, for marking the target in one view), the
camera nodes
with `--operator-marks` (previews to click in; the target where the operator clicked)
and `--image-rate` the page's image rate. The page runs in this process: it holds the
rig key the launcher made, so its STOP is a signed `Halt` this process sends the robot
node itself. The run differs from `demo --nodes`' run of the same seed: the previews
advance the simulated cameras' noise, and the operator's clicks are the targets.
"""

from __future__ import annotations

import signal
import socket
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from types import FrameType

from ..errors import EyefuseError
from ..nodes.launch import Launcher
from ..nodes.rig import SimulatedRig, free_endpoint
from ..nodes.schema import new_key
from ..nodes.transport import Bus, Network
from ..scene.config import load_demo_config
from .app import PageSettings, make_app
from .control import Control
from .marking import EpipolarSuggester
from .server import PageServer, check_binding
from .view import RigView

__all__ = ["CAMERA_NICE", "RunningRig", "UiDemo", "run_ui_demo", "ui_rig"]

CAMERA_NICE = 10
"""The simulated camera nodes' added niceness: on one machine their rendering (Mesa's
llvmpipe, every core) would otherwise delay the robot node's and the page's handling
of a STOP by tens of ms on a busy machine (on a real rig they are other machines)."""


@dataclass(frozen=True)
class UiDemo:
    """How `demo --ui` serves and runs.

    Attributes:
        host: the page's address (loopback unless `token`).
        port: its port (0: a free one).
        token: the page's token (None: none; only on loopback).
        image_hz: images per camera per second.
        operator_wait_s: how long the servo waits for START.
        linger_s: how long the page stays up after the servo ended (None: until Ctrl-C).
        robot_pace: the simulated arm's moves take this many times their simulated time
            (1: real time, as the operator would see a real arm move; `--scene-pace`).
        survey_mm: the servo's --survey-mm: the survey the operator may ask for before the
            start, for marking the target in one view (None: no survey; a click per camera).
    """

    host: str = "127.0.0.1"
    port: int = 8765
    token: str | None = None
    image_hz: float = 5.0
    operator_wait_s: float = 3600.0
    linger_s: float | None = None
    robot_pace: float = 1.0
    survey_mm: float | None = 100.0


def _wait_listening(endpoint: str, timeout_s: float) -> None:
    """Until the hub's TCP endpoint accepts connections."""
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    end = time.monotonic() + timeout_s
    while True:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                return
        except OSError:
            if time.monotonic() > end:
                raise EyefuseError(f"the servo node did not listen on {endpoint} in time") from None
            time.sleep(0.1)


def _terminate(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt(signal.Signals(signum).name)


@dataclass
class RunningRig:
    """The simulated rig's nodes and the page serving it (`ui_rig`).

    Attributes:
        rig: the nodes.
        launcher: their processes (`wait("servo", ...)`, `kill("cam2")`).
        server: the page's server (`url`).
        view: what the page shows.
        control: what it does.
        out: where summary.json, rig.mcap and the logs go.
    """

    rig: SimulatedRig
    launcher: Launcher
    server: PageServer
    view: RigView
    control: Control
    out: Path


@contextmanager
def ui_rig(
    config: Path | None = None,
    out_dir: str | Path = "out/demo-ui",
    seed: int = 1,
    method: str | None = None,
    page: UiDemo | None = None,
) -> Iterator[RunningRig]:
    """The rig's nodes started (the servo waiting for START) and the page serving; on
    leaving, the page stops and every node is stopped (no process is left behind)."""
    page = page or UiDemo()
    check_binding(page.host, page.token)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_cameras = load_demo_config(config).scene.n_cameras
    key = new_key()
    servo_args: tuple[str, ...] = ("--operator", "--operator-wait-s", str(page.operator_wait_s))
    servo_args += ("--record", str(out / "rig.mcap"), *(("--method", method) if method else ()))
    if page.survey_mm is not None:
        servo_args += ("--survey-mm", str(page.survey_mm))
    rig = SimulatedRig(
        n_cameras=n_cameras,
        seed=seed,
        config=config,
        endpoint=free_endpoint(),
        servo_args=servo_args,
        camera_args=("--operator-marks", "--image-rate", str(page.image_hz)),
        robot_args=("--scene-pace", str(page.robot_pace)),  # the operator watches it move
    )
    with Launcher(out / "logs", key=key) as launcher:
        launcher.start(rig.servo(out))
        _wait_listening(rig.endpoint, 60.0)
        with Bus(Network(rig.rig, connect=(rig.endpoint,))) as bus:
            view = RigView(bus, rig.camera_names, image_hz=page.image_hz, key=key)
            control = Control(bus, key, view)
            settings = PageSettings(token=page.token, endpoints=(rig.endpoint,))
            app = make_app(view, control, settings, EpipolarSuggester(view))
            server = PageServer(app, page.host, page.port).start()
            try:
                launcher.start(rig.robot())
                for j in range(n_cameras):  # rendering yields the CPU to the robot's halt
                    launcher.start(replace(rig.camera(j), nice=CAMERA_NICE))
                yield RunningRig(rig, launcher, server, view, control, out)
            finally:
                server.stop()


def run_ui_demo(
    config: Path | None = None,
    out_dir: str | Path = "out/demo-ui",
    seed: int = 1,
    method: str | None = None,
    page: UiDemo | None = None,
    on_ready: Callable[[str], None] = print,
) -> str:
    """Start the rig and the page; return once the servo ended (and the page lingered).

    Args:
        config: the scene TOML (None: the defaults).
        out_dir: summary.json, rig.mcap and the nodes' logs go here.
        seed: the cameras' noise seed.
        method: the procedure (None: the config's).
        page: how the page serves.
        on_ready: called with the page's address once it serves, and with the ending.

    Returns:
        A short account of the run.
    """
    page = page or UiDemo()
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        with ui_rig(config, out_dir, seed, method, page) as running:
            suffix = "#token=<the token>" if page.token else ""
            url = running.server.url + suffix
            on_ready(f"the operator's page of rig '{running.rig.rig}': {url}")
            code = running.launcher.wait("servo", page.operator_wait_s + 600.0)
            ending = _account(running.out, code)
            on_ready(ending)
            _linger(page.linger_s)
    finally:
        signal.signal(signal.SIGTERM, previous)
    return ending


def _account(out: Path, code: int) -> str:
    import json

    path = out / "summary.json"
    if not path.is_file():
        return f"the servo exited with code {code} and wrote no summary (see {out / 'logs'})"
    s = json.loads(path.read_text(encoding="utf-8"))
    inserted = {True: "; peg inserted", False: "; NOT inserted", None: ""}[s.get("inserted")]
    stopped = f"; {s['stop_reason']}" if s.get("stop_reason") else ""
    return (
        f"the run ended: {s['status']} after {s['iterations']} iterations, residual "
        f"{s['residual_mm']:.2f} mm (the robot's report){inserted}{stopped}; servo exit "
        f"status {code}; wrote {path}"
    )


def _linger(linger_s: float | None) -> None:
    """Keep the page up after the run (None: until Ctrl-C or SIGTERM)."""
    if linger_s is not None:
        time.sleep(max(0.0, linger_s))
        return
    print("the page stays up until Ctrl-C", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
