"""The runs of `eyefuse reproduce orientation`: one block of one cell, its bound, its tally.

A block is at most `COUPLED_CHUNK` runs (the servo couples the runs of a call through
new test moves, as in compare and faults). Every method of a cell sees the same poses,
cameras and noise (each run draws from its own stream, `experiments.streams`, and every
world of a block starts the streams over). The orientation error after n correction
turns is the TRUE angle between the tool's and the target's frames when frame n is
taken (`_TrueAngles`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...baselines.calibrated import CameraRig
from ...bounds import (
    mean_distance,
    orientation_affine_bound,
    orientation_bound,
    pose_information,
)
from ...core.estimators import Estimate, Estimator, EstimatorWrapper, Frame
from ...core.orientation import OrientationView
from ...core.orientation.contrasts import helmert
from ...core.status import Status
from ...methods import make_estimator
from ...servo import servo
from ...servo.pose import orientation_config, rotation_rls
from ...sim import Fault, PinholeCamera, paper_cameras
from ...sim.pose import PoseScenario, PoseSimWorld, TrackMarks, axis_marks, sample_pose_scenario
from ..chunks import Mean, Quantile
from ..streams import RunStreams

__all__ = [
    "BOUNDS",
    "CHECKPOINTS",
    "METHODS",
    "MOVES",
    "SETTINGS",
    "AngleTally",
    "BlockResult",
    "nominal_bounds",
    "run_block",
]

MOVES = 50
BOUNDS = ("calibrated", "affine")
"""The bounds every cell reports (`nominal_bounds`)."""
CHECKPOINTS = (10, 20, 50)
SETTINGS: dict[str, Any] = {
    "gain": 0.425,  # the reproduced s of the point servo (REPRODUCED.gain)
    "camera_distance_mm": 2200.0,
    "mark_arm_mm": 100.0,
    "points": 4,
    "rotation_error_deg": 30.0,
    "position_error_mm": 2.0,
    "frames_per_pose": 4,
    "moves": MOVES,
}
"""The settings every cell shares (recorded in orientation.json)."""

METHODS: dict[str, tuple[Callable[[], Estimator], float]] = {
    "paper-ls": (lambda: make_estimator("paper-ls"), SETTINGS["gain"]),
    "paper-kf": (lambda: make_estimator("paper-kf"), SETTINGS["gain"]),
    "km-rls": (rotation_rls, SETTINGS["gain"]),
    "km-rls-s1": (rotation_rls, 1.0),
    "km-rls-turn": (lambda: make_estimator("km-rls-turn"), SETTINGS["gain"]),
    "km-rls-turn-s1": (lambda: make_estimator("km-rls-turn"), 1.0),
}
"""name -> (estimator factory, gain s): the point servo's estimators, unchanged, in the
orientation stage (`km-rls` with κ for turns, `servo.pose.ROTATION_CURVATURE`), and
`km-rls-turn` (`core.orientation.turn_rls`: the contrasts linear in the rotation matrix)."""


def marks() -> TrackMarks:
    return axis_marks(SETTINGS["mark_arm_mm"], SETTINGS["points"])


class _TrueAngles(EstimatorWrapper):
    """Evaluation only: the world's true orientation error (B,) deg at every frame."""

    def __init__(self, inner: Estimator, world: PoseSimWorld) -> None:
        super().__init__(inner)
        self.world = world
        self.angles: list[np.ndarray] = []

    def update(self, frame: Frame) -> Estimate:
        self.angles.append(self.world.orientation_error_deg())
        return super().update(frame)


@dataclass(frozen=True)
class BlockResult:
    """One block: per method the error after n = 0..MOVES turns (MOVES + 1, B) deg and the
    final statuses (B,); the bounds (`nominal_bounds`: kind -> n -> (B,) deg) at the
    checkpoints (empty when not asked for)."""

    angle_deg: dict[str, np.ndarray]
    status: dict[str, np.ndarray]
    bound_deg: dict[str, dict[int, np.ndarray]]


def scenario_for(streams: RunStreams) -> tuple[PoseScenario, np.random.Generator]:
    rng = streams.generator()
    scenario = sample_pose_scenario(
        streams.n_runs,
        rng,
        position_error_mm=SETTINGS["position_error_mm"],
        rotation_error_deg=SETTINGS["rotation_error_deg"],
    )
    return scenario, rng


def nominal_bounds(
    cameras: list[PinholeCamera],
    scenario: PoseScenario,
    test_move_deg: float,
    noise_px: float,
    ns: tuple[int, ...] = CHECKPOINTS,
) -> dict[str, dict[int, np.ndarray]]:
    """The orientation bounds as mean angles (B,) deg after n frames, along the noise-free
    approach (the test frames at the start orientation turned by the test moves,
    `frames_per_pose` each, then the error (1 − s)^k e₀ of the turn e₀ left after them):

    - "calibrated": `bounds.orientation_bound` (known cameras and mark layouts);
    - "affine": `bounds.orientation_affine_bound` (unknown contrast Jacobians, the
      position's affine bound for the contrasts: what an uncalibrated method can know).
    """
    from scipy.spatial.transform import Rotation  # on use: see sim.pose

    fpp, s, m = SETTINGS["frames_per_pose"], SETTINGS["gain"], marks()
    B, n_max = scenario.start.shape[0], max(ns)
    rot = scenario.start_rotation
    tests = [rot]
    for i in range(3):
        rot = rot * Rotation.from_rotvec(np.eye(3)[i] * np.deg2rad(test_move_deg))
        tests.append(rot)
    goal = scenario.target_rotation
    e0 = (goal.inv() * rot).as_rotvec()  # (B, 3) rad, target frame
    decay = (1.0 - s) ** np.arange(n_max)
    test_path = [t for t in tests for _ in range(fpp)]
    path = [goal * Rotation.from_rotvec(e0 * d) for d in decay]
    rig = CameraRig(cameras)

    def jacobians(origin: np.ndarray, R: np.ndarray, local: np.ndarray) -> tuple[Any, Any]:
        lever = np.einsum("bij,kj->bki", R, local)  # (B, K, 3)
        K = lever.shape[1]
        _, A = rig.project((origin[:, None] + lever).reshape(-1, 3))
        return A.reshape(B, K, len(cameras), 2, 3).swapaxes(1, 2), lever

    def information(origin: np.ndarray, R: np.ndarray, local: np.ndarray) -> np.ndarray:
        return pose_information(*jacobians(origin, R, local))

    def turned(path: list[Rotation]) -> np.ndarray:  # (B, n, 3) ω_k, base frame, deg
        return np.stack([np.rad2deg((r * goal.inv()).as_rotvec()) for r in path], axis=1)

    tool = np.stack(
        [information(scenario.start, r.as_matrix(), m.tool_mm) for r in test_path + path], 1
    )
    A_goal, lever_goal = jacobians(scenario.target, goal.as_matrix(), m.target_mm)
    target = pose_information(A_goal, lever_goal)
    frames = np.asarray(ns, dtype=int)
    calibrated = mean_distance(orientation_bound(tool, target, frames.astype(float), noise_px))
    affine = orientation_affine_bound(
        A_goal, lever_goal, helmert(m.n_points), turned(test_path), turned(path), noise_px
    )
    affine = mean_distance(affine[:, frames - 1])
    return {
        "calibrated": {n: calibrated[:, i] for i, n in enumerate(ns)},
        "affine": {n: affine[:, i] for i, n in enumerate(ns)},
    }


def run_block(
    n_cameras: int,
    noise_px: float,
    test_move_deg: float,
    runs: range,
    seed: int,
    keys: tuple[int, ...],
    methods: tuple[str, ...] = tuple(METHODS),
    faults: dict[int, Fault] | None = None,
    with_bound: bool = True,
) -> BlockResult:
    """Every method of `methods` on the runs `runs` of one cell."""
    cameras = paper_cameras(n_cameras, distance_mm=SETTINGS["camera_distance_mm"])
    streams = RunStreams(seed, runs, keys)
    angle, status = {}, {}
    scenario = None
    for name in methods:
        factory, gain = METHODS[name]
        scenario, rng = scenario_for(streams)
        world = PoseSimWorld(cameras, scenario, marks(), noise_px, rng, faults)
        config = orientation_config(
            test_move_deg, gain, frames_per_pose=SETTINGS["frames_per_pose"]
        )
        recorder = _TrueAngles(factory(), world)
        result = servo(OrientationView(world), recorder, config)
        angles = [*recorder.angles, world.orientation_error_deg()]
        angles += [angles[-1]] * (MOVES + 1 - len(angles))  # a run stopped stays
        angle[name] = np.stack(angles[: MOVES + 1])
        status[name] = result.status
    assert scenario is not None
    bound = nominal_bounds(cameras, scenario, test_move_deg, noise_px) if with_bound else {}
    return BlockResult(angle, status, bound)


class AngleTally:
    """A cell's statistics streamed over its blocks (`experiments.chunks`: exact)."""

    def __init__(self, runs: int, methods: tuple[str, ...]) -> None:
        self.methods = methods
        self.d = {m: {n: Mean() for n in CHECKPOINTS} for m in methods}
        self.p95 = {m: {n: Quantile(runs, 0.95) for n in CHECKPOINTS} for m in methods}
        self.diverged = dict.fromkeys(methods, 0)
        self.undetermined = dict.fromkeys(methods, 0)
        self.bound = {k: {n: Mean() for n in CHECKPOINTS} for k in BOUNDS}
        self.curve = {m: np.zeros(MOVES + 1) for m in methods}
        self.runs = 0

    def add(self, block: BlockResult) -> None:
        for m in self.methods:
            a, st = block.angle_deg[m], block.status[m]
            keep = np.ones(a.shape[1], dtype=bool)
            for n in CHECKPOINTS:
                self.d[m][n].add(a[n], keep)
                self.p95[m][n].add(a[n], keep)
            bad = np.isin(st, [Status.DIVERGED, Status.ABORTED]) | (a[-1] > a[0])
            self.diverged[m] += int(bad.sum())
            self.undetermined[m] += int(np.sum(st == Status.UNDETERMINED))
            self.curve[m] += a.sum(axis=1)
        for kind, by_n in block.bound_deg.items():
            for n, values in by_n.items():
                self.bound[kind][n].add(values, np.ones(values.shape, dtype=bool))
        self.runs += next(iter(block.angle_deg.values())).shape[1]

    def rows(self, meta: dict[str, Any]) -> list[dict[str, Any]]:
        out = []
        for m in self.methods:
            d50 = self.d[m][MOVES].mean
            b50, a50 = (self.bound[k][MOVES].mean for k in BOUNDS)
            out.append(
                {
                    **meta,
                    "method": m,
                    "gain": METHODS[m][1],
                    "runs": self.runs,
                    "angle_mean_deg": {str(n): self.d[m][n].mean for n in CHECKPOINTS},
                    "angle_p95_deg": {str(n): self.p95[m][n].percentile(95) for n in CHECKPOINTS},
                    "angle_se_deg": {str(n): self.d[m][n].se for n in CHECKPOINTS},
                    "bound_deg": {str(n): self.bound["calibrated"][n].mean for n in CHECKPOINTS},
                    "affine_bound_deg": {str(n): self.bound["affine"][n].mean for n in CHECKPOINTS},
                    "over_bound_50": d50 / b50 if d50 is not None and b50 else None,
                    "over_affine_50": d50 / a50 if d50 is not None and a50 else None,
                    "diverged": self.diverged[m],
                    "undetermined": self.undetermined[m],
                }
            )
        return out
