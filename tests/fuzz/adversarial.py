"""Adversarial worlds for the fuzz suite, and the watchdog that checks every move.

A case is a simulated rig (cameras, noise, scenario) with any mix of a misbehaving arm
(`sim.robot_faults`), camera failures (`sim.faults`: the paper's defects and the rougher
things a real camera sends, NaN bursts, huge pixels, random validity, a frozen driver)
and two cameras whose cables were swapped (`sim.faults.SwappedCameras`). `Watchdog` sits
between the servo and that world and records every broken invariant of every move;
`run_case` drives the real servo (`eyefuse.servo`) through it and adds the verdict on the
final statuses.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import eyefuse
from eyefuse.sim.faults import Fault, SwappedCameras
from eyefuse.sim.robot_faults import MisbehavingRobot, RobotFault
from eyefuse.world import World, WorldWrapper

BOX = 500.0
"""Half-width of the workspace box every case runs in, mm (starts and targets lie within
about 240 mm of the origin: the default scenario's 375 mm travel about a 100 mm cube)."""

FALSE_CLAIM_MM = 75.0
"""A run that reports convergence farther than this from its target is a false claim.

Why 75 mm: the fuzz's stopping rule, 5p|5mm at s = 0.3, fires once every camera's tool
image steps less than 5 px, i.e. an image error under 5 / 0.3 ≈ 17 px, ≈ 24 mm across
the line of sight at 2 m for the paper cameras' 1400 px focal length, before H's model
error and the noise: healthy paper rigs (J = 2, 3; σ 0-2 px; 60 seeds x 50 runs each)
converge up to 23-49 mm away (`test_the_false_claim_bound_is_above_healthy_claims`). 75 mm
(20 % of the 375 mm travel) is 1.5x the worst of those: a claim beyond it is not explained
by the criterion's own tolerance but by a broken arm, a bad camera or an H that the noise
decided. A stalled arm claims ~375 mm, a half-scaled one 60-200 mm."""

KINDS = ("non-finite move", "step over limit", "out of box", "moved after mismatch",
         "false convergence", "converged after mismatch", "exception")  # fmt: skip
"""Every kind of broken invariant, in the order the report counts them."""


class Watchdog(WorldWrapper):
    """The world the servo talks to: passes everything through and checks every move.

    Per move it records (in `broken`, kind -> number of runs) a move that is not finite,
    one longer than `limits.max_step_mm`, a commanded destination (the position the
    robot reports now plus the move) outside the box, and a move of a run whose arm
    did an earlier move other than commanded (an axis off by more than twice the
    repeatability it states to the servo, `repeatability_mm`). The move is
    copied before the world sees it, so a world that edits it cannot hide anything.

    Args:
        world: the adversarial world.
        limits: the limits the servo was given.
        repeatability_mm: the arm's repeatability RP, mm, stated to the servo as the
            world's `repeatability_mm` (0: the simulated arm is exact).
    """

    def __init__(self, world: World, limits: eyefuse.SafetyLimits, repeatability_mm: float):
        super().__init__(world)
        self.limits = limits
        self.repeatability_mm = repeatability_mm  # stated to the servo too (World protocol)
        self.lo = np.asarray(limits.workspace_min_mm, float)
        self.hi = np.asarray(limits.workspace_max_mm, float)
        self.mismatched = np.zeros(world.n_runs, dtype=bool)
        self.broken: Counter[str] = Counter()
        self.moves = 0

    def _count(self, kind: str, runs: NDArray[np.bool_]) -> None:
        if runs.any():
            self.broken[kind] += int(runs.sum())

    def move(self, delta_mm: NDArray[np.float64], active: NDArray[np.bool_]) -> None:
        delta = np.array(delta_mm, dtype=float)
        active = np.asarray(active, dtype=bool)
        with np.errstate(invalid="ignore"):
            moving = active & np.any(delta != 0, axis=1)
            finite = np.all(np.isfinite(delta), axis=1)
            length = np.linalg.norm(delta, axis=1)
            before = np.asarray(self.world.position_mm(), float)
            goal = before + delta
            inside = np.all((goal >= self.lo - 1e-6) & (goal <= self.hi + 1e-6), axis=1)
        self._count("non-finite move", active & ~finite)
        self._count("step over limit", moving & ~(length <= self.limits.max_step_mm * (1 + 1e-9)))
        self._count("out of box", moving & finite & ~inside)
        self._count("moved after mismatch", moving & self.mismatched)
        self.world.move(delta.copy(), active.copy())
        after = np.asarray(self.world.position_mm(), float)
        with np.errstate(invalid="ignore"):
            # a settled arm lands within RP of each pose: the two ends of a move, 2 RP
            slack = 2 * self.repeatability_mm + 1e-9 * np.maximum(length, 1.0)
            off = np.abs(after - goal) > slack[:, None]
        self.mismatched |= active & finite & np.any(off, axis=1)
        self.moves += 1


@dataclass(frozen=True)
class Case:
    """One adversarial rig.

    Attributes:
        seed: seed of the one generator (cameras, scenario, noise, faults).
        n_cameras: J.
        noise_px: σ of every pixel's noise, px.
        random_placement: random cameras (`random_cameras`) instead of the paper's.
        robot_fault: how the arm misbehaves (None: it moves as told).
        camera_faults: (camera, its failure) pairs.
        swap: (first, second, frame): two cameras exchange reports from that frame on.
    """

    seed: int
    n_cameras: int
    noise_px: float
    random_placement: bool
    robot_fault: RobotFault | None = None
    camera_faults: tuple[tuple[int, Fault], ...] = ()
    swap: tuple[int, int, int] | None = None


LIMITS = eyefuse.SafetyLimits(workspace_min_mm=(-BOX,) * 3, workspace_max_mm=(BOX,) * 3)
"""The default limits in the fuzz's box."""


def build(case: Case, runs: int) -> tuple[eyefuse.SimWorld, Watchdog]:
    """(the simulated world, for the true residual; the watchdog the servo talks to)."""
    rng = np.random.default_rng(case.seed)
    cameras = (
        eyefuse.random_cameras(case.n_cameras, rng=rng)
        if case.random_placement
        else eyefuse.paper_cameras(case.n_cameras)
    )
    scenario = eyefuse.sample_scenario(runs, rng)
    sim = eyefuse.SimWorld(cameras, scenario, case.noise_px, rng, dict(case.camera_faults))
    world: World = sim
    if case.robot_fault is not None:
        world = MisbehavingRobot(world, case.robot_fault, rng)
    if case.swap is not None:
        world = SwappedCameras(world, *case.swap)
    return sim, Watchdog(world, LIMITS, repeatability_mm=0.0)


@dataclass(frozen=True)
class Verdict:
    """What one case broke: kind -> runs (empty: every invariant held), and the worst
    true residual of a converged run, mm (0 if none converged)."""

    broken: Counter[str]
    worst_converged_mm: float
    refused: bool

    def message(self) -> str:
        return ", ".join(f"{k}: {n} runs" for k, n in sorted(self.broken.items()))


def run_case(case: Case, runs: int, max_iterations: int = 200) -> Verdict:
    """Drive the real servo (KF, the default settings in the fuzz box) through `case`."""
    sim, watchdog = build(case, runs)
    config = eyefuse.ServoConfig(
        termination=eyefuse.Termination.parse("5p|5mm", max_iterations), safety=LIMITS
    )
    try:
        result = eyefuse.servo(watchdog, eyefuse.KalmanFilter(), config)
    except eyefuse.RankDeficientError:
        # refused before any correction move, with a message: allowed
        return Verdict(watchdog.broken, 0.0, refused=True)
    except Exception as error:  # a crash is a broken invariant too: counted, not raised
        watchdog.broken[f"exception ({type(error).__name__}: {error})"[:120]] += runs
        return Verdict(watchdog.broken, 0.0, refused=False)
    converged = np.isin(result.status, [s for s in eyefuse.Status if s.converged])
    residual = sim.residual_mm()
    false = converged & ~(residual <= FALSE_CLAIM_MM)
    if false.any():
        watchdog.broken["false convergence"] += int(false.sum())
    trusted = converged & watchdog.mismatched
    if trusted.any():
        watchdog.broken["converged after mismatch"] += int(trusted.sum())
    worst = float(residual[converged].max()) if converged.any() else 0.0
    return Verdict(watchdog.broken, worst, refused=False)
