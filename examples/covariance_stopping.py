"""The paper's step-based stop against the covariance stopping rule (issue 5).

    .venv/bin/python examples/covariance_stopping.py

Two cameras at the reproduced reading of the paper (gain s, pixel noise σ), 1000 runs,
I_max = 200: how many moves each rule makes and where the tool ends.
"""

from __future__ import annotations

import numpy as np

import eyefuse
from eyefuse.experiments.paper.settings import REPRODUCED

RULES = {
    "5p|5mm (paper)": eyefuse.Termination.parse("5p|5mm", 200),
    "cov<2mm": eyefuse.Termination((eyefuse.CovarianceStop(2.0),), 200),
    "cov<2mm or gain<0.02mm": eyefuse.Termination(
        (eyefuse.CovarianceStop(2.0, min_gain_mm=0.02),), 200
    ),
}


def main(runs: int = 1000, seed: int = 1) -> None:
    s = REPRODUCED
    print(f"σ = {s.noise_px} px, s = {s.gain}, {runs} runs, paper cameras (J = 2)")
    for method in ("paper-kf", "km-rls"):
        for label, termination in RULES.items():
            rng = np.random.default_rng(seed)
            scenario = eyefuse.sample_scenario(runs, rng, s.travel_mm, s.target_spread_mm)
            cameras = eyefuse.paper_cameras(2, distance_mm=s.camera_distance_mm)
            world = eyefuse.SimWorld(cameras, scenario, s.noise_px, rng)
            config = eyefuse.ServoConfig(gain=s.gain, termination=termination)
            result = eyefuse.servo(
                world, eyefuse.make_estimator(method, cameras=cameras, kalman=s.kalman), config
            )
            d = world.residual_mm()
            by = {status.name: n for status, n in result.status_counts().items()}
            print(
                f"{method:9s} {label:24s} moves {result.iterations.mean():6.1f}  "
                f"d {d.mean():5.2f} mm  p95 {np.percentile(d, 95):5.2f} mm  {by}"
            )


if __name__ == "__main__":
    main()
