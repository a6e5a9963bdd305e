"""Peak memory of a whole command and every process it starts (its worker processes too).

    python benchmarks/bench_memory.py [--every 0.2] [--json FILE] -- COMMAND [ARG ...]

e.g. `python benchmarks/bench_memory.py -- .venv/bin/eyefuse reproduce table1 --runs
1000000 --seed 1`. `/usr/bin/time -v` reports the largest single process only; a command
that runs its chunks on worker processes holds memory in all of them at once, so this
samples the resident set of the command's whole process tree from /proc (Linux) every
`--every` seconds and keeps the largest sum (shared library pages count once per process:
an upper bound). Prints the peak, the wall time and the command's exit code; figures go in
docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

from eyefuse.experiments.common import write_json_at

PAGE = os.sysconf("SC_PAGE_SIZE")


def children() -> dict[int, list[int]]:
    """Parent pid -> its child pids, for every process visible in /proc."""
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:  # the process ended meanwhile
            continue
        parent = int(stat.rsplit(")", 1)[1].split()[1])
        tree.setdefault(parent, []).append(int(entry))
    return tree


def tree_rss(root: int) -> int:
    """Bytes resident in `root` and all its descendants."""
    tree, total, todo = children(), 0, [root]
    while todo:
        pid = todo.pop()
        todo.extend(tree.get(pid, []))
        try:
            total += int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE
        except OSError:
            pass
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--every", type=float, default=0.2, help="seconds between samples")
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND [ARG ...]")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the command to measure after --")
    start = time.perf_counter()
    child = subprocess.Popen(command)
    peak = 0
    while child.poll() is None:
        peak = max(peak, tree_rss(child.pid))
        time.sleep(args.every)
    wall = time.perf_counter() - start
    figures = {"command": command, "peak_rss_bytes": peak, "wall_s": wall, "exit": child.returncode}
    print(
        f"peak resident set of the process tree: {peak / 2**20:.0f} MiB; wall {wall:.1f} s; "
        f"exit {child.returncode}",
        file=sys.stderr,
    )
    if args.json:
        write_json_at(Path(args.json), figures)
    sys.exit(child.returncode)


if __name__ == "__main__":
    main()
