"""Time `eyefuse reproduce table4` on worker processes or Ray and check table4.json is the same.

    MUJOCO_GL=egl python benchmarks/bench_table4.py [--runs 16] [--seed 1]
        [--case workers=1] [--case workers=2] [--case workers=2,lp=2] [--case ray=auto]
        [--json FILE] [--keep DIR]

Each case is one command, `python -m eyefuse.cli reproduce table4 --runs R --seed S
--workers N [--ray ADDRESS] --no-progress` in a fresh process (`lp=K` sets LP_NUM_THREADS=K
for it: llvmpipe's render threads per process; the workers' default is 1, this process's
own llvmpipe default is one per core). Reported: the wall time; the CPU time of the command
and its children (on Ray not that of Ray's workers: they are not its children); the CPU
time every other process of the machine used meanwhile (the machine is shared: a figure is
clean only where that is near 0); the load average before it; the speed-up over the first
case; and whether table4.json is byte for byte the first case's. Figures go in
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import filecmp
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from eyefuse.experiments.common import write_json_at


@dataclass
class Case:
    """One timed command."""

    case: str
    wall_s: float
    cpu_s: float
    others_cpu_s: float
    load_before: float
    same_json: bool = True
    speedup: float = 1.0


def busy_s() -> float:
    """CPU seconds every process of the machine has used since boot (/proc/stat)."""
    with open("/proc/stat") as fh:
        user, nice, system, _idle, _iowait, irq, softirq, steal = fh.readline().split()[1:9]
    ticks = sum(int(t) for t in (user, nice, system, irq, softirq, steal))
    return ticks / os.sysconf("SC_CLK_TCK")


def run_case(case: str, runs: int, seed: int, out: Path) -> Case:
    settings = dict(part.split("=", 1) for part in case.split(","))
    command = [sys.executable, "-m", "eyefuse.cli", "reproduce", "table4"]
    command += ["--runs", str(runs), "--seed", str(seed), "--out", str(out), "--no-progress"]
    command += ["--workers", settings.get("workers", "2")]
    if "ray" in settings:
        command += ["--ray", settings["ray"]]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed: bytecode cached, not compiled
    if "lp" in settings:
        env["LP_NUM_THREADS"] = settings["lp"]
    load = os.getloadavg()[0]
    before, machine = resource.getrusage(resource.RUSAGE_CHILDREN), busy_s()
    start = time.perf_counter()
    subprocess.run(command, env=env, check=True, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - start
    after, machine = resource.getrusage(resource.RUSAGE_CHILDREN), busy_s() - machine
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return Case(case, wall, cpu, machine - cpu, load)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=16, help="runs per series (16: 128 runs)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--case", action="append", default=None, help="e.g. workers=2,lp=2")
    parser.add_argument("--json", type=str, default=None)
    parser.add_argument("--keep", type=Path, default=None, help="keep the outputs in KEEP/N/")
    args = parser.parse_args()
    results: list[Case] = []
    with tempfile.TemporaryDirectory(prefix="bench-table4-") as scratch:
        tmp = args.keep or Path(scratch)
        for k, case in enumerate(args.case or ["workers=1", "workers=2"]):
            result = run_case(case, args.runs, args.seed, tmp / str(k))
            first, mine = (tmp / str(i) / "table4.json" for i in (0, k))
            result.same_json = filecmp.cmp(first, mine, shallow=False)
            result.speedup = (results[0].wall_s if results else result.wall_s) / result.wall_s
            results.append(result)
            print(
                f"{case:<22} {result.wall_s:7.1f} s wall  {result.cpu_s:7.1f} s cpu  "
                f"others {result.others_cpu_s:6.1f} s cpu  load {result.load_before:.2f}  "
                f"x{result.speedup:.2f}  "
                f"table4.json {'identical' if result.same_json else 'DIFFERENT'}",
                flush=True,
            )
    if args.json:
        meta = {"machine": platform.processor() or platform.machine(), "cpus": os.cpu_count()}
        data = {"runs_per_series": args.runs, "results": [asdict(r) for r in results], **meta}
        write_json_at(Path(args.json), data)


if __name__ == "__main__":
    main()
