"""How the runs that end far from the target end: the paper's loop beside eyefuse's defaults.

    python benchmarks/far_runs.py [--runs 200000] [--seed 1]

Figure 2's settings (KF, 5p|5mm, 2 cameras, `REPRODUCED`), in chunks of 2000 runs of the
seed's per-run streams, twice: the paper's loop (`REPRODUCED.servo_config`: no stop but
I_max, no camera monitor, convergence claimed on the criterion alone) and eyefuse's
defaults (`ServoConfig`'s safety limits, camera monitor and `require_evidence`; only the
test moves, gain, KF and criterion as the paper's). Prints, per loop, every run's status
and the statuses of the runs that end more than 100 mm and more than 10 m away. Figures
go in docs/benchmarks.md ("Monte Carlo at scale").
"""

from __future__ import annotations

import argparse
import collections

import numpy as np

from eyefuse.core.status import Status
from eyefuse.experiments.paper.settings import REPRODUCED
from eyefuse.experiments.streams import RunStreams
from eyefuse.methods import make_estimator
from eyefuse.servo import ServoConfig, servo

CHUNK = 2000


def configs() -> dict[str, ServoConfig]:
    paper = REPRODUCED.servo_config("5p|5mm")
    defaults = ServoConfig(
        test_moves_mm=paper.test_moves_mm, gain=paper.gain, termination=paper.termination
    )
    return {"paper's loop": paper, "eyefuse defaults": defaults}


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--runs", type=int, default=200_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    for name, config in configs().items():
        counts: dict[str, collections.Counter[str]] = collections.defaultdict(collections.Counter)
        for start in range(0, args.runs, CHUNK):
            runs = range(start, min(args.runs, start + CHUNK))
            streams = RunStreams(args.seed, runs)
            world = REPRODUCED.world(2, len(runs), streams.generator())
            result = servo(world, make_estimator("KF", kalman=REPRODUCED.kalman), config)
            d = world.residual_mm()
            for label, mask in (("all", d >= 0), ("> 100 mm", d > 100), ("> 10 m", d > 1e4)):
                codes, n = np.unique(result.status[mask], return_counts=True)
                counts[label].update(
                    {Status(c).name: int(k) for c, k in zip(codes, n, strict=True)}
                )
        print(f"{name}, {args.runs} runs, seed {args.seed}:")
        for label, by in counts.items():
            print(f"  {label}: {dict(by)}")


if __name__ == "__main__":
    main()
