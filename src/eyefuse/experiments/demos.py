"""The demos: `eyefuse demo` (the peg-in-hole procedure in the MuJoCo scene, with images)
and `eyefuse demo --sim` (one simulated approach that explains itself).

Both only *use* the product: `eyefuse.scene.procedure` for the scene, `eyefuse.servo` with
the paper's reproduced settings for the simulation.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..core.health import HealthSettings
from ..core.status import Status
from ..errors import ConfigError
from ..methods import make_estimator
from ..servo import servo
from .common import atomic_write, write_json
from .paper.settings import REPRODUCED

if TYPE_CHECKING:
    from ..scene.config import DemoConfig
    from ..scene.procedure import PegInHoleResult

__all__ = ["DemoSummary", "run_demo", "run_nodes_demo", "run_sim_demo"]


@dataclass(frozen=True)
class DemoSummary:
    """What `eyefuse demo` reports (also written to summary.json)."""

    status: str
    iterations: int
    residual_mm: float
    lateral_mm: float
    inserted: bool
    depth_mm: float
    cameras: int
    test_moves: int
    seed: int
    seconds: dict[str, float]
    files: list[str]

    def text(self) -> str:
        """A short human-readable account."""
        s = self.seconds
        return "\n".join(
            [
                f"PUMA 560 in MuJoCo, {self.cameras} rendered uncalibrated cameras, template "
                "tracking from pixels only",
                f"approach: {self.status} after {self.iterations} iterations "
                f"(+{self.test_moves} test moves); "
                f"residual {self.residual_mm:.2f} mm from the goal 50 mm above the hole "
                f"({self.lateral_mm:.2f} mm off the hole axis)",
                (
                    f"insertion: {'peg inserted' if self.inserted else 'NOT inserted'} "
                    f"({self.depth_mm:.1f} mm deep)"
                    if math.isfinite(self.depth_mm)
                    else "insertion: not attempted (the approach did not converge)"
                ),
                f"time: {s['total']:.1f} s (render {s['render']:.2f}, track {s['track']:.3f}, "
                f"control {s['control']:.2f}); wrote {len(self.files)} files",
            ]
        )


def _grid(images: list[NDArray[np.uint8]], columns: int = 3) -> list[list[NDArray[np.uint8]]]:
    rows = [images[i : i + columns] for i in range(0, len(images), columns)]
    blank = np.zeros_like(images[0])
    return [row + [blank] * (len(rows[0]) - len(row)) for row in rows]


def _write_png(cv2: Any, path: Path, rgb: NDArray[np.uint8]) -> Path:
    """Write an RGB image atomically; OpenCV reports a failed write by returning False."""

    def write(temporary: Path) -> None:
        if not cv2.imwrite(str(temporary), rgb[:, :, ::-1]):
            raise OSError(f"OpenCV could not write {path}")

    return atomic_write(path, write)


def _write_images(res: PegInHoleResult, out: Path) -> list[Path]:
    """Per camera: first and last image with the tracked trajectory; figure 6 montages."""
    from .._optional import import_cv2
    from ..vision.draw import draw_trajectory, montage

    cv2 = import_cv2()
    files, first_row, last_row = [], [], []
    for j, (first, last) in enumerate(zip(res.first_images, res.last_images, strict=True)):
        track = res.tool_px[:, j]
        a = draw_trajectory(first, track[:1], res.target_px[j], None, f"camera {j}: first")
        b = draw_trajectory(last, track, res.target_px[j], res.goal_px[j], f"camera {j}: last")
        for name, im in ((f"camera{j}_first.png", a), (f"camera{j}_last.png", b)):
            files.append(_write_png(cv2, out / name, im))
        first_row.append(a)
        last_row.append(b)
    for name, row in (("figure6.png", last_row), ("first_images.png", first_row)):
        files.append(_write_png(cv2, out / name, montage(_grid(row))))
    return files


def run_demo(
    config: DemoConfig | str | Path | None = None, out_dir: str | Path = "out/demo", seed: int = 1
) -> DemoSummary:
    """`eyefuse demo`: one run with images, figure 6 and summary.json in `out_dir`.

    Args:
        config: a DemoConfig, a TOML path, or None for the defaults.
        out_dir: output directory (created).
        seed: seed of the image noise.
    """
    from ..scene.config import DemoConfig, load_demo_config
    from ..scene.procedure import run_peg_in_hole

    t0 = time.perf_counter()
    cfg = config if isinstance(config, DemoConfig) else load_demo_config(config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    res = run_peg_in_hole(cfg, np.random.default_rng(seed), keep_images=True)
    files = _write_images(res, out)
    seconds = {k: v for k, v in res.seconds.items() if k != "frames"}
    seconds["total"] = time.perf_counter() - t0
    summary = DemoSummary(
        status=res.status.name,
        iterations=res.iterations,
        residual_mm=res.residual_mm,
        lateral_mm=res.lateral_mm,
        inserted=res.inserted,
        depth_mm=res.depth_mm,
        cameras=cfg.scene.n_cameras,
        test_moves=3 * (2 if 0 < cfg.procedure.retest_after < res.iterations else 1),
        seed=seed,
        seconds=seconds,
        files=[str(f) for f in files] + [str(out / "summary.json")],
    )
    data: dict[str, Any] = asdict(summary)
    data["end_offset_mm"] = res.end_offset_mm
    data["valid_fraction"] = res.valid_fraction
    data["contact_force_n"] = res.contact_force_n
    data["error_budget_mm"] = asdict(res.budget)
    data["frames"] = int(res.seconds["frames"])
    write_json(out, "summary", data)
    return summary


def run_nodes_demo(
    config: Path | None = None,
    out_dir: str | Path = "out/demo-nodes",
    seed: int = 1,
    method: str | None = None,
) -> str:
    """`eyefuse demo --nodes`: the demo's rig as separate processes on loopback.

    One servo node (the hub), one robot node driving the MuJoCo PUMA and one camera node
    per camera rendering it (`nodes.rig.SimulatedRig`), with the same configuration and
    seed as `eyefuse demo`, so the servo sees the same images and ends where the
    in-process demo ends. The servo records every message into `out_dir/rig.mcap`
    (`eyefuse replay` re-runs it) and writes `out_dir/summary.json`; each node's log is
    in `out_dir/logs/`.

    Returns:
        A short human-readable account of the run.

    Raises:
        RigFailed: the servo wrote no summary (a node's log tail says why).
    """
    from ..nodes.rig import SimulatedRig, free_endpoint, run_rig
    from ..scene.config import load_demo_config

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_cameras = load_demo_config(config).scene.n_cameras  # refuses a bad file before starting
    recording = out / "rig.mcap"
    servo_args = ("--record", str(recording), *(("--method", method) if method else ()))
    rig = SimulatedRig(
        n_cameras=n_cameras,
        seed=seed,
        config=config,
        endpoint=free_endpoint(),
        servo_args=servo_args,
    )
    start = time.perf_counter()
    code, summary = run_rig(rig, out)
    seconds = time.perf_counter() - start
    network = summary.get("network", {})
    used = {name: c.get("used", 0) for name, c in network.get("cameras", {}).items()}
    inserted = summary.get("inserted")
    lines = [
        f"the rig as {len(rig.nodes(out))} processes on loopback: servo (hub), robot (the "
        f"MuJoCo PUMA 560), {n_cameras} camera nodes rendering and tracking their views",
        f"approach: {summary['status']} after {summary['iterations']} iterations "
        f"(+{summary.get('test_moves', 3)} test moves); residual "
        f"{summary['residual_mm']:.2f} mm from the goal, measured from the robot's report "
        f"({summary['lateral_mm']:.2f} mm off the hole axis)",
        "insertion: "
        + (
            "not attempted (the approach did not converge)"
            if inserted is None
            else "peg inserted"
            if inserted
            else "NOT inserted"
        )
        + (f" ({summary['depth_mm']:.1f} mm deep)" if summary.get("depth_mm") is not None else "")
        + (f"; {summary['stop_reason']}" if summary.get("stop_reason") else ""),
        "frames used per camera: " + ", ".join(f"{k} {v}" for k, v in used.items()),
        f"time: {seconds:.1f} s with start-up; servo exit status {code}",
        f"wrote {out / 'summary.json'}, {recording} (eyefuse replay {recording}), "
        f"logs in {out / 'logs'}",
    ]
    return "\n".join(lines)


def run_sim_demo(out: Path, seed: int = 1, cameras: int = 3, method: str = "paper") -> str:
    """Run one simulated approach; write `out/approach.png` and `out/summary.json`.

    Args:
        out: output directory (created).
        seed: seed of the scenario and the pixel noise.
        cameras: number of the paper's cameras.
        method: a name in `eyefuse.scene.procedure.PROCEDURES`; the simulation runs that
            procedure's estimator ("paper": the paper's KF; "km-rls": eyefuse's) in the
            servo the paper's settings reproduced in simulation imply (`REPRODUCED`: its
            gain, test moves and criterion 5p|5mm), as `reproduce compare` does. The
            scene's gain and stopping rule are the scene's: its covariance stop at 0.3 mm
            is not reached with the simulation's 4.5 px noise and 2 m cameras.

    Returns:
        A short human-readable account of the run.
    """
    from ..scene.procedure import PROCEDURES
    from .plots import approach_figure

    if method not in PROCEDURES:
        raise ConfigError("method", method, "one of " + ", ".join(PROCEDURES))

    estimator = make_estimator(PROCEDURES[method].estimator, kalman=REPRODUCED.kalman)
    name = "Kalman servo" if method == "paper" else f"{method} servo"
    config = replace(
        REPRODUCED.servo_config("5p|5mm"),
        health=HealthSettings(),
        calibration_moves=PROCEDURES[method].calibration_moves,
    )
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    world = REPRODUCED.world(cameras, 1, rng)
    begin = float(world.residual_mm()[0])
    result = servo(world, estimator, config)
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
    if method != "paper":
        summary["method"] = method
    json_path = write_json(out, "summary", summary)
    errors = np.linalg.norm(result.log.error_mm[:, 0], axis=-1)
    lines = [
        f"simulated world: {cameras} pinhole cameras ~2 m away, noise σ = "
        f"{REPRODUCED.noise_px:.2f} px, the controller knows none of them",
        f"start {begin:.0f} mm from the target; 3 test moves of {REPRODUCED.test_move_mm:g} mm",
        f"{name}, gain s = {config.gain}: estimated error per iteration "
        + " ".join(f"{e:.0f}" for e in errors[:12])
        + (" ..." if errors.size > 12 else "")
        + " mm",
        f"stopped by {status.name} after {int(result.iterations[0])} iterations: true residual "
        f"{residual:.2f} mm ({seconds:.2f} s)",
        f"wrote {png} and {json_path}",
    ]
    return "\n".join(lines)
