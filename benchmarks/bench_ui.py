"""What the operator page's live view costs the servo loop.

    python benchmarks/bench_ui.py [--runs 3] [--json FILE] [--no-browser] [--browser-nice N]
                                  [--image-rate HZ] [--servo-cpu N] [--robot-pace K]
                                  [--browser-idle] [--light-client]

The simulated rig of `eyefuse demo --nodes` (servo, the MuJoCo robot unpaced, three
rendering camera nodes; OS processes on loopback) runs the same seed `--runs` times in
each of two configurations, alternating:

  without   the servo publishes no status (--no-status); the cameras send a JPEG a
            second (`demo --nodes`' default); no page.
  with      the servo publishes its status at every event; the cameras send 5 JPEG a
            second (`--image-rate`); the page's server runs in this process (RigView,
            uvicorn) and, unless --no-browser, headless Chromium shows the page over the
            WebSocket.

Both start with `--operator` and are started by a signed START from this process once
ready (the browser has loaded the page), so both run the same procedure on the same
images: the same commands, the same number of frames. The servo's iteration time is its
approach's wall time per frame (seconds.servo / frames in summary.json); the direct cost
is the time the servo spends publishing its status (summary.json's `network.status`,
measured around each publication in the servo's process). Prints per configuration the
median over the runs, and the relative difference; `--json` writes every run.

The camera nodes, the robot, the page's process and the browser share this machine's
cores, so the figure includes what they take from the servo; on a real rig the cameras
are other machines. A loaded machine (other jobs) widens the spread: the load average is
printed with the figures. `--browser-nice N` runs the browser's processes at that nice
value, as an operator would start a browser that shares its machine with the rig
(`nice -n 19 chromium ...`): it then takes what the rig leaves.

`--servo-cpu N` stands for a rig whose cameras and operator are other machines, as far as
one machine can: the servo node and the page's server (this process) run on CPU N alone,
the robot, the camera nodes and the browser on the other CPUs (Linux affinity, set for
every thread of each process; the same in both configurations). What the live view then
adds to the servo's iteration is what it costs the servo's computer; the cameras' JPEG
encoding and the browser's rendering land on the cores that stand for the cameras'
machines and the operator's. `--browser-idle` runs the browser's threads under SCHED_IDLE,
so that there it takes only what the cameras and the robot leave: with `--servo-cpu` the
closest this machine comes to a browser on another computer (what remains of its cost,
the caches and wake-ups it shares with the rig, is an upper bound of the real one).

`--light-client` replaces the browser by a client that asks the page's server for what
the page asks (every snapshot on the WebSocket, every image it announces, over HTTP) and
draws nothing: the server does all its work for an operator, while the operator's
computer's own work (decoding and drawing) is left out, as it is for a browser on another
computer. With `--servo-cpu` it runs on the other CPUs under SCHED_IDLE.
`--browser-with-servo` puts the browser on the servo's CPU instead: the operator at the
servo's computer, the cameras elsewhere.

`--robot-pace K` paces the simulated arm (the robot node's `--scene-pace`: a move takes K
times its simulated time, 1: real time, as `eyefuse demo --ui` runs it for the operator to
watch; default 0, unpaced: a move takes only the physics' wall time, so the iteration is
as short as this machine allows and the page's share of it as large as it gets).

Besides the medians it prints the paired cost: each round runs *without* and *with* back
to back (in turn the one and the other first), and the mean of with/without − 1 over the
rounds, with its standard error, says whether the difference stands out of the run-to-run
spread.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

import numpy as np

from eyefuse.experiments.common import write_json_at
from eyefuse.nodes.launch import Launcher
from eyefuse.nodes.rig import SimulatedRig, free_endpoint
from eyefuse.nodes.schema import new_key
from eyefuse.nodes.transport import Bus, Network
from eyefuse.ui.app import PageSettings, make_app
from eyefuse.ui.control import Control
from eyefuse.ui.demo import _wait_listening
from eyefuse.ui.server import PageServer
from eyefuse.ui.view import RigView

CHROMIUM = "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def _cpu_s(pids: list[int]) -> float:
    """User + system CPU seconds the processes `pids` have used so far (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += int(fields[11]) + int(fields[12])  # utime, stime
    return total / tick


def _pin(pids: list[int], cpus: set[int] | None, idle: bool = False) -> None:
    """Every thread of the processes `pids` on `cpus` (None: leave them) and, if `idle`,
    under SCHED_IDLE (it runs only when its CPU has nothing else to run); threads they
    start later inherit both from the thread that starts them."""
    for pid in pids:
        for task in Path(f"/proc/{pid}/task").glob("[0-9]*"):
            try:
                if cpus is not None:
                    os.sched_setaffinity(int(task.name), cpus)
                if idle:
                    os.sched_setscheduler(int(task.name), os.SCHED_IDLE, os.sched_param(0))
            except OSError:  # the thread has ended
                continue


def _browser_pids(nodes: list[int]) -> list[int]:
    """The browser's processes: every descendant of this process but the rig's nodes and
    theirs (Playwright's driver, Chromium and the zygote's renderers, which are its
    grandchildren), from the parent links in /proc."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            ppid = int(stat.read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(stat.parent.name))
    found, todo = [], [c for c in children.get(os.getpid(), []) if c not in nodes]
    while todo:
        pid = todo.pop()
        found.append(pid)
        todo += children.get(pid, [])
    return sorted(found)


def _light_client(url: str, seconds: float) -> int:
    """What the page asks of the server, drawing nothing (a process of its own:
    bench_ui.py --light-client-of URL): every snapshot from /ws and every image a snapshot
    announces from /api/image/NAME, for at most `seconds`. Prints what it received."""
    import asyncio

    import httpx
    import websockets

    async def main() -> tuple[int, int]:
        snapshots = images = 0
        shown: dict[str, int] = {}
        ws_url = url.replace("http://", "ws://", 1).rstrip("/") + "/ws"
        end = time.monotonic() + seconds
        async with httpx.AsyncClient(base_url=url) as http, websockets.connect(ws_url) as ws:
            while time.monotonic() < end:
                try:
                    text = await asyncio.wait_for(ws.recv(), timeout=1.0)
                except TimeoutError:
                    continue
                snapshot = json.loads(text)
                snapshots += 1
                for cam in snapshot.get("cameras", []):
                    seq = cam.get("image_seq", -1)
                    if seq >= 0 and shown.get(cam["name"]) != seq:
                        shown[cam["name"]] = seq
                        got = await http.get(f"/api/image/{cam['name']}", params={"seq": seq})
                        images += got.status_code == 200
        return snapshots, images

    try:
        snapshots, images = asyncio.run(main())
    except (OSError, websockets.ConnectionClosed):  # the page has stopped: the run is over
        return 0
    print(f"light client: {snapshots} snapshots, {images} images", flush=True)
    return 0


def _run(with_page: bool, args: argparse.Namespace, work: Path) -> dict[str, Any]:
    """One run of the rig as the command line `args` sets it up; the servo's figures from
    its summary.json."""
    servo_cpu, light_client = args.servo_cpu, args.light_client
    servo_cpus = None if servo_cpu is None else {servo_cpu}
    rig_cpus = None if servo_cpu is None else set(range(os.cpu_count() or 1)) - {servo_cpu}
    out = work / f"{'with' if with_page else 'without'}-{time.monotonic_ns()}"
    servo_args = ("--operator", "--operator-wait-s", "120")
    if not with_page:
        servo_args += ("--no-status",)
    rig = SimulatedRig(
        seed=args.seed,
        endpoint=free_endpoint(),
        servo_args=servo_args,
        camera_args=("--image-rate", f"{args.image_rate:g}" if with_page else "1"),
        robot_args=("--scene-pace", f"{args.robot_pace:g}"),
    )
    key = new_key()
    with ExitStack() as stack:
        launcher = stack.enter_context(Launcher(out / "logs", key=key))
        _pin([os.getpid()], servo_cpus)  # the page's server, the view and their threads
        _pin([launcher.start(rig.servo(out)).pid], servo_cpus)
        _wait_listening(rig.endpoint, 60)
        bus = stack.enter_context(Bus(Network(rig.rig, connect=(rig.endpoint,))))
        view = RigView(bus, rig.camera_names)
        control = Control(bus, key, view)
        if with_page:
            app = make_app(view, control, PageSettings(endpoints=(rig.endpoint,)))
            server = PageServer(app, port=0).start()
            stack.callback(server.stop)
        rig_pids = [launcher.start(rig.robot()).pid]
        rig_pids += [launcher.start(rig.camera(j)).pid for j in range(rig.n_cameras)]
        _pin(rig_pids, rig_cpus)
        end = time.monotonic() + 60
        while (view.snapshot()["servo"] or {}).get("phase") != "waiting" and with_page:
            if time.monotonic() > end:
                raise RuntimeError("the servo did not come up")
            time.sleep(0.1)
        browser_pids: list[int] = []
        if with_page and light_client:
            client = subprocess.Popen(
                [sys.executable, __file__, "--light-client-of", server.url],
                stdin=subprocess.DEVNULL,
            )
            stack.callback(_end, client)
            browser_pids = [client.pid]
            _pin(browser_pids, rig_cpus, servo_cpu is not None)
        elif with_page and not args.no_browser:
            page = _browser(stack, work)
            page.goto(server.url)
            page.wait_for_selector(".tile")
            browser_pids = _browser_pids([launcher.nodes["servo"].process.pid, *rig_pids])
            for pid in browser_pids if args.browser_nice else ():
                os.setpriority(os.PRIO_PROCESS, pid, args.browser_nice)
            _pin(
                browser_pids, servo_cpus if args.browser_with_servo else rig_cpus, args.browser_idle
            )
        if not with_page:  # no status: wait for the servo's log line instead
            log = out / "logs" / "servo.log"
            while "waiting for the operator" not in log.read_text(errors="replace"):
                if time.monotonic() > end:
                    raise RuntimeError("the servo did not come up")
                time.sleep(0.1)
        # again, now that every node is up: threads started before the first pinning
        _pin([launcher.nodes["servo"].process.pid], servo_cpus)
        _pin(rig_pids, rig_cpus)
        page_cpu0, browser_cpu0, wall0 = time.process_time(), _cpu_s(browser_pids), time.monotonic()
        control.act("start")
        code = launcher.wait("servo", 300)
        wall = time.monotonic() - wall0
        page_cpu = (time.process_time() - page_cpu0) if with_page else 0.0
        browser_cpu = _cpu_s(browser_pids) - browser_cpu0
    summary = json.loads((out / "summary.json").read_text())
    latency = summary["network"]["latency"]
    frames = int(summary["frames"])
    status = summary["network"].get("status", {})
    return {
        "with_page": with_page,
        "exit": code,
        "status": summary["status"],
        "iterations": summary["iterations"],
        "frames": frames,
        "servo_s": summary["seconds"]["servo"],
        "servo_cpu_ms_per_frame": 1000 * summary["seconds"]["servo_cpu"] / frames,
        "page_cpu_share": page_cpu / wall,  # the page's process: CPU s per wall s
        "browser_cpu_share": browser_cpu / wall,
        "per_frame_ms": 1000 * summary["seconds"]["servo"] / frames,
        "observed_to_move_us": latency["observed_to_move"].get("median"),
        "status_messages": status.get("messages", 0),
        "status_publish_us_per_frame": status.get("publish_us", 0.0) / frames,
        "frame_to_command_us": latency["frame_to_command"].get("median"),
        "trigger_to_frame_us": latency["trigger_to_frame"].get("median"),
        "command_to_answer_us": latency["command_to_answer"].get("median"),
    }


def _end(process: subprocess.Popen[bytes]) -> None:
    process.terminate()
    try:
        process.wait(timeout=10)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()


def _browser(stack: ExitStack, work: Path) -> Any:
    from playwright.sync_api import sync_playwright

    playwright = stack.enter_context(sync_playwright())
    profile = tempfile.mkdtemp(dir=work)
    context = playwright.chromium.launch_persistent_context(
        profile, executable_path=CHROMIUM, headless=True, args=ARGS
    )
    stack.callback(context.close)
    return context.new_page()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=3, help="runs per configuration (3)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-browser", action="store_true", help="the page's server only")
    parser.add_argument(
        "--browser-nice",
        type=int,
        default=0,
        choices=range(20),
        metavar="N",
        help="the browser's nice value, 0-19 (0: as the rig)",
    )
    parser.add_argument(
        "--image-rate",
        type=float,
        default=5.0,
        metavar="HZ",
        help="JPEG previews a camera sends a second with the page (5; without it: 1)",
    )
    parser.add_argument(
        "--servo-cpu",
        type=int,
        metavar="N",
        help="run the servo and the page's server on CPU N alone, the rest of the rig and the "
        "browser on the other CPUs (a rig whose cameras and operator are other machines)",
    )
    parser.add_argument(
        "--browser-idle",
        action="store_true",
        help="the browser's threads under SCHED_IDLE: they run only when their CPU is idle",
    )
    parser.add_argument(
        "--light-client",
        action="store_true",
        help="instead of the browser, a client that asks the server for what the page asks "
        "and draws nothing (an operator on another computer)",
    )
    parser.add_argument(
        "--browser-with-servo",
        action="store_true",
        help="with --servo-cpu: the browser on the servo's CPU (the operator at the servo's "
        "computer), not on the rig's",
    )
    parser.add_argument("--light-client-of", metavar="URL", help=argparse.SUPPRESS)
    parser.add_argument(
        "--robot-pace",
        type=float,
        default=0.0,
        metavar="K",
        help="the simulated arm's moves take K times their simulated time (1: real time, as "
        "demo --ui; default 0: unpaced)",
    )
    parser.add_argument("--json", type=Path, help="write every run here")
    args = parser.parse_args()
    if args.light_client_of:
        return _light_client(args.light_client_of, 600.0)
    if args.runs < 1:
        parser.error(f"--runs {args.runs}: expected at least 1 round")
    if args.browser_with_servo and args.servo_cpu is None:
        parser.error("--browser-with-servo: only with --servo-cpu N (which CPU is the servo's)")
    if args.light_client and args.no_browser:
        parser.error("--light-client replaces the browser: not with --no-browser")
    if not 0 <= args.robot_pace <= 100:
        parser.error(f"--robot-pace {args.robot_pace:g}: expected a factor in [0, 100]")
    cpus = os.cpu_count() or 1
    if args.servo_cpu is not None and not (0 <= args.servo_cpu < cpus and cpus >= 2):
        parser.error(
            f"--servo-cpu {args.servo_cpu}: expected a CPU 0..{cpus - 1} of a machine with "
            f"at least 2 (this one has {cpus})"
        )
    if not 0 < args.image_rate <= 30:
        parser.error(f"--image-rate {args.image_rate:g}: expected a rate in (0, 30] Hz")
    os.environ.setdefault("MUJOCO_GL", "egl")
    load0 = os.getloadavg()
    runs: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            # ABBA: every other round runs "with" first, so that what the second run of a
            # round gains (warm caches, a settled machine) does not count for one side
            for with_page in (False, True) if i % 2 == 0 else (True, False):
                run = _run(with_page, args, Path(tmp))
                runs.append(run)
                print(
                    f"run {i + 1} {'with   ' if with_page else 'without'}: {run['status']} "
                    f"{run['frames']} frames, {run['per_frame_ms']:.1f} ms a frame, servo "
                    f"compute {run['observed_to_move_us']:.0f} µs",
                    flush=True,
                )
    load1 = os.getloadavg()
    table: dict[str, dict[str, float]] = {}
    for name, flag in (("without", False), ("with", True)):
        chosen = [r for r in runs if r["with_page"] is flag]
        table[name] = {
            key: float(np.median([r[key] for r in chosen]))
            for key in (
                "per_frame_ms",
                "servo_cpu_ms_per_frame",
                "page_cpu_share",
                "browser_cpu_share",
                "observed_to_move_us",
                "frame_to_command_us",
                "status_publish_us_per_frame",
            )
        }
    same = len({(r["status"], r["frames"], r["iterations"]) for r in runs}) == 1
    rel = table["with"]["per_frame_ms"] / table["without"]["per_frame_ms"] - 1
    direct = table["with"]["status_publish_us_per_frame"] / (1000 * table["with"]["per_frame_ms"])
    print(f"\nmedians over {args.runs} runs each (the same run every time: {same})")
    for name, row in table.items():
        print(
            f"  {name:7}  {row['per_frame_ms']:7.1f} ms a frame   servo compute "
            f"{row['observed_to_move_us']:6.0f} µs   frame to command "
            f"{row['frame_to_command_us']:6.0f} µs"
        )
    cpu = table["with"]["servo_cpu_ms_per_frame"] / table["without"]["servo_cpu_ms_per_frame"] - 1
    print(
        f"  the servo process's CPU a frame: {table['without']['servo_cpu_ms_per_frame']:.2f} ms "
        f"without, {table['with']['servo_cpu_ms_per_frame']:.2f} ms with ({100 * cpu:+.1f} %)"
    )
    print(
        f"  CPU the page takes while the servo runs: its process "
        f"{100 * table['with']['page_cpu_share']:.0f} % of a core, the browser "
        f"{100 * table['with']['browser_cpu_share']:.0f} %"
    )
    print(f"  the live view's cost: {100 * rel:+.1f} % of the iteration time in all (medians)")
    rounds = [sorted(runs[k : k + 2], key=lambda r: r["with_page"]) for k in range(0, len(runs), 2)]
    paired = [w["per_frame_ms"] / wo["per_frame_ms"] - 1 for wo, w in rounds]
    paired_mean = float(np.mean(paired))
    paired_se = float(np.std(paired, ddof=1) / np.sqrt(len(paired))) if len(paired) > 1 else None
    spread = f" ± {100 * paired_se:.1f} %" if paired_se is not None else " (one round: no error)"
    print(
        f"  paired over the {len(paired)} rounds: {100 * paired_mean:+.1f} %{spread} "
        "(mean ± standard error of with/without - 1)"
    )
    publish = table["with"]["status_publish_us_per_frame"]
    print(
        f"  the status's publication in the servo: {publish:.0f} µs a frame, "
        f"{100 * direct:.3f} % of its iteration time"
    )
    print(f"  load average before {load0[0]:.2f}, after {load1[0]:.2f} ({os.cpu_count()} cores)")
    if args.json:
        write_json_at(
            args.json,
            {
                "runs": runs,
                "medians": table,
                "relative_cost": rel,
                "paired_cost": {"mean": paired_mean, "se": paired_se, "rounds": paired},
                "servo_cpu_relative": cpu,
                "direct_cost": direct,
                "same_run": same,
                "browser": not (args.no_browser or args.light_client),
                "browser_nice": args.browser_nice,
                "image_rate_hz": args.image_rate,
                "servo_cpu": args.servo_cpu,
                "robot_pace": args.robot_pace,
                "browser_idle": args.browser_idle,
                "light_client": args.light_client,
                "browser_with_servo": args.browser_with_servo,
                "load_average": [load0, load1],
                "machine": {
                    "cpus": os.cpu_count(),
                    "python": sys.version.split()[0],
                    "platform": platform.platform(),
                },
            },
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
