"""What the servo's checks do with a misbehaving arm and with weak camera geometry.

    python examples/safety_checks.py [--runs 500] [--seed 1]

Prints two tables (the figures quoted in docs/safety.md):
1. every robot fault of `eyefuse.sim.robot_faults` on three paper cameras (σ = 1 px):
   the statuses the runs end with, and the worst distance the real tool got outside a
   ±500 mm box;
2. two cameras whose optical axes are 0°-90° apart (σ = √5 px): how many runs the servo
   refuses as undetermined, and how far the runs that claim convergence really are.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

import eyefuse
from eyefuse.sim import pair_apart
from eyefuse.sim import robot_faults as arm

BOX = eyefuse.SafetyLimits(workspace_min_mm=(-500.0,) * 3, workspace_max_mm=(500.0,) * 3)


def robot_table(runs: int, seed: int) -> None:
    faults = [None, arm.Stalled(), arm.Stalled(after=6), arm.Scaled(10.0, after=3),
              arm.Scaled(0.5), arm.AxisFlipped(0), arm.AxesSwapped(0, 1), arm.Rotated(),
              arm.LostSteps(0.3)]  # fmt: skip
    print(f"{'robot fault':28} {'statuses':44} {'outside box':>11} {'false claims':>12}")
    for fault in faults:
        rng = np.random.default_rng(seed)
        scenario = eyefuse.sample_scenario(runs, rng)
        sim = eyefuse.SimWorld(eyefuse.paper_cameras(3), scenario, 1.0, rng)
        world = sim if fault is None else arm.MisbehavingRobot(sim, fault, rng)
        result = eyefuse.servo(world, eyefuse.KalmanFilter(), eyefuse.ServoConfig(safety=BOX))
        statuses = Counter(s.name for s in result.statuses())
        outside = max(0.0, float(np.abs(result.trajectory_mm).max()) - 500.0)
        converged = np.array([s.converged for s in result.statuses()])
        false = int(np.sum(converged & (sim.residual_mm() > 50.0)))
        name = "none" if fault is None else repr(fault)
        text = ", ".join(f"{k} {v}" for k, v in statuses.most_common())
        print(f"{name[:28]:28} {text[:44]:44} {outside:9.0f}mm {false:12d}")


def geometry_table(runs: int, seed: int) -> None:
    print(f"\n{'axes apart':>10} {'config':>8} {'undetermined':>12} {'converged':>9} "
          f"{'median d':>9} {'claims > 50 mm':>14}")  # fmt: skip
    for angle in (0.0, 5.0, 15.0, 30.0, 90.0):
        for label, config in (
            ("paper", eyefuse.ServoConfig(test_move_growth=0, require_evidence=False)),
            ("default", eyefuse.ServoConfig()),
        ):
            rng = np.random.default_rng(seed)
            scenario = eyefuse.sample_scenario(runs, rng)
            sim = eyefuse.SimWorld(pair_apart(angle), scenario, np.sqrt(5), rng)
            try:
                result = eyefuse.servo(sim, eyefuse.KalmanFilter(), config)
            except eyefuse.RankDeficientError:
                print(f"{angle:9.0f}° {label:>8} {'refused':>12}")
                continue
            statuses = result.statuses()
            converged = np.array([s.converged for s in statuses])
            residual = sim.residual_mm()
            undetermined = sum(s == eyefuse.Status.UNDETERMINED for s in statuses)
            median = float(np.median(residual[converged])) if converged.any() else float("nan")
            false = int(np.sum(converged & (residual > 50.0)))
            print(f"{angle:9.0f}° {label:>8} {undetermined:12d} {int(converged.sum()):9d} "
                  f"{median:8.1f}mm {false:14d}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=500)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    robot_table(args.runs, args.seed)
    geometry_table(args.runs, args.seed)


if __name__ == "__main__":
    main()
