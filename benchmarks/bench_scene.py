"""Time the MuJoCo scene per stage: render, track, control, and a whole servo iteration.

    MUJOCO_GL=egl python benchmarks/bench_scene.py [--frames 60] [--runs 3] [--json FILE]

Stages, each per camera and frame unless said otherwise:
  render      MuJoCo offscreen render of one 640x480 view (shadows, multisampling off)
  degrade     lens distortion (cv2.remap), blur and sensor noise applied to it
  track       both marks tracked by template matching (the steady case: small moves)
  reacquire   the tool mark tracked after a jump beyond the search window
  control     one relative Cartesian move of 20 mm: IK waypoints, servoing, settling
  iteration   one servo iteration of the demo: observe all cameras + one move
  run         one whole peg-in-hole run (`run_peg_in_hole`), seconds
Figures go in docs/benchmarks.md and docs/scene.md.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import argparse
import json
import platform
import time

import numpy as np

from eyefuse.scene.config import DemoConfig
from eyefuse.scene.procedure import run_peg_in_hole
from eyefuse.scene.world import SceneWorld


def _median_ms(samples: list[float]) -> float:
    return 1e3 * float(np.median(samples))


def bench(frames: int, runs: int, seed: int) -> dict[str, float]:
    cfg = DemoConfig()
    rng = np.random.default_rng(seed)
    out: dict[str, float] = {}
    with SceneWorld(cfg.scene, rng, cfg.tracking) as world:
        rig, data = world.rig, world.data
        raw, degrade, track, reacquire, control, iteration = [], [], [], [], [], []
        for k in range(frames):
            j = k % world.n_cameras
            t0 = time.perf_counter()
            image = rig.render_raw(data, j)
            raw.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            rig.degrade(image, j, rng)
            degrade.append(time.perf_counter() - t0)
        step = np.array([[2.0, -1.5, 1.0]])
        for k in range(frames // 3):
            world.move(step * (1 if k % 2 == 0 else -1), np.array([True]))
            images = world.render_all()
            for j, image in enumerate(images):
                t0 = time.perf_counter()
                tool, target = world.trackers[j]
                assert tool is not None and target is not None
                tool.track(image)
                target.track(image)
                track.append(time.perf_counter() - t0)
        for k in range(6):
            delta = np.array([[60.0, 0.0, 0.0]]) * (1 if k % 2 == 0 else -1)
            world.move(delta, np.array([True]))
            images = world.render_all()
            tracker = world.trackers[0][0]
            assert tracker is not None
            t0 = time.perf_counter()
            tracker.track(images[0])
            reacquire.append(time.perf_counter() - t0)
        for k in range(10):
            t0 = time.perf_counter()
            world.move(np.array([[20.0, 0.0, 0.0]]) * (1 if k % 2 == 0 else -1), np.array([True]))
            control.append(time.perf_counter() - t0)
        for k in range(10):
            t0 = time.perf_counter()
            world.observe()
            world.move(np.array([[10.0, 5.0, -5.0]]) * (1 if k % 2 == 0 else -1), np.array([True]))
            iteration.append(time.perf_counter() - t0)
    out["render_ms"] = _median_ms(raw)
    out["degrade_ms"] = _median_ms(degrade)
    out["track_ms"] = _median_ms(track)
    out["track_p95_ms"] = 1e3 * float(np.percentile(track, 95))
    out["reacquire_ms"] = _median_ms(reacquire)
    out["control_ms"] = _median_ms(control)
    out["iteration_ms"] = _median_ms(iteration)
    totals = []
    for r in range(runs):
        t0 = time.perf_counter()
        run_peg_in_hole(cfg, np.random.default_rng(seed + r))
        totals.append(time.perf_counter() - t0)
    out["run_s"] = float(np.median(totals))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", type=str, default=None)
    args = parser.parse_args()
    result = bench(args.frames, args.runs, args.seed)
    result_meta = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
    for key, value in result.items():
        unit = "s" if key.endswith("_s") else "ms"
        print(f"{key[: key.rfind('_')]:<12} {value:8.3f} {unit}")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({**result, **result_meta}, fh, indent=2)


if __name__ == "__main__":
    main()
