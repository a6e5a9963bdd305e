"""The networked rig's latency: from a frame's last camera message to the move command.

    python benchmarks/bench_nodes.py [--cameras 4] [--runs 10] [--method paper]
        [--json FILE] [--keep DIR]

A real rig of separate OS processes on loopback (`nodes.launch.Launcher`: no orphans),
on a free port under a unique rig name: J camera nodes with the `pinhole` source (cameras
0..J-1, the target at the scene's hole, σ = √5 px, no JPEG images), then `--runs` times
in a row a fresh robot node (the `kinematic` driver, the tool at the scene's start) and a
servo node (the hub; the scene's approach, `--task servo`) that runs to its end. The
figures are the servo's own (`nodes.world.Latency`, in each run's summary.json), pooled
over the runs:

  frame_to_command    the frame complete (its last camera message arrived) → the command
                      answering it published: the latency of issue 12
    frame_to_observed   ... → `observe()` returned (woken, `Frame` built and published)
    observed_to_move    ... → `move()` called: the servo loop's compute
    move_to_command     ... → the command published (signed, encoded, sent)
  trigger_to_frame    the trigger published → the frame complete (cameras' round trip)
  capture_to_arrival  per points used: captured in the camera node → arrived at the servo
  command_to_answer   the command published → the robot's answer arrived
  check_to_answer     a check (would the robot make this test move?) published → its
                      answer: the round trip asked before each test move (in a test
                      move's frame_to_command, not in its observed_to_move)

"correction moves" are the commands whose `observed_to_move` is at least
`--compute-us` (default 300 µs; a test move's is about 70 µs, a loop iteration's several
hundred), so a test move the machine preempted counts among them: the figure for them
errs on the slow side. Prints median, p90, p99 and max in ms; `--json` writes them.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import socket
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from eyefuse.experiments.common import write_json_at
from eyefuse.nodes.launch import Launcher, NodeSpec
from eyefuse.nodes.schema import new_key
from eyefuse.scene.config import SceneConfig

SERIES = (
    "frame_to_command",
    "frame_to_observed",
    "observed_to_move",
    "move_to_command",
    "trigger_to_frame",
    "capture_to_arrival",
    "command_to_answer",
    "check_to_answer",
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def triple(values: tuple[float, float, float]) -> str:
    return ",".join(f"{v:g}" for v in values)


def stats_ms(us: np.ndarray) -> dict[str, float]:
    """n, median, p90, p99, max of samples in µs, as ms."""
    if not us.size:
        return {"n": 0}
    p50, p90, p99 = np.percentile(us, [50, 90, 99]) / 1000.0
    return {"n": int(us.size), "median": p50, "p90": p90, "p99": p99, "max": us.max() / 1000.0}


def run_rig(args: argparse.Namespace, out: Path) -> list[dict[str, Any]]:
    """Start the cameras, then `args.runs` robot + servo pairs; the runs' summaries."""
    scene = SceneConfig()
    hub = f"tcp/127.0.0.1:{free_port()}"
    net = ("--rig", f"bench-{uuid.uuid4().hex[:10]}", "--log-level", "WARNING")
    cameras = [f"cam{j}" for j in range(args.cameras)]
    summaries = []
    with Launcher(out / "logs", key=new_key()) as launcher:
        for j, name in enumerate(cameras):
            launcher.start(
                NodeSpec(
                    name,
                    ("node", "camera", "--name", name, "--source", "pinhole", "--index", str(j),
                     f"--target-mm={triple(scene.hole_mm)}", "--image-rate", "0",
                     *net, "--connect", hub),
                )
            )  # fmt: skip
        for r in range(args.runs):
            robot, servo = f"robot{r}", f"servo{r}"
            # (not essential: each is expected to end; a servo that cannot reach its
            # robot says so in its summary and exit status)
            launcher.start(
                NodeSpec(
                    robot,
                    ("node", "robot", "--driver", "kinematic",
                     f"--start-mm={triple(scene.start_mm)}", *net, "--connect", hub),
                    essential=False,
                )
            )  # fmt: skip
            launcher.start(
                NodeSpec(
                    servo,
                    ("node", "servo", "--task", "servo", "--method", args.method,
                     "--cameras", ",".join(cameras), "--out", str(out / servo),
                     "--wait-s", "60", *net, "--listen", hub),
                    essential=False,
                )
            )  # fmt: skip
            code = launcher.wait(servo, timeout_s=300)
            launcher.kill(robot, signal.SIGTERM)
            path = out / servo / "summary.json"
            if not path.exists():
                raise SystemExit(
                    f"{servo} exited {code} without a summary:\n{launcher.tail(servo)}"
                )
            data = json.loads(path.read_text())
            summaries.append(data)
            print(
                f"run {r}: {data['status']} after {data['iterations']} iterations, "
                f"{data['network']['robot']['commands']} commands, "
                f"residual {data['residual_mm']:.2f} mm (exit {code})",
                flush=True,
            )
    return summaries


def pooled(summaries: list[dict[str, Any]], threshold_us: float) -> dict[str, Any]:
    samples = {
        name: np.concatenate(
            [np.asarray(s["network"]["latency"][name]["samples"], float) for s in summaries]
        )
        for name in SERIES
    }
    out: dict[str, Any] = {name: stats_ms(us) for name, us in samples.items()}
    compute = samples["observed_to_move"]
    correction = compute >= threshold_us
    for name in ("frame_to_command", "observed_to_move"):
        out[f"{name}_correction_moves"] = stats_ms(samples[name][correction])
        out[f"{name}_test_moves"] = stats_ms(samples[name][~correction])
    out["partial_frames"] = sum(s["network"]["latency"]["partial_frames"] for s in summaries)
    out["missed_frames"] = sum(
        c["missed"] for s in summaries for c in s["network"]["cameras"].values()
    )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cameras", type=int, default=4, help="camera nodes (default 4)")
    parser.add_argument("--runs", type=int, default=10, help="servo runs in a row (default 10)")
    parser.add_argument("--method", default="paper", choices=["paper", "km-rls"])
    parser.add_argument("--compute-us", type=float, default=300.0)
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--keep", type=Path, help="keep the logs and summaries here")
    args = parser.parse_args()
    out = args.keep or Path(tempfile.mkdtemp(prefix="bench-nodes-"))
    t0, load0 = time.perf_counter(), os.getloadavg()
    try:
        summaries = run_rig(args, out)
    finally:
        if args.keep is None:
            shutil.rmtree(out, ignore_errors=True)
    figures = pooled(summaries, args.compute_us)
    print(f"\n{args.cameras} camera nodes, {args.runs} runs, {args.method}; ms:")
    print(f"{'':34s} {'n':>6s} {'median':>8s} {'p90':>8s} {'p99':>8s} {'max':>8s}")
    for name, s in figures.items():
        if isinstance(s, dict) and s.get("n"):
            print(
                f"{name:34s} {s['n']:6d} {s['median']:8.3f} {s['p90']:8.3f} "
                f"{s['p99']:8.3f} {s['max']:8.3f}"
            )
    print(f"partial frames {figures['partial_frames']}, missed {figures['missed_frames']}")
    report = {
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
        "machine": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "load_before": load0,
        "load_after": os.getloadavg(),
        "seconds": time.perf_counter() - t0,
        "cameras": args.cameras,
        "runs": [
            {k: s[k] for k in ("status", "iterations", "residual_mm", "frames")}
            | {"commands": s["network"]["robot"]["commands"]}
            for s in summaries
        ],
        "figures_ms": figures,
    }
    if args.json is not None:
        write_json_at(Path(args.json), report)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
