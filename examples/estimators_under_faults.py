"""The paper's KF, the KF-Jacobian baseline and km-rls (with and without its goal-jump
screening) under every simulated camera failure.

    .venv/bin/python examples/estimators_under_faults.py

Camera 3 of the paper's three fails (`eyefuse.FAULTS`), σ = 2.2 px, the reproduced
gain, 500 runs, 50 correction moves, the servo's camera monitor on; prints the median and
mean true residual, mm.
"""

from __future__ import annotations

import numpy as np

import eyefuse
from eyefuse.experiments.paper.settings import REPRODUCED

METHODS = ("paper-kf", "kf-jacobian", "km-rls", "km-rls unscreened")


def main(runs: int = 500, seed: int = 1, noise_px: float = 2.2) -> None:
    print("fault".ljust(22) + "".join(m.rjust(18) for m in METHODS))
    for name, fault in eyefuse.FAULTS.items():
        cells = []
        for method in METHODS:
            rng = np.random.default_rng(seed)
            scenario = eyefuse.sample_scenario(runs, rng)
            cameras = eyefuse.paper_cameras(3, distance_mm=REPRODUCED.camera_distance_mm)
            world = eyefuse.SimWorld(cameras, scenario, noise_px, rng, faults={2: fault})
            config = eyefuse.ServoConfig(
                gain=REPRODUCED.gain, termination=eyefuse.Termination((), 50)
            )
            if method == "km-rls unscreened":  # the goal-jump test switched off
                estimator = eyefuse.KnownMotionRLS(eyefuse.RLSSettings(jump_chi2=np.inf))
            else:
                estimator = eyefuse.make_estimator(
                    method, cameras=cameras, kalman=REPRODUCED.kalman
                )
            eyefuse.servo(world, estimator, config)
            d = world.residual_mm()
            cells.append(f"{np.median(d):.2f} / {d.mean():.1f}")
        print(name.ljust(22) + "".join(c.rjust(18) for c in cells))


if __name__ == "__main__":
    main()
