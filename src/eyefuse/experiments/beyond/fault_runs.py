"""Monte Carlo runs with one failing camera among three, shared by fig4 and faults.

A `FaultCell` is B runs of the Section 3 simulation (the `REPRODUCED` reading: gain,
noise, Kalman settings, I_max, placement, scenario) with the paper's three cameras, one
of which fails as its `Fault` says, with the camera monitor on or off. The runs are split
evenly over the three cameras, so each one fails in a third of them (the geometry of a
failing xz, yz or xy view differs). The baselines are the same runs with no failure, and
with the failing camera removed ("the two healthy cameras alone").
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...core.health import Decision, HealthSettings
from ...core.safety import SafetyLimits
from ...core.status import Status
from ...methods import make_estimator
from ...servo import ServoConfig, ServoResult, servo
from ...sim import SimWorld, paper_cameras, sample_scenario
from ...sim.faults import Fault
from ..common import generator, settings_record
from ..paper.settings import PaperSettings

__all__ = ["CRITERION", "FaultCell", "Group", "fault_config", "fault_settings", "run_fault_cell"]

CRITERION = "5p|5mm"
"""The paper's combined criterion, used in its experiment and here."""

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Group:
    """The runs in which camera `failing` fails (or, with `drop`, is left out)."""

    failing: int
    result: ServoResult
    world: SimWorld


@dataclass(frozen=True)
class FaultCell:
    """B runs split into one `Group` per failing camera.

    Attributes:
        groups: one per camera of the three.
        residual_mm: (B,) true final distance tool-target, mm.
        status: (B,) `Status` codes.
        iterations: (B,) correction moves.
        max_step_mm: the longest single move commanded in any run (test moves included).
        isolated_at: (B,) iteration the failing camera was first isolated or found blind,
            -1 if never (or no camera failed).
        healthy_isolated: (B,) whether a healthy camera was ever isolated or found blind.
    """

    groups: tuple[Group, ...]
    residual_mm: FloatArray
    status: NDArray[np.int8]
    iterations: NDArray[np.int64]
    max_step_mm: float
    isolated_at: NDArray[np.int64]
    healthy_isolated: NDArray[np.bool_]

    @property
    def runs(self) -> int:
        return int(self.residual_mm.size)

    def count(self, status: Status) -> int:
        return int(np.sum(self.status == status))

    @property
    def converged(self) -> NDArray[np.bool_]:
        return np.isin(self.status, [s for s in Status if s.converged])


def fault_settings(settings: PaperSettings) -> dict[str, Any]:
    """The settings as JSON-ready values, the safety limits these experiments replace
    left out."""
    return settings_record(settings, leave_out=("safety",))


def fault_config(
    settings: PaperSettings, detect: bool, criterion: str = CRITERION, **changes: object
) -> ServoConfig:
    """The reproduced servo settings with the monitor on or off; the standard safety
    limits unless `changes` holds others."""
    config = settings.servo_config(criterion)
    changes.setdefault("safety", SafetyLimits())
    return replace(config, health=HealthSettings() if detect else None, **changes)  # type: ignore[arg-type]


def run_fault_cell(
    settings: PaperSettings,
    fault: Fault | None,
    detect: bool,
    runs: int,
    seed: int,
    drop_failing: bool = False,
    failing: tuple[int, ...] = (0, 1, 2),
    **changes: object,
) -> FaultCell:
    """Run one cell; the same seed gives every cell the same starts and targets.

    Args:
        settings: the Section 3 reading.
        fault: the failure of the failing camera (None: all healthy).
        detect: camera monitor on.
        runs: B, split evenly over the cameras in `failing`.
        seed: seed of the one generator of each group (seed, group index).
        drop_failing: leave the failing camera out instead (two healthy cameras).
        failing: the cameras that take turns failing.
        **changes: further `ServoConfig` fields (e.g. test_repeats).
    """
    config = fault_config(settings, detect, CRITERION, **changes)
    cameras = paper_cameras(3, distance_mm=settings.camera_distance_mm)
    sizes = np.diff(np.linspace(0, runs, len(failing) + 1).round().astype(int))
    groups = []
    for i, (j, n) in enumerate(zip(failing, sizes, strict=True)):
        if n == 0:
            continue
        rng = generator(seed, i)
        scenario = sample_scenario(int(n), rng, settings.travel_mm, settings.target_spread_mm)
        if drop_failing:
            world = SimWorld(
                [c for k, c in enumerate(cameras) if k != j], scenario, settings.noise_px, rng
            )
        else:
            faults = {j: fault} if fault is not None else None
            world = SimWorld(cameras, scenario, settings.noise_px, rng, faults)
        result = servo(world, make_estimator("KF", kalman=settings.kalman), config)
        groups.append(Group(j, result, world))
    return _collect(tuple(groups), fault is not None and not drop_failing)


def _collect(groups: tuple[Group, ...], has_fault: bool) -> FaultCell:
    isolated, healthy = [], []
    for g in groups:
        B, J = g.result.camera_state.shape
        first = g.result.events.first((Decision.ISOLATE, Decision.BLIND), B, J)
        if has_fault:
            isolated.append(first[:, g.failing])
            others = np.delete(first, g.failing, axis=1)
        else:
            isolated.append(np.full(B, -1))
            others = first
        healthy.append(np.any(others >= 0, axis=1))
    steps = [np.linalg.norm(np.diff(g.result.trajectory_mm, axis=0), axis=-1) for g in groups]
    return FaultCell(
        groups=groups,
        residual_mm=np.concatenate([g.world.residual_mm() for g in groups]),
        status=np.concatenate([g.result.status for g in groups]),
        iterations=np.concatenate([g.result.iterations for g in groups]),
        max_step_mm=float(max(s.max() for s in steps)),
        isolated_at=np.concatenate(isolated),
        healthy_isolated=np.concatenate(healthy),
    )
