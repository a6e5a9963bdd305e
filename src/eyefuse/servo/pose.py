"""Position and orientation in two coupled stages, both run by THE servo loop (issue 11).

1. Position: `servo` on the world's tool point (point 0 of each mark) with the moves in
   the tool's frame (`ToolFrameView`), so that `goal_offset_mm` Δc is in the tool frame.
2. Orientation: `servo` on `OrientationView`: the three test moves are turns about the
   tool's own axes, the "cameras" are the track-point contrasts of every camera, the
   estimate is the rotation vector that puts the tool's frame on the target's. Turns are
   about the tool point, so they leave stage 1's result where it was.
3. Position again, in the tool's frame as stage 2 left it (≈ the target's frame): Δc is
   then along the target's axes ("50 mm above the hole" along a tilted hole's axis).

The stages are coupled through the world only (the tool point stage 1 reached is where
stage 2 turns about; the frame stage 2 reached is the frame stage 3 offsets in). Where
the goal offset's perspective matters (the keyed scene), the orientation stage may be
repeated on goal images corrected for it, and a last position stage run with Δc = 0 on
the corrected goal image (`refine_orientation`, `refine_position`;
`core.orientation.offset`). The alternative, one fusion equation with six unknowns, is
`core.orientation.stacked`; docs/orientation.md compares the two on the same runs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..core.estimators.base import Estimator
from ..core.health import HealthSettings
from ..core.orientation.views import (
    ROTATION_CURVATURE,
    OrientationView,
    ToolFrameView,
    relative_turn_deg,
)
from ..core.safety import SafetyLimits
from ..core.termination import Termination
from ..errors import ConfigError, RankDeficientError
from ..world import PoseWorld
from .config import ServoConfig
from .loop import servo
from .result import ServoResult

FloatArray = NDArray[np.float64]

__all__ = [
    "MAX_TEST_TURN_DEG",
    "ORIENTATION_HEALTH",
    "ROTATION_CURVATURE",
    "PoseResult",
    "orientation_config",
    "pose_servo",
    "rotation_rls",
    "turn_rls",
]

ORIENTATION_HEALTH = HealthSettings(test_snr=1e-3, min_test_px=1e-3)
"""The camera monitor of the orientation stage: the default, except that a contrast camera
is BLIND only when its test-move images are (nearly) zero. A contrast is the image of one
3D vector: a turn about that vector does not move it, so its F^j has rank 1 by geometry,
not by failure (with the position stage's thresholds 25 % of healthy contrast cameras
were declared BLIND and their information thrown away: mean error 1.79° instead of 0.64°,
J = 2, σ = √5 px, 300 runs)."""


def rotation_rls() -> Estimator:
    """`km-rls` for the orientation stage (κ = `ROTATION_CURVATURE`): the registry's
    "km-rls-rotation"."""
    from ..methods import make_estimator

    return make_estimator("km-rls-rotation")


def turn_rls() -> Estimator:
    """`km-rls-turn` for the orientation stage (`core.orientation.turn_rls`: the contrasts
    linear in the rotation matrix, carried exactly by every turn): the best orientation
    estimator of `eyefuse reproduce orientation` with well-measured test poses (20° test
    turns at σ ≤ √5 px); with noisier ones `rotation_rls` is the safer (docs/orientation.md)."""
    from ..methods import make_estimator

    return make_estimator("km-rls-turn")


MAX_TEST_TURN_DEG = 90.0
"""The largest a test turn may grow to where the orientation stage's H is too noisy
(`SafetyLimits.max_test_move_mm`): a quarter turn, the bound a configured test turn has.
Without it 20° test turns could double three times, to 160°, that the robot would be
asked to make about the tool's axes (the arm's reach refuses only what its joints cannot
do; cables and collisions are not asked)."""


def orientation_config(
    test_move_deg: float = 20.0,
    gain: float = 0.425,
    termination: Termination | None = None,
    frames_per_pose: int = 4,
    max_turn_deg: float = 30.0,
    health: HealthSettings | None = ORIENTATION_HEALTH,
) -> ServoConfig:
    """The orientation stage's `ServoConfig` (its "mm" are degrees).

    Args:
        test_move_deg: each of the three test turns about the tool's x, y, z axes, deg.
        gain: s, the down-scaling of each correction turn.
        termination: e.g. `Termination((ImageStep(2), RotationStep(0.1)), 200)`; None: 50
            correction turns, no other criterion.
        frames_per_pose: frames averaged at every test pose (a contrast moves 0.6-1 px
            a degree: four frames halve H's noise, which the position stage's H-quality
            test needs to let 20° test turns through without making them longer).
        max_turn_deg: the largest correction turn, deg.
        health: the camera monitor (`ORIENTATION_HEALTH`; None: every valid contrast at
            weight 1).
    """
    if not (np.isfinite(test_move_deg) and 0 < test_move_deg <= 90):
        raise ConfigError("test_move_deg", test_move_deg, "a turn in (0, 90] degrees")
    if not (np.isfinite(max_turn_deg) and 0 < max_turn_deg <= 90):
        raise ConfigError("max_turn_deg", max_turn_deg, "a turn in (0, 90] degrees")
    d = float(test_move_deg)
    return ServoConfig(
        test_moves_mm=((d, 0.0, 0.0), (0.0, d, 0.0), (0.0, 0.0, d)),
        gain=gain,
        termination=termination or Termination((), 50),
        frames_per_pose=frames_per_pose,
        safety=SafetyLimits(
            max_step_mm=max_turn_deg,
            divergence_margin_mm=5.0,  # deg: the estimate may grow by noise this much
            max_pieces=8,
            max_test_move_mm=MAX_TEST_TURN_DEG,
        ),
        health=health,
    )


@dataclass(frozen=True)
class PoseResult:
    """The stages' results: position, orientation (its "mm" are degrees), the refined
    orientation stages, position, and the refined position stage where they were asked
    for (`n_orientation` orientation stages)."""

    stages: tuple[ServoResult, ...]
    n_orientation: int = 1
    unrefined: str = ""
    """Why the refined orientation stages stopped before `refinements` of them were made
    (a refinement whose test turns determined a turn in no run: the stage before
    stands); "" where none stopped."""

    @property
    def position(self) -> ServoResult:
        """The last position stage."""
        return self.stages[-1]

    @property
    def orientation(self) -> ServoResult:
        """The last orientation stage."""
        return self.stages[self.n_orientation]


def pose_servo(
    world: PoseWorld,
    position_estimator: Callable[[], Estimator],
    orientation_estimator: Callable[[], Estimator],
    position: ServoConfig | None = None,
    orientation: ServoConfig | None = None,
    position_in_frame: Callable[[FloatArray], ServoConfig] | None = None,
    refine_orientation: Callable[[PoseWorld], PoseWorld] | None = None,
    refinements: int = 1,
    refine_position: Callable[[PoseWorld], PoseWorld] | None = None,
) -> PoseResult:
    """Bring the tool's pose to the goal pose in every run (the module docstring).

    Args:
        world: a `PoseWorld` with K >= 3 track points per mark and J >= 2 cameras.
        position_estimator, orientation_estimator: make a fresh estimator per stage.
        position: the position stages' settings; `goal_offset_mm` is Δc in the target's
            frame (stage 1 uses it in the tool's start frame, stage 3 in the frame the
            orientation stage reached).
        orientation: the orientation stage's (`orientation_config()` by default).
        position_in_frame: the position stages' settings for the frame their moves are
            given in ((B, 3, 3), tool to base, as the robot reports it when the stage
            starts), e.g. with the workspace box turned into that frame; None: `position`
            in both.
        refine_orientation: after the orientation stage, called with `world`; another
            orientation stage then runs on the world it returns (e.g. the goal images
            corrected for the perspective of Δc, measured where the stage before left the
            tool: `core.orientation.offset`), `refinements` times; None: none.
        refinements: how many refined orientation stages (fewer where one's test turns
            determine a turn in no run: the tool turns back to where that stage began,
            and the stage before's result stands, `PoseResult.unrefined` says why).
        refine_position: after the last position stage, called with `world`; a position
            stage with Δc = 0 then runs on the world it returns (whose goal images carry
            Δc: `core.orientation.offset`); None: none.

    Returns:
        The stages' `ServoResult`s; every stage runs every run (a run's statuses say how
        each stage ended for it).
    """
    position = position or ServoConfig()
    orientation = orientation or orientation_config()

    def settings(view: ToolFrameView) -> ServoConfig:
        return position if position_in_frame is None else position_in_frame(view.frame)

    view = ToolFrameView(world)
    first = servo(view, position_estimator(), settings(view))
    turns = [servo(OrientationView(world), orientation_estimator(), orientation)]
    unrefined = ""
    for _ in range(refinements if refine_orientation is not None else 0):
        assert refine_orientation is not None
        turning = OrientationView(refine_orientation(world))
        before = np.asarray(world.orientation(), dtype=float)
        try:
            turns.append(servo(turning, orientation_estimator(), orientation))
        except RankDeficientError as error:  # the tool turns back from its test turns
            back = relative_turn_deg(np.asarray(world.orientation(), dtype=float), before)
            world.rotate(back, np.ones(world.n_runs, dtype=bool))
            unrefined = str(error)
            break
    view = ToolFrameView(world)
    last = replace(settings(view), retest_after=None)
    final = [servo(view, position_estimator(), last)]
    if refine_position is not None:
        view = ToolFrameView(refine_position(world), view.frame)
        at_zero = replace(last, goal_offset_mm=(0.0, 0.0, 0.0))
        final.append(servo(view, position_estimator(), at_zero))
    return PoseResult((first, *turns, *final), len(turns), unrefined)
