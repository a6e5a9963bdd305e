"""The main job: the paper's peg-in-hole experiment (Section 4) on the simulated PUMA.

Procedure (paper Section 4): the marks are found in each camera's first image; three
test moves measure H; the Kalman servo brings the tool point to the goal, the target
plus dc = (0, 0, -50) mm (50 mm above the hole; the task frame's z points down); after
`retest_after` iterations new test moves near the target refine H; the combined criterion
d2 = 2 px or d3 = 1 mm stops the approach; a force-guarded move straight down inserts the
peg. The residual is measured from the scene's ground truth, for evaluation only.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from eyefuse.core.estimators import Estimator, KalmanFilter, LeastSquares
from eyefuse.core.safety import SafetyLimits
from eyefuse.core.status import Status
from eyefuse.core.termination import Termination
from eyefuse.scene._toml import Table, read_toml
from eyefuse.scene.config import SceneConfig, scene_config_from_table
from eyefuse.scene.evaluation import ErrorBudget
from eyefuse.servo import ServoConfig, ServoResult, servo
from eyefuse.vision.template import TrackerConfig

__all__ = [
    "DemoConfig",
    "DemoSummary",
    "PegInHoleResult",
    "ProcedureConfig",
    "load_demo_config",
    "run_demo",
    "run_peg_in_hole",
]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ProcedureConfig:
    """The paper's procedure.

    Attributes:
        estimator: "kalman" (the paper's KF, eq. 10-11) or "least_squares" (eq. 9).
        gain: s, down-scaling of each correction, 0 < s <= 1.
        termination: combined criterion, e.g. "2p|1mm" (d2 = 2 px or d3 = 1 mm).
        max_iterations: I_max.
        goal_offset_mm: dc, the goal relative to the target, task frame (z down), mm.
        test_move_mm: length of each test move, mm, along the paper's axes, z first:
            +z (down), then +x, then +y. Near the target the z move then starts at the
            goal and spans most of the depth interval dc spans, which is what R^j dc must
            carry into the images (the test moves do not return, so a z move made last
            would be measured 1.4 test-move lengths to the side). 35 mm leaves the ball
            8.5 mm above the cube for the x and y moves that follow.
        retest_after: new test moves after this many iterations (0: never).
        workspace_min_mm: (3,) corner of the safety box for the commanded tool point.
        workspace_max_mm: (3,) opposite corner; its z keeps the ball above the cube top.
    """

    estimator: str = "kalman"
    gain: float = 0.5
    termination: str = "2p|1mm"
    max_iterations: int = 60
    goal_offset_mm: tuple[float, float, float] = (0.0, 0.0, -50.0)
    test_move_mm: float = 35.0
    retest_after: int = 9
    workspace_min_mm: tuple[float, float, float] = (-250.0, 100.0, -200.0)
    workspace_max_mm: tuple[float, float, float] = (400.0, 550.0, 150.0)

    def servo_config(self) -> ServoConfig:
        """The servo settings this procedure implies."""
        t = self.test_move_mm
        return ServoConfig(
            test_moves_mm=((0.0, 0.0, t), (t, 0.0, 0.0), (0.0, t, 0.0)),
            gain=self.gain,
            termination=Termination.parse(self.termination, self.max_iterations),
            goal_offset_mm=self.goal_offset_mm,
            retest_after=self.retest_after or None,
            safety=SafetyLimits(
                workspace_min_mm=self.workspace_min_mm, workspace_max_mm=self.workspace_max_mm
            ),
        )

    def make_estimator(self) -> Estimator:
        return KalmanFilter() if self.estimator == "kalman" else LeastSquares()


@dataclass(frozen=True)
class DemoConfig:
    """Everything `eyefuse demo` reads from its TOML file."""

    scene: SceneConfig = field(default_factory=SceneConfig)
    tracking: TrackerConfig = field(default_factory=TrackerConfig)
    procedure: ProcedureConfig = field(default_factory=ProcedureConfig)


_TRACKING_KEYS = tuple(TrackerConfig.__dataclass_fields__)
_PROCEDURE_KEYS = tuple(ProcedureConfig.__dataclass_fields__)


def _procedure(t: Table) -> ProcedureConfig:
    base = ProcedureConfig()
    cfg = ProcedureConfig(
        estimator=t.choice("estimator", base.estimator, ("kalman", "least_squares")),
        gain=t.number("gain", base.gain, 0.01, 1.0),
        termination=t.string("termination", base.termination),
        max_iterations=t.integer("max_iterations", base.max_iterations, 1, 500),
        goal_offset_mm=t.vector("goal_offset_mm", base.goal_offset_mm, -200.0, 200.0),
        test_move_mm=t.number("test_move_mm", base.test_move_mm, 5.0, 150.0),
        retest_after=t.integer("retest_after", base.retest_after, 0, 500),
        workspace_min_mm=t.vector("workspace_min_mm", base.workspace_min_mm, -1000, 1000),
        workspace_max_mm=t.vector("workspace_max_mm", base.workspace_max_mm, -1000, 1000),
    )
    cfg.servo_config()  # refuses a bad termination string or box, naming the key
    return cfg


def _tracking(t: Table) -> TrackerConfig:
    base = TrackerConfig()
    return TrackerConfig(
        margin_px=t.integer("margin_px", base.margin_px, 0, 20),
        max_template_px=t.integer("max_template_px", base.max_template_px, 7, 101),
        search_px=t.integer("search_px", base.search_px, 4, 200),
        reacquire_px=t.integer("reacquire_px", base.reacquire_px, 4, 1000),
        min_score=t.number("min_score", base.min_score, 0.05, 1.0),
        smooth_px=t.number("smooth_px", base.smooth_px, 0.0, 5.0),
        min_contrast=t.number("min_contrast", base.min_contrast, 0.05, 1.0),
    )


def load_demo_config(path: str | Path | None = None) -> DemoConfig:
    """Read a demo TOML file ([scene], [[scene.cameras]], [tracking], [procedure]).

    Args:
        path: the file; None gives the defaults (those of examples/scene.toml).

    Raises:
        ConfigError: an unknown key or a bad value, named with what is allowed.
    """
    if path is None:
        return DemoConfig()
    top = Table("", read_toml(path), ("scene", "tracking", "procedure"))
    return DemoConfig(
        scene=scene_config_from_table(top.table("scene", _SCENE_TABLE_KEYS)),
        tracking=_tracking(top.table("tracking", _TRACKING_KEYS)),
        procedure=_procedure(top.table("procedure", _PROCEDURE_KEYS)),
    )


_SCENE_TABLE_KEYS = tuple(SceneConfig.__dataclass_fields__)


@dataclass(frozen=True)
class PegInHoleResult:
    """One run of the procedure, measured against the scene's ground truth.

    Attributes:
        status: how the approach ended.
        iterations: correction moves (test moves not counted).
        residual_mm: |m - (g + dc)|, tool point to goal when the approach stopped, mm.
        lateral_mm: horizontal distance of the tool point from the hole axis, mm.
        end_offset_mm: (3,) m - (g + dc), task frame, mm (Figure 5).
        inserted: the guarded move put the peg into the hole.
        depth_mm: how deep the tool point went below the hole's top face, mm.
        contact_force_n: contact force when the guarded move stopped, N.
        valid_fraction: (J,) share of frames in which each camera saw both marks.
        budget: where the residual comes from (stop, goal image, tool mark), mm.
        seconds: wall-clock seconds per stage.
        tool_px: (T, J, 2) tracked tool image in every frame (NaN where lost), px.
        target_px: (J, 2) tracked target in the last frame, px.
        goal_px: (J, 2) goal image in the last iteration (target + projected dc), px.
        first_images: J first images (RGB); empty unless asked for.
        last_images: J last images before the insertion (RGB); empty unless asked for.
    """

    status: Status
    iterations: int
    residual_mm: float
    lateral_mm: float
    end_offset_mm: FloatArray
    inserted: bool
    depth_mm: float
    contact_force_n: float
    valid_fraction: FloatArray
    budget: ErrorBudget
    seconds: dict[str, float]
    tool_px: FloatArray
    target_px: FloatArray
    goal_px: FloatArray
    first_images: list[NDArray[np.uint8]]
    last_images: list[NDArray[np.uint8]]


def run_peg_in_hole(
    config: DemoConfig, rng: np.random.Generator, keep_images: bool = False
) -> PegInHoleResult:
    """Run the paper's procedure once in the physics scene.

    Args:
        config: scene, tracking and procedure.
        rng: source of the image noise.
        keep_images: keep the first and last camera images in the result.
    """
    from eyefuse.scene.evaluation import error_budget
    from eyefuse.scene.world import SceneWorld

    t0 = time.perf_counter()
    proc = config.procedure
    with SceneWorld(config.scene, rng, config.tracking) as world:
        t_setup = time.perf_counter()
        result: ServoResult = servo(world, proc.make_estimator(), proc.servo_config())
        t_servo = time.perf_counter()
        goal = np.asarray(config.scene.hole_mm) + np.asarray(proc.goal_offset_mm)
        offset = world.tool_true_mm() - goal
        last = list(world.frames.last)
        goal_px = result.log.goal_px[-1, 0]
        final = world.observations[-1]
        used = final.valid[0] & (result.log.weights[-1, 0] > 0)  # the cameras the servo used
        budget = error_budget(world, final.tool_px[0], goal_px, goal, used)
        insertion = world.insert()
        t_insert = time.perf_counter()
        tool_px = np.stack([o.tool_px[0] for o in world.observations])
        valid = np.stack([o.valid[0] for o in world.observations])
        times = world.times
        hole = np.asarray(config.scene.hole_mm)
        lateral = float(np.linalg.norm((goal + offset - hole)[:2]))
        return PegInHoleResult(
            status=Status(int(result.status[0])),
            iterations=int(result.iterations[0]),
            residual_mm=float(np.linalg.norm(offset)),
            lateral_mm=lateral,
            end_offset_mm=offset,
            inserted=insertion.inserted,
            depth_mm=insertion.depth_mm,
            contact_force_n=float(insertion.force_n),
            valid_fraction=valid.mean(axis=0),
            budget=budget,
            seconds={
                "setup": t_setup - t0,
                "servo": t_servo - t_setup,
                "insertion": t_insert - t_servo,
                "render": times.render_s,
                "track": times.track_s,
                "control": times.control_s,
                "frames": float(times.frames),
            },
            tool_px=tool_px,
            target_px=world.observations[-1].target_px[0],
            goal_px=goal_px,
            first_images=list(world.frames.first) if keep_images else [],
            last_images=last if keep_images else [],
        )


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
                f"insertion: {'peg inserted' if self.inserted else 'NOT inserted'} "
                f"({self.depth_mm:.1f} mm deep)",
                f"time: {s['total']:.1f} s (render {s['render']:.2f}, track {s['track']:.3f}, "
                f"control {s['control']:.2f}); wrote {len(self.files)} files",
            ]
        )


def _grid(images: list[NDArray[np.uint8]], columns: int = 3) -> list[list[NDArray[np.uint8]]]:
    rows = [images[i : i + columns] for i in range(0, len(images), columns)]
    blank = np.zeros_like(images[0])
    return [row + [blank] * (len(rows[0]) - len(row)) for row in rows]


def _write_images(res: PegInHoleResult, out: Path) -> list[Path]:
    """Per camera: first and last image with the tracked trajectory; figure 6 montages."""
    from eyefuse._optional import import_cv2
    from eyefuse.vision.draw import draw_trajectory, montage

    cv2 = import_cv2()
    files, first_row, last_row = [], [], []
    for j, (first, last) in enumerate(zip(res.first_images, res.last_images, strict=True)):
        track = res.tool_px[:, j]
        a = draw_trajectory(first, track[:1], res.target_px[j], None, f"camera {j}: first")
        b = draw_trajectory(last, track, res.target_px[j], res.goal_px[j], f"camera {j}: last")
        for name, im in ((f"camera{j}_first.png", a), (f"camera{j}_last.png", b)):
            cv2.imwrite(str(out / name), im[:, :, ::-1])
            files.append(out / name)
        first_row.append(a)
        last_row.append(b)
    for name, row in (("figure6.png", last_row), ("first_images.png", first_row)):
        cv2.imwrite(str(out / name), montage(_grid(row))[:, :, ::-1])
        files.append(out / name)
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
    from eyefuse.experiments.common import write_json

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
