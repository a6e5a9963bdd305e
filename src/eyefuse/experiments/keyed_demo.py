"""`eyefuse demo --task keyed`: one keyed-peg run in the MuJoCo scene, with images.

The same files and summary.json fields as `eyefuse demo` (`experiments.demos`), plus
`orientation_error_deg`, the peg tip's residual, the block's pose and how each stage of
`pose_servo` ended. Only uses the product: `scene.keyed_run.run_keyed`.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .common import write_json
from .demos import DemoSummary, _write_images

if TYPE_CHECKING:
    from ..scene.config import DemoConfig

__all__ = ["KeyedSummary", "run_keyed_demo"]


@dataclass(frozen=True)
class KeyedSummary(DemoSummary):
    """`DemoSummary` with the orientation (also written to summary.json)."""

    orientation_error_deg: float = float("nan")
    tip_residual_mm: float = float("nan")

    def text(self) -> str:
        lines = super().text().split("\n")
        lines[0] += "; keyed peg, the block turned and tilted at random"
        lines.insert(
            2,
            f"orientation: {self.orientation_error_deg:.2f}° from the hole's frame; the peg's "
            f"tip {self.tip_residual_mm:.2f} mm from 50 mm above the hole on its axis",
        )
        return "\n".join(lines)


def run_keyed_demo(
    config: DemoConfig | None = None,
    out_dir: str | Path = "out/demo",
    seed: int = 1,
    perspective: str | None = None,
) -> KeyedSummary:
    """One keyed run: the block's pose and the image noise from `seed`; images, figure 6
    and summary.json in `out_dir`.

    Args:
        config: scene, tracking and the position stages' procedure (None: the one
            `reproduce keyed` runs, `experiments.beyond.keyed.base_config`).
        out_dir: output directory (created).
        seed: seed of the block's pose and the image noise.
        perspective: the refined stages' goal images (`scene.keyed_goal.Perspective`;
            None: `DEFAULT_PERSPECTIVE`).
    """
    from ..scene.keyed import sample_block_pose
    from ..scene.keyed_goal import DEFAULT_PERSPECTIVE
    from ..scene.keyed_run import run_keyed
    from .beyond.keyed import base_config

    t0 = time.perf_counter()
    cfg = config or base_config()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    block = sample_block_pose(rng)
    res = run_keyed(
        cfg, block, rng, keep_images=True, perspective=perspective or DEFAULT_PERSPECTIVE
    )
    files = _write_images(res, out)  # type: ignore[arg-type]
    seconds = {k: v for k, v in res.seconds.items() if k != "frames"}
    seconds["total"] = time.perf_counter() - t0
    summary = KeyedSummary(
        status=res.status.name,
        iterations=int(sum(res.iterations)),
        residual_mm=res.residual_mm,
        lateral_mm=res.lateral_mm,
        inserted=res.inserted,
        depth_mm=res.depth_mm,
        cameras=cfg.scene.n_cameras,
        test_moves=3 * len(res.iterations)
        + 3 * (0 < cfg.procedure.retest_after < res.iterations[0]),
        seed=seed,
        seconds=seconds,
        files=[str(f) for f in files] + [str(out / "summary.json")],
        orientation_error_deg=res.orientation_error_deg,
        tip_residual_mm=res.tip_residual_mm,
    )
    data: dict[str, Any] = asdict(summary)
    data["end_offset_mm"] = res.end_offset_mm
    data["valid_fraction"] = res.valid_fraction
    data["contact_force_n"] = res.contact_force_n
    data["error_budget_mm"] = None if res.budget is None else asdict(res.budget)
    data["frames"] = int(res.seconds["frames"])
    data["task"] = "keyed"
    data["block"] = asdict(block)
    data["stages"] = list(res.stages)
    data["stage_iterations"] = list(res.iterations)
    write_json(out, "summary", data)
    return summary
