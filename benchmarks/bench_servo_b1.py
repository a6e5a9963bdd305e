"""The servo loop's own compute per iteration at B = 1 (one run, as a networked rig runs it).

    python benchmarks/bench_servo_b1.py [--cameras 4] [--runs 20] [--repeat 3]
        [--method paper km-rls] [--cpu 0] [--json FILE] [--profile FILE]

The rig of `benchmarks/bench_nodes.py` in one process: the pinhole cameras 0..J-1 of
`sim.placements.paper6_cameras(6)` (the camera node's `pinhole` source), the tool starting
at the scene's start and the target at its hole, pixel noise σ = √5 px, the scene's
peg-in-hole approach (`ProcedureConfig`, the paper's or km-rls), B = 1. The world is
wrapped so that the time spent in it is known: what is reported is the servo's own, as
`NetworkWorld` measures it on a rig (`Latency.observed_to_move`): from `observe()`
returning to the next `move()` call (the loop's phases 2-6 and the checks of the
observation), per command; "correction" are the commands of loop iterations (after an
estimate), "test" the test moves. Also the whole servo call minus the world's time, per
command. Each configuration runs `--runs` seeds, `--repeat` times (best of), the process
pinned to one CPU with BLAS on one thread.

Prints a fingerprint of every result (SHA-256 of the `ServoResult`'s arrays): equal
fingerprints before and after a change mean the same result bit for bit.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import hashlib  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from eyefuse.core.estimators.base import Estimate, Frame  # noqa: E402
from eyefuse.experiments.common import write_json_at  # noqa: E402
from eyefuse.methods import make_estimator  # noqa: E402
from eyefuse.scene.config import SceneConfig  # noqa: E402
from eyefuse.scene.procedure import PROCEDURES  # noqa: E402
from eyefuse.servo import ServoResult, servo  # noqa: E402
from eyefuse.sim.placements import paper6_cameras  # noqa: E402
from eyefuse.sim.scenario import Scenario  # noqa: E402
from eyefuse.sim.world import SimWorld  # noqa: E402
from eyefuse.world import Observation, WorldWrapper  # noqa: E402


class TimedWorld(WorldWrapper):
    """A world that keeps the time spent inside it, and the servo's time between a frame
    and the next command (`observe` returned → `move` called), ns, apart for correction
    moves (the estimator was asked since the frame: `estimated`) and test moves."""

    def __init__(self, world: SimWorld) -> None:
        super().__init__(world)
        self.inside_ns = 0
        self.correction_ns: list[int] = []
        self.test_ns: list[int] = []
        self.estimated = False
        self._observed = 0

    def observe(self) -> Observation:
        t0 = time.perf_counter_ns()
        obs = self.world.observe()
        self._observed = t1 = time.perf_counter_ns()
        self.inside_ns += t1 - t0
        return obs

    def move(self, delta_mm: np.ndarray, active: np.ndarray) -> None:
        t0 = time.perf_counter_ns()
        if self._observed:
            (self.correction_ns if self.estimated else self.test_ns).append(t0 - self._observed)
            self._observed, self.estimated = 0, False
        self.world.move(delta_mm, active)
        self.inside_ns += time.perf_counter_ns() - t0

    def position_mm(self) -> np.ndarray:
        t0 = time.perf_counter_ns()
        position = self.world.position_mm()
        self.inside_ns += time.perf_counter_ns() - t0
        return position


def make_world(n_cameras: int, seed: int) -> TimedWorld:
    scene = SceneConfig()
    scenario = Scenario(np.array([scene.start_mm], float), np.array([scene.hole_mm], float))
    cameras = paper6_cameras(6)[:n_cameras]
    rng = np.random.default_rng(seed)
    return TimedWorld(SimWorld(cameras, scenario, float(np.sqrt(5.0)), rng))


def fingerprint(result: ServoResult) -> str:
    """SHA-256 of every array of the result (the log's included) and its reasons."""
    h = hashlib.sha256()
    log = result.log
    arrays = [result.status, result.iterations, result.trajectory_mm, result.H]
    arrays += [result.camera_state]
    arrays += [
        getattr(log, name) for name in sorted(vars(log)) if hasattr(vars(log)[name], "shape")
    ]
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(a.tobytes())
    h.update(repr(result.reasons).encode())
    h.update(repr(result.events).encode())
    return h.hexdigest()[:16]


def one(method: str, n_cameras: int, seed: int) -> tuple[TimedWorld, ServoResult, int]:
    procedure = PROCEDURES[method]
    world = make_world(n_cameras, seed)
    config = procedure.servo_config()
    estimator = make_estimator(procedure.estimator)
    update = estimator.update

    def flagged(frame: Frame) -> Estimate:
        world.estimated = True
        return update(frame)

    estimator.update = flagged  # type: ignore[method-assign]
    t0 = time.perf_counter_ns()
    result = servo(world, estimator, config)
    return world, result, time.perf_counter_ns() - t0


def stats_us(values: list[int] | np.ndarray) -> dict[str, float]:
    us = np.asarray(values, dtype=float) / 1000.0
    if not us.size:
        return {"n": 0}
    p50, p90, p99 = np.percentile(us, [50, 90, 99])
    return {"n": int(us.size), "median": p50, "p90": p90, "p99": p99, "max": float(us.max())}


PHASES = ("observe", "judge_cameras", "stop", "estimate", "bound", "rescue", "move")


def phase_times(method: str, n_cameras: int, runs: int) -> dict[str, float]:
    """Median µs of each phase of `servo.loop` over the loop iterations that moved (the
    phases wrapped with timers: the module calls them by their global names)."""
    from eyefuse.servo import loop

    times: dict[str, list[int]] = {name: [] for name in PHASES}
    originals = {name: getattr(loop, name) for name in PHASES}

    def timed(name: str):  # type: ignore[no-untyped-def]
        phase = originals[name]

        def run(state):  # type: ignore[no-untyped-def]
            t0 = time.perf_counter_ns()
            out = phase(state)
            times[name].append(time.perf_counter_ns() - t0)
            return out

        return run

    try:
        for name in PHASES:
            setattr(loop, name, timed(name))
        for seed in range(runs):
            one(method, n_cameras, seed)
    finally:
        for name, phase in originals.items():
            setattr(loop, name, phase)
    return {name: float(np.median(ns)) / 1000.0 for name, ns in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cameras", type=int, default=4)
    parser.add_argument("--runs", type=int, default=20, help="seeds per method (default 20)")
    parser.add_argument("--repeat", type=int, default=3, help="best of (default 3)")
    parser.add_argument("--method", nargs="+", default=["paper", "km-rls"], choices=PROCEDURES)
    parser.add_argument("--cpu", type=int, default=0, help="pin to this CPU (-1: no pinning)")
    parser.add_argument("--json", type=Path)
    parser.add_argument("--profile", type=Path, help="write a cProfile of one pass here")
    parser.add_argument("--phases", action="store_true", help="also time each loop phase")
    args = parser.parse_args()
    if args.cpu >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {args.cpu})
    one(args.method[0], args.cameras, 0)  # warm-up: imports, caches
    if args.profile is not None:
        profiler = cProfile.Profile()
        profiler.enable()
        for seed in range(args.runs):
            one(args.method[0], args.cameras, seed)
        profiler.disable()
        profiler.dump_stats(str(args.profile))
        print(f"wrote {args.profile}")
    report: dict[str, object] = {
        "machine": platform.processor() or platform.machine(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load": os.getloadavg(),
        "cameras": args.cameras,
        "runs": args.runs,
    }
    for method in args.method:
        best: dict[str, object] | None = None
        for _ in range(args.repeat):
            correction: list[int] = []
            test: list[int] = []
            own = []
            prints = []
            for seed in range(args.runs):
                world, result, total = one(method, args.cameras, seed)
                correction += world.correction_ns
                test += world.test_ns
                commands = len(world.correction_ns) + len(world.test_ns)
                own.append((total - world.inside_ns) / max(commands, 1))
                prints.append(fingerprint(result))
            entry = {
                "correction_us": stats_us(correction),
                "test_us": stats_us(test),
                "own_per_command_us": float(np.mean(own)) / 1000.0,
                "fingerprint": hashlib.sha256("".join(prints).encode()).hexdigest()[:16],
            }
            if best is None or entry["correction_us"]["median"] < best["correction_us"]["median"]:  # type: ignore[index]
                best = entry
            c = entry["correction_us"]
            print(
                f"{method:7s} J={args.cameras}: correction move {c['median']:7.1f} µs median, "  # type: ignore[index]
                f"p90 {c['p90']:7.1f}, p99 {c['p99']:7.1f} (n {c['n']}); test move "  # type: ignore[index]
                f"{entry['test_us'].get('median', float('nan')):6.1f} µs; servo's own per "  # type: ignore[union-attr]
                f"command {entry['own_per_command_us']:7.1f} µs; fingerprint {entry['fingerprint']}"
            )
        if args.phases:
            phases = phase_times(method, args.cameras, args.runs)
            best["phases_median_us"] = phases  # type: ignore[index]
            print("  phases, median µs: " + ", ".join(f"{k} {v:.0f}" for k, v in phases.items()))
        report[method] = best
    if args.json is not None:
        write_json_at(Path(args.json), report)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
