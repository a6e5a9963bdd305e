"""A simulated positioning run that explains itself: `eyefuse demo --sim`.

Three uncalibrated pinhole cameras, pixel noise as in the paper, the paper's Kalman
filter and combined criterion; prints what happened and writes a figure and a summary.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from .core.estimators import KalmanFilter
from .core.status import Status
from .experiments.common import write_json
from .experiments.paper.settings import REPRODUCED
from .experiments.plots import approach_figure
from .servo import servo

__all__ = ["run_sim_demo"]


def run_sim_demo(out: Path, seed: int = 1, cameras: int = 3) -> str:
    """Run one simulated approach; write `out/approach.png` and `out/summary.json`.

    Returns:
        A short human-readable account of the run.
    """
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    world = REPRODUCED.world(cameras, 1, rng)
    begin = float(world.residual_mm()[0])
    result = servo(world, KalmanFilter(REPRODUCED.kalman), REPRODUCED.servo_config("5p|5mm"))
    seconds = time.perf_counter() - start
    residual = float(world.residual_mm()[0])
    status = Status(int(result.status[0]))
    out.mkdir(parents=True, exist_ok=True)
    png = approach_figure(
        result.trajectory_mm[:, 0],
        world.target[0],
        result.log.tool_px[:, 0],
        result.log.goal_px[:, 0],
        out / "approach.png",
        f"Simulated approach, {cameras} uncalibrated cameras: {residual:.1f} mm left",
    )
    summary = {
        "world": "simulation",
        "cameras": cameras,
        "seed": seed,
        "status": status.name,
        "iterations": int(result.iterations[0]),
        "start_distance_mm": begin,
        "residual_mm": residual,
        "seconds": {"total": seconds},
    }
    json_path = write_json(out, "summary", summary)
    errors = np.linalg.norm(result.log.error_mm[:, 0], axis=-1)
    lines = [
        f"simulated world: {cameras} pinhole cameras ~2 m away, noise σ = "
        f"{REPRODUCED.noise_px:.2f} px, the controller knows none of them",
        f"start {begin:.0f} mm from the target; 3 test moves of {REPRODUCED.test_move_mm:g} mm",
        f"Kalman servo, gain s = {REPRODUCED.gain}: estimated error per iteration "
        + " ".join(f"{e:.0f}" for e in errors[:12])
        + (" ..." if errors.size > 12 else "")
        + " mm",
        f"stopped by {status.name} after {int(result.iterations[0])} iterations: true residual "
        f"{residual:.2f} mm ({seconds:.2f} s)",
        f"wrote {png} and {json_path}",
    ]
    return "\n".join(lines)
