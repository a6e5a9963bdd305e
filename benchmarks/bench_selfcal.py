"""Self-calibration: one batched Gauss–Newton step for M cameras against scipy per camera.

    python benchmarks/bench_selfcal.py [--cameras 6000] [--points 60] [--scipy 50]

M cameras (the perspective estimator's B runs × J cameras) with N noisy points each:
`BatchCameras.refine` (one robust Gauss–Newton step for all of them, numpy) against
`core.selfcal.calibrate` (scipy.optimize.least_squares, one camera per call, from its
own start), per camera. Why `batch.py` is hand-written: the estimator refines every
camera of every run every frame. Figures: docs/selfcal.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from eyefuse.core.selfcal import BatchCameras, calibrate
from eyefuse.sim.camera import PinholeCamera, look_at


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", type=int, default=6000)
    parser.add_argument("--points", type=int, default=60)
    parser.add_argument("--scipy", type=int, default=50, help="scipy calls to time")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    centre = np.array([800.0, -600.0, 400.0])
    cam = PinholeCamera(look_at(centre, np.zeros(3)), centre, k1=-0.2)
    M, N = args.cameras, args.points
    X = rng.uniform(-60, 60, (M, N, 3))
    px = cam.project(X)[0] + rng.normal(0, 1, (M, N, 2))
    w, sigma = np.ones((M, N)), np.ones(M)
    cams = BatchCameras.from_dlt(X, px, w)
    cams.refine(X, px, w, sigma)  # warm up
    t0 = time.perf_counter()
    cams.refine(X, px, w, sigma)
    step = time.perf_counter() - t0
    t0 = time.perf_counter()
    for m in range(args.scipy):
        calibrate(X[m], px[m], noise_px=1.0)
    per_call = (time.perf_counter() - t0) / args.scipy
    print(f"batched step: {step:.3f} s for {M} cameras x {N} points "
          f"({1e3 * step / M:.3f} ms a camera)")  # fmt: skip
    print(f"scipy calibrate: {1e3 * per_call:.1f} ms a camera ({args.scipy} calls)")


if __name__ == "__main__":
    main()
