"""SceneWorld: the MuJoCo PUMA with rendered cameras, seen through template trackers.

Implements the `World` protocol with B = 1. The controller gets pixels tracked in
rendered images and its own commanded moves, nothing else; the ground-truth accessors
(`tool_true_mm`, `project_true`) serve evaluation and tests only.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Self

import numpy as np
from numpy.typing import NDArray

from .._optional import import_mujoco
from ..core.safety import SafetyLimits
from ..errors import EyefuseError
from ..vision.marks import MarkTracker
from ..vision.template import TemplateTracker, TrackerConfig
from ..world import Observation
from .arm import Q_SEED, Arm
from .cameras import CameraRig
from .config import MarkingConfig, SceneConfig
from .frames import R_TASK, task_to_world, world_to_task
from .mjcf import build_mjcf

if TYPE_CHECKING:
    from .survey import MarkingReport

__all__ = [
    "ArmScene",
    "Frames",
    "InsertionResult",
    "MarkingError",
    "SceneWorld",
    "StageTimes",
    "camera_generators",
]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


def camera_generators(rng: np.random.Generator, n_cameras: int) -> list[np.random.Generator]:
    """Each camera's image-noise generator: camera j's is the j-th child of `rng`'s seed
    sequence (`scene.cameras.camera_noise`), derived without spawning: `spawn` would count
    the children on the caller's SeedSequence, so a second world built on the same
    sequence (table4 runs both procedures of a run on one) would get other noise in one
    process than in two."""
    seq = rng.bit_generator.seed_seq
    if isinstance(seq, np.random.SeedSequence):  # what default_rng gives
        return [
            np.random.default_rng(
                np.random.SeedSequence(seq.entropy, spawn_key=(*seq.spawn_key, j))
            )
            for j in range(n_cameras)
        ]
    return rng.spawn(n_cameras)  # another seed sequence: numpy's own spawn


class MarkingError(EyefuseError):
    """The initial marking found no tool or target mark in a camera's first image."""


@dataclass
class StageTimes:
    """Wall-clock seconds spent per stage, summed over the run."""

    render_s: float = 0.0
    track_s: float = 0.0
    control_s: float = 0.0
    frames: int = 0
    moves: int = 0


@dataclass(frozen=True)
class InsertionResult:
    """Outcome of the force-guarded insertion (ground truth, for evaluation).

    Attributes:
        inserted: the peg's tip went at least half the hole depth into the hole.
        depth_mm: how far the tool point went below the hole's top face, mm.
        lateral_mm: horizontal distance of the tool point from the hole axis at the start
            of the insertion, mm.
        force_n: filtered contact force when the guarded move stopped, N.
    """

    inserted: bool
    depth_mm: float
    lateral_mm: float
    force_n: float


@dataclass
class Frames:
    """The first and the last image of every camera (the demo's figures)."""

    first: list[Image] = field(default_factory=list)
    last: list[Image] = field(default_factory=list)


class ArmScene:
    """What both physics worlds share (`SceneWorld`, `scene.keyed_world.KeyedWorld`): one
    run, the PUMA at `config.start_mm`, J rendered cameras with their own noise, the
    encoders' tool point, translations, the stage timings, a context manager for the
    renderers. A subclass adds its marks, tracking and insertion.

    Args:
        config: the scene.
        rng: the image noise (`camera_generators`).
        xml: the scene's MJCF (`build_mjcf`).
    """

    def __init__(self, config: SceneConfig, rng: np.random.Generator, xml: str) -> None:
        mj = self._mj = import_mujoco()
        self.config = config
        self._noise = camera_generators(rng, config.n_cameras)
        self.model = mj.MjModel.from_xml_string(xml)
        self.data = mj.MjData(self.model)
        self.arm = Arm(mj, self.model, self.data)
        self.arm.orientation = R_TASK.copy()  # peg down, tool axes along the task axes
        self.times = StageTimes()
        t0 = time.perf_counter()
        start_w = task_to_world(config.start_mm, config.task_origin_mm)
        self.arm.reset(self.arm.ik(start_w, Q_SEED))
        self.arm.settle()
        self.times.control_s += time.perf_counter() - t0
        self.rig = CameraRig(mj, self.model, config.cameras)
        self.frames = Frames()

    # --- context --------------------------------------------------------------------

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the renderers."""
        self.rig.close()

    # --- World protocol -------------------------------------------------------------

    @property
    def n_runs(self) -> int:
        return 1

    @property
    def n_cameras(self) -> int:
        return self.config.n_cameras

    def render_all(self) -> list[Image]:
        """One image from every camera at the current state."""
        t0 = time.perf_counter()
        q, noise = self.data.qpos, self._noise
        images = [self.rig.render_at(q, j, noise[j]) for j in range(self.n_cameras)]
        self.times.render_s += time.perf_counter() - t0
        self.times.frames += 1
        return images

    def move(self, delta_mm: FloatArray, active: NDArray[np.bool_]) -> None:
        """Move the tool point by `delta_mm` (1, 3), task frame, mm, and settle."""
        if not bool(np.asarray(active).reshape(-1)[0]):
            return
        t0 = time.perf_counter()
        delta = np.asarray(delta_mm, dtype=float).reshape(3)
        self.arm.move_by(R_TASK @ delta / 1000.0)
        self.times.control_s += time.perf_counter() - t0
        self.times.moves += 1

    def can_move(self, delta_mm: FloatArray, active: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(1,) whether the arm reaches every waypoint of `move(delta_mm)` (its joint
        limits; `Arm.can_move_by`), nothing moved; True where not `active`."""
        if not bool(np.asarray(active).reshape(-1)[0]):
            return np.ones(1, dtype=bool)
        delta = np.asarray(delta_mm, dtype=float).reshape(3)
        return np.array([self.arm.can_move_by(R_TASK @ delta / 1000.0)])

    def position_mm(self) -> FloatArray:
        """(1, 3) tool point from the joint encoders (forward kinematics), task frame, mm."""
        return world_to_task(self.arm.tool_point_m(), self.config.task_origin_mm)[None, :]


class SceneWorld(ArmScene):
    """The physics scene as a `World` with one run and J rendered cameras.

    Use as a context manager (it owns OpenGL renderers). On construction the arm goes to
    `config.start_mm`, each camera takes a first image and the marks are found in it.

    Args:
        config: the scene.
        rng: source of the image noise: camera j draws from the j-th child of its seed
            sequence (what `rng.spawn(J)[j]` gives a fresh `rng`), so with
            `rng = default_rng(seed)` camera j's noise is `camera_noise(seed, j)`, as a
            camera node's (`scene.cameras.camera_noise`).
        tracking: tracker parameters.
        marking: how the marks are found (default: both by colour in every camera); any
            other makes the survey first (`scene.survey`).
        workspace: the box the survey's moves must stay in (default: `SafetyLimits()`).

    Raises:
        MarkingError: fewer than two cameras see both marks in their first images. A
            camera whose marks are hidden or cut off at the start stays invalid until it
            sees them in full, and is marked then.
    """

    def __init__(
        self,
        config: SceneConfig,
        rng: np.random.Generator,
        tracking: TrackerConfig | None = None,
        marking: MarkingConfig | None = None,
        workspace: SafetyLimits | None = None,
    ) -> None:
        super().__init__(config, rng, build_mjcf(config))
        self.observations: list[Observation] = []
        self.scores: list[FloatArray] = []  # (J, 2) tool, target match scores (NaN: unmarked)
        tracking = tracking or TrackerConfig()
        outline = marking is not None and marking.centres == "outline"
        self.marks = [MarkTracker(tracking, outline=outline) for _ in range(config.n_cameras)]
        """Each camera's marking and tracking."""
        self.marking: MarkingReport | None = None
        """What the survey found (None: no survey)."""
        try:
            if marking is None or not marking.surveys:
                self._mark()
            else:
                self._survey(marking, workspace or SafetyLimits())
        except BaseException:
            self.rig.close()  # nobody will call close() on a half-built world
            raise

    # --- World protocol -------------------------------------------------------------

    def observe(self) -> Observation:
        """Render every camera and track both marks in each image."""
        images = self.render_all()
        self.frames.last = images
        t0 = time.perf_counter()
        j_count = self.n_cameras
        tool = np.full((1, j_count, 2), np.nan)
        target = np.full((1, j_count, 2), np.nan)
        tool_valid = np.zeros((1, j_count), dtype=bool)
        target_valid = np.zeros((1, j_count), dtype=bool)
        scores = np.full((j_count, 2), np.nan)
        for j, image in enumerate(images):
            # a camera whose marks were hidden so far is marked once they are in full
            # view, and counts from the next frame on
            marks = self.marks[j].track(image)
            scores[j] = marks.tool_score, marks.target_score
            tool[0, j], tool_valid[0, j] = marks.tool_px, marks.tool_valid
            target[0, j], target_valid[0, j] = marks.target_px, marks.target_valid
        self.times.track_s += time.perf_counter() - t0
        obs = Observation(tool, target, tool_valid, target_valid)
        self.observations.append(obs)
        self.scores.append(scores)
        return obs

    @property
    def trackers(self) -> tuple[tuple[TemplateTracker | None, TemplateTracker | None], ...]:
        """(tool, target) tracker of every camera (None while a camera is not marked)."""
        return tuple((m.tool, m.target) for m in self.marks)

    @property
    def marked_at(self) -> list[int | None]:
        """Frame in which each camera was marked (None: not yet)."""
        return [m.marked_at for m in self.marks]

    # --- marking ----------------------------------------------------------------------

    def _mark(self) -> None:
        """Mark both points in every camera's first image; at least two cameras must work."""
        images = self.render_all()
        self.frames.first = self.frames.last = images
        problems = [marks.mark(image) for marks, image in zip(self.marks, images, strict=True)]
        if sum(p is None for p in problems) < 2:
            raise MarkingError(
                "the marks must be found in at least two cameras' first images: "
                + "; ".join(f"camera {j}: {p}" for j, p in enumerate(problems) if p)
                + "; move the cameras (azimuth/elevation/lookat) or the start position"
            )

    def _survey(self, marking: MarkingConfig, workspace: SafetyLimits) -> None:
        """Survey, then mark from it; at least two cameras must be marked."""
        from .survey import mark_by_survey

        self.marking = report = mark_by_survey(self, marking, workspace)
        if int(report.marked.sum()) < 2:
            raise MarkingError(
                "the survey left fewer than two cameras marked: "
                + "; ".join(f"camera {j}: {p}" for j, p in enumerate(report.problems) if p)
            )

    # --- evaluation only --------------------------------------------------------------

    def tool_true_mm(self) -> FloatArray:
        """(3,) ground-truth tool point (ball centre), task frame, mm (evaluation only).

        The simulated encoders are exact, so this equals `position_mm`; a model of encoder
        or calibration error would make them differ.
        """
        return world_to_task(self.arm.tool_point_m(), self.config.task_origin_mm)

    def project_true(self, j: int, p_task_mm: FloatArray) -> FloatArray:
        """(N, 2) true pixel positions of task-frame points in camera j (evaluation only)."""
        self._mj.mj_forward(self.model, self.data)
        p_w = task_to_world(np.atleast_2d(p_task_mm), self.config.task_origin_mm)
        return self.rig.project(self.data, j, p_w)

    def insert(
        self, max_travel_mm: float = 120.0, direction: FloatArray | None = None
    ) -> InsertionResult:
        """Force-guarded move straight down (task +z), or along `direction` (3,), task
        frame, until the contact force threshold.

        Returns:
            The outcome measured from ground truth.
        """
        t0 = time.perf_counter()
        hole = np.asarray(self.config.hole_mm)
        lateral = float(np.linalg.norm((self.tool_true_mm() - hole)[:2]))
        down_w = R_TASK @ (np.array([0.0, 0.0, 1.0]) if direction is None else direction)
        res = self.arm.guarded_move(down_w, max_travel_mm / 1000.0, self.config.contact_force_n)
        self.times.control_s += time.perf_counter() - t0
        depth = float(self.tool_true_mm()[2] - hole[2])
        inserted = depth >= self.config.hole_depth_mm / 2
        return InsertionResult(inserted, depth, lateral, float(res.force_n))
