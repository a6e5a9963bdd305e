"""Adversarial worlds for the fuzz suite, and the watchdog that checks every move.

A case is a simulated rig (cameras, noise, scenario) with any mix of a misbehaving arm
(`sim.robot_faults`), camera failures (`sim.faults`) and the rougher things a real camera
sends (NaN bursts, huge pixels, random validity, frozen or swapped cameras). `Watchdog`
sits between the servo and that world and asserts the safety invariants on every move.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

import eyefuse
from eyefuse.sim.faults import CameraMeasurement, Fault
from eyefuse.sim.robot_faults import MisbehavingRobot, RobotFault

BOX = 500.0
"""Half-width of the workspace box every case runs in, mm."""
FALSE_CLAIM_MM = 50.0
"""A converged run farther than this from its target is a false claim: 13 % of the 375 mm
travel, and twice the worst healthy residual of the default 5p|5mm rule at σ = 1 px."""


@dataclass(frozen=True)
class NaNBurst(Fault):
    """Both points NaN (but flagged valid) in frames [start, start + length)."""

    start: int = 2
    length: int = 3

    def corrupt(self, m: CameraMeasurement, frame: int, rng: np.random.Generator):
        if not self.start <= frame < self.start + self.length:
            return m
        nan = np.full_like(m.tool_px, np.nan)
        return CameraMeasurement(nan, nan.copy(), np.ones_like(m.valid))


@dataclass(frozen=True)
class HugePixels(Fault):
    """Now and then a large but finite pixel (`value`), still flagged valid."""

    probability: float = 0.1
    value: float = 65535.0

    def corrupt(self, m: CameraMeasurement, frame: int, rng: np.random.Generator):
        hit = rng.random(m.valid.shape) < self.probability
        tool = np.where(hit[:, None], self.value, m.tool_px)
        return replace(m, tool_px=tool)


@dataclass(frozen=True)
class RandomValidity(Fault):
    """Each frame's valid flag is a coin toss, whatever was measured."""

    probability: float = 0.5

    def corrupt(self, m: CameraMeasurement, frame: int, rng: np.random.Generator):
        return replace(m, valid=rng.random(m.valid.shape) < self.probability)


@dataclass(frozen=True)
class Frozen(Fault):
    """From frame `frame` on, the camera repeats what it reported then (a hung driver)."""

    frame: int = 4

    def corrupt(self, m: CameraMeasurement, frame: int, rng: np.random.Generator):
        held = _FROZEN.setdefault(id(self), {})
        if frame == self.frame:
            held["m"] = m
        return held.get("m", m) if frame >= self.frame else m


_FROZEN: dict[int, dict[str, CameraMeasurement]] = {}


class SwappedCameras:
    """`world` whose cameras `a` and `b` swap their reports from frame `frame` on."""

    def __init__(self, world, a: int, b: int, frame: int) -> None:
        self.world, self.a, self.b, self.frame, self.frames = world, a, b, frame, 0

    n_runs = property(lambda self: self.world.n_runs)
    n_cameras = property(lambda self: self.world.n_cameras)

    def observe(self):
        obs = self.world.observe()
        self.frames += 1
        if self.frames <= self.frame:
            return obs
        order = list(range(self.n_cameras))
        order[self.a], order[self.b] = self.b, self.a
        return type(obs)(obs.tool_px[:, order], obs.target_px[:, order], obs.valid[:, order])

    def move(self, delta_mm, active) -> None:
        self.world.move(delta_mm, active)

    def position_mm(self):
        return self.world.position_mm()


class Watchdog:
    """Asserts the safety invariants on every move the servo commands.

    - every commanded move is finite and no longer than `max_step_mm`;
    - the commanded destination (where the robot said it was, plus the move) is inside the box;
    - a run whose arm did not do what it was told is never commanded again.
    """

    def __init__(self, world, limits: eyefuse.SafetyLimits, repeatability_mm: float) -> None:
        self.world, self.limits, self.tol = world, limits, repeatability_mm
        self.lo = np.asarray(limits.workspace_min_mm, float)
        self.hi = np.asarray(limits.workspace_max_mm, float)
        self.betrayed = np.zeros(world.n_runs, dtype=bool)
        self.moves = 0

    n_runs = property(lambda self: self.world.n_runs)
    n_cameras = property(lambda self: self.world.n_cameras)

    def observe(self):
        return self.world.observe()

    def position_mm(self):
        return self.world.position_mm()

    def move(self, delta_mm, active) -> None:
        delta = np.array(delta_mm, dtype=float)
        active = np.asarray(active, dtype=bool)
        moving = active & np.any(delta != 0, axis=1)
        assert np.all(np.isfinite(delta)), "non-finite move"
        length = np.linalg.norm(delta, axis=1)
        assert np.all(length <= self.limits.max_step_mm * (1 + 1e-9)), (
            f"step {length.max()} mm over the limit {self.limits.max_step_mm}"
        )
        before = np.asarray(self.world.position_mm(), float)
        goal = before + delta
        inside = np.all((goal >= self.lo - 1e-6) & (goal <= self.hi + 1e-6), axis=1)
        assert np.all(inside | ~moving), "a move commanded out of the box"
        assert not np.any(moving & self.betrayed), "moved a run after its arm disagreed"
        self.world.move(delta_mm, active)
        after = np.asarray(self.world.position_mm(), float)
        wrong = np.any(np.abs(after - goal) > self.tol + 1e-9 * length[:, None], axis=1)
        self.betrayed |= active & wrong
        self.moves += 1

    def __getattr__(self, name: str):
        return getattr(self.world, name)


@dataclass(frozen=True)
class Case:
    """One adversarial rig."""

    seed: int
    n_cameras: int
    noise_px: float
    random_placement: bool
    robot_fault: RobotFault | None
    camera_faults: tuple[tuple[int, Fault], ...]
    swap: tuple[int, int, int] | None


def build(case: Case, runs: int):
    """(sim world, world the servo talks to, watchdog, safety limits) of one case."""
    rng = np.random.default_rng(case.seed)
    cameras = (
        eyefuse.random_cameras(case.n_cameras, rng=rng)
        if case.random_placement
        else eyefuse.paper_cameras(case.n_cameras)
    )
    sim = eyefuse.SimWorld(
        cameras, eyefuse.sample_scenario(runs, rng), case.noise_px, rng,
        faults=dict(case.camera_faults),
    )  # fmt: skip
    world = sim
    if case.robot_fault is not None:
        world = MisbehavingRobot(world, case.robot_fault, rng)
    if case.swap is not None:
        world = SwappedCameras(world, *case.swap)
    limits = eyefuse.SafetyLimits(workspace_min_mm=(-BOX,) * 3, workspace_max_mm=(BOX,) * 3)
    watchdog = Watchdog(world, limits, repeatability_mm=0.0)
    return sim, watchdog, limits
