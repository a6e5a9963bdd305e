"""Time whole `eyefuse reproduce NAME` commands of several source trees side by side.

    python benchmarks/bench_versus.py [TREE[,ARG...] ...] [--name table1] [--repeat 5] [--json FILE]

Each TREE is a source folder (its `src`, e.g. `src` for this checkout) or a git revision
(e.g. `e23fa37`), which is extracted with `git archive` into a temporary folder (no
worktree is made; the repository is only read); arguments after commas are added to that
tree's command (e.g. `src,--workers,1`: this checkout on one core). Default: `e23fa37
src`, main at the start of issue 13 against this checkout. Every repetition runs each
tree once, in turn (interleaved, so that they share the machine's load), as the user
would: a fresh interpreter, `python -m eyefuse.cli reproduce NAME --seed 1
--no-progress`, imports included, after one untimed run of each tree that writes its
bytecode caches (as an installed package has them; PYTHONDONTWRITEBYTECODE is unset for
the runs, or every run would compile its ~180 modules, about 0.25 s). BLAS threads are
pinned to 1 (and every run to one CPU with `--pin`: on a machine shared with other work,
leave the choice of core to the scheduler). The best wall time and the best CPU time
(user + system, of the child and its workers) of `--repeat` are kept, and each tree is
compared with the first. Figures go in docs/benchmarks.md.
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import resource
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

from eyefuse.experiments.common import write_json_at

REPO = Path(__file__).resolve().parent.parent


def source(tree: str, scratch: Path) -> tuple[str, Path]:
    """(label, folder to put on PYTHONPATH) of a source folder or a git revision."""
    folder = Path(tree)
    if folder.is_dir():
        src = folder / "src" if (folder / "src" / "eyefuse").is_dir() else folder
        return str(tree), src.resolve()
    commit = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--short", tree],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    out = scratch / commit
    archive = subprocess.run(
        ["git", "-C", str(REPO), "archive", "--format=tar", commit, "src"],
        check=True,
        capture_output=True,
    ).stdout
    out.mkdir()
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(out, filter="data")
    return commit, out / "src"


def run_once(
    src: Path, name: str, out: Path, cpu: int | None, extra: tuple[str, ...] = ()
) -> tuple[float, float]:
    """(wall s, CPU s) of one whole command."""
    env = dict(os.environ, PYTHONPATH=str(src), MUJOCO_GL="egl")
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # as installed: the bytecode cached, not compiled
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    command = [sys.executable, "-m", "eyefuse.cli", "reproduce", name, "--seed", "1"]
    command += ["--no-progress", "--out", str(out), *extra]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(
        command,
        env=env,
        check=True,
        stdout=subprocess.DEVNULL,
        preexec_fn=(lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None,
    )
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu_s = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu_s


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("trees", nargs="*", default=["e23fa37", "src"], help="folders or revisions")
    parser.add_argument("--name", default="table1", help="the experiment (default table1)")
    parser.add_argument("--repeat", type=int, default=5, help="repetitions (best kept)")
    parser.add_argument("--pin", action="store_true", help="run every command on one CPU")
    parser.add_argument("--json", default=None, help="also write the figures to this file")
    args = parser.parse_args()
    cpu = None
    if args.pin and hasattr(os, "sched_getaffinity"):
        cpu = min(os.sched_getaffinity(0))
    with tempfile.TemporaryDirectory(prefix="eyefuse-versus-") as scratch:
        trees = []
        for spec in args.trees:
            tree, *extra = spec.split(",")
            label, src = source(tree, Path(scratch))
            trees.append((" ".join([label, *extra]), src, tuple(extra)))
        times: dict[str, list[tuple[float, float]]] = {label: [] for label, _, _ in trees}
        for _, src, extra in trees:  # untimed: writes each tree's bytecode caches
            run_once(src, args.name, Path(scratch) / "warm-up", cpu, extra)
        for _ in range(args.repeat):
            for label, src, extra in trees:
                out = Path(scratch) / "out" / label.replace("/", "_").replace(" ", "_")
                times[label].append(run_once(src, args.name, out, cpu, extra))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    best = {k: (min(w for w, _ in v), min(c for _, c in v)) for k, v in times.items()}
    first = trees[0][0]
    figures = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "python": platform.python_version(),
        "command": f"eyefuse reproduce {args.name} --seed 1 --no-progress",
        "repeat": args.repeat,
        "load_average_after": load,
        "trees": {
            k: {"best_wall_s": w, "best_cpu_s": c, "all": times[k]} for k, (w, c) in best.items()
        },
    }
    pinned = ", one CPU" if cpu is not None else ""
    print(f"`{figures['command']}`, best of {args.repeat}, interleaved{pinned}")
    print("| tree | wall | CPU (user + sys) | wall vs first | CPU vs first |")
    print("|---|---|---|---|---|")
    for label, (w, c) in best.items():
        w0, c0 = best[first]
        print(f"| {label} | {w:.2f} s | {c:.2f} s | {w / w0:.2f} | {c / c0:.2f} |")
    print(f"load average after: {load}")
    if args.json:
        write_json_at(Path(args.json), figures)


if __name__ == "__main__":
    main()
