"""`eyefuse reproduce orientation-offset`: the three stages with a goal offset Δc given in
the target's frame, and the perspective bias it brings (issue 11, docs/orientation.md).

Cells: Δc ∈ {0, 50 mm along the target's z axis} × pixel noise σ ∈ {0, √5} px, J = 2
paper cameras at 2.2 m, `servo.pose.pose_servo` with `km-rls` in every stage (50 moves a
stage, s = 0.425, the orientation stage's defaults), the tool starting 60 mm from the
target and 30° off. Scored by the true orientation error and the true distance to the
goal g + R_target Δc after the last stage.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from ...core.termination import Termination
from ...methods import make_estimator
from ...servo import ServoConfig
from ...servo.pose import orientation_config, pose_servo, rotation_rls
from ...sim import paper_cameras
from ...sim.pose import PoseSimWorld, sample_pose_scenario
from .. import register
from ..chunks import COUPLED_CHUNK, plan
from ..common import Options, Report, compare_table, progress, write_csv, write_json
from ..streams import RunStreams
from .orientation_runs import MOVES, SETTINGS, marks

__all__ = ["OFFSETS_MM"]

OFFSETS_MM = (0.0, 50.0)
NOISES = (0.0, math.sqrt(5.0))
START_OFFSET_MM = 60.0


def _block(offset: float, noise: float, runs: range, seed: int, key: int) -> np.ndarray:
    """(2, B): orientation error (deg) and distance to the goal (mm) after the stages."""
    cameras = paper_cameras(2, distance_mm=SETTINGS["camera_distance_mm"])
    rng = RunStreams(seed, runs, (3, key)).generator()
    scenario = sample_pose_scenario(len(runs), rng, START_OFFSET_MM, SETTINGS["rotation_error_deg"])
    world = PoseSimWorld(cameras, scenario, marks(), noise, rng)
    dc = (0.0, 0.0, offset)
    position = ServoConfig(
        termination=Termination((), MOVES),
        gain=SETTINGS["gain"],
        goal_offset_mm=dc,
        frames_per_pose=SETTINGS["frames_per_pose"],
    )
    pose_servo(
        world, lambda: make_estimator("km-rls"), rotation_rls, position, orientation_config()
    )
    goal = scenario.target + scenario.target_rotation.apply(np.array(dc))
    return np.stack([world.orientation_error_deg(), np.linalg.norm(world.tool - goal, axis=1)])


@register(
    "orientation-offset",
    "Beyond the paper: position, orientation, position with Δc in the target's frame",
    1000,
)
def orientation_offset(options: Options) -> Report:
    cells = list(itertools.product(OFFSETS_MM, NOISES))
    blocks = plan(options.n_runs, COUPLED_CHUNK)
    tasks = [(i, b) for i in range(len(cells)) for b in blocks]
    rows: list[dict[str, Any]] = []
    bar = progress(tasks, len(tasks), "orientation-offset", options.progress)
    for i, group in itertools.groupby(bar, key=lambda t: t[0]):
        offset, noise = cells[i]
        parts = [_block(offset, noise, b, options.seed, i) for _, b in group]
        a = np.concatenate(parts, axis=1)
        rows.append(
            {
                "offset_mm": offset,
                "noise_px": noise,
                "runs": a.shape[1],
                "angle_mean_deg": float(a[0].mean()),
                "angle_p95_deg": float(np.percentile(a[0], 95)),
                "goal_mean_mm": float(a[1].mean()),
                "goal_p95_mm": float(np.percentile(a[1], 95)),
            }
        )
    data = {
        "rows": rows,
        "settings": {**SETTINGS, "start_offset_mm": START_OFFSET_MM, "cameras": 2,
                     "estimator": "km-rls", "runs": options.n_runs, "seed": options.seed},
    }  # fmt: skip
    files = (
        write_json(options.out, "orientation_offset", data),
        write_csv(options.out, "orientation_offset", rows),
    )
    header = ["Δc mm", "σ px", "angle mean", "angle p95", "goal mean", "goal p95"]
    table = [
        [r["offset_mm"], r["noise_px"], r["angle_mean_deg"], r["angle_p95_deg"],
         r["goal_mean_mm"], r["goal_p95_mm"]]
        for r in rows
    ]  # fmt: skip
    return Report(compare_table(header, table, 3), files, data)
