"""The keyed scene's corrected goal images from self-calibrated cameras (issue 11,
docs/orientation.md, "The calibrated correction"): which correction a run uses
(`Perspective`), the block's pose from every frame so far (`calibrated_target`), and the
goal images of a refined stage (`calibrated_goal`)."""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..core.orientation.offset import FixedGoal
from ..core.selfcal.pose import (
    TargetPose,
    calibrate_from_poses,
    goal_images,
    mark_points_mm,
    target_pose,
)
from ..errors import ConfigError
from .keyed import goal_offset_mm, target_layout_mm

if TYPE_CHECKING:
    from .keyed_world import KeyedWorld

__all__ = [
    "DEFAULT_PERSPECTIVE",
    "FEED_FORWARD_MAX_DEG",
    "FIT_LEVEL",
    "Perspective",
    "calibrated_goal",
    "calibrated_target",
    "fitting_best",
    "target_pixels",
    "turn_towards",
]

FloatArray = NDArray[np.float64]

FEED_FORWARD_MAX_DEG = 30.0
"""The largest turn `turn_towards` makes, deg (the orientation stage's largest correction
turn, `orientation_config`)."""
FIT_LEVEL = 0.99
"""The χ² test of a refinement's rigid fit (`fitting_best`): a fit beyond this quantile
of its noise's distribution is one the pixel noise does not explain."""


class Perspective(StrEnum):
    """Where the refined stages' goal images come from (the perspective of Δc).

    CALIBRATED: `calibrated_goal` (the cameras self-calibrated from the frames so far,
    the target's pose triangulated, the lens in the models), a refined orientation stage
    started with `turn_towards`; where the target's pose is refused, SECANT. SECANT:
    `core.orientation.offset` (a measured move towards the target, extrapolated with a
    pinhole's homothety). NONE: pose_servo's three plain stages (the orientation ends
    about 5° off).
    """

    CALIBRATED = "calibrated"
    SECANT = "secant"
    NONE = "none"

    @classmethod
    def of(cls, value: Perspective | str) -> Perspective:
        """The member named `value`; ConfigError for anything else."""
        try:
            return cls(value)
        except ValueError:
            allowed = ", ".join(repr(m.value) for m in cls)
            raise ConfigError("perspective", value, f"one of {allowed}") from None


DEFAULT_PERSPECTIVE = Perspective.CALIBRATED
"""What `scene.keyed_run.run_keyed`, `reproduce keyed` and `demo --task keyed` use
(docs/orientation.md compares the three on the same runs)."""


def calibrated_target(world: KeyedWorld) -> TargetPose:
    """The target's pose from every frame the world has taken (`core.selfcal.pose`): each
    camera self-calibrated from the tool's points at the poses the encoders reported
    (distortion about the image's centre), the target's points (`target_pixels`)
    triangulated, its layout fitted to them.

    Raises:
        MeasurementError: fewer than two cameras calibrate, a target point is not
            triangulated, or the fit is poor (`target_pose` says which).
    """
    obs = world.observations
    tool_px = np.stack([o.tool_px[0] for o in obs])
    tool_ok = np.stack([o.tool_valid[0] for o in obs])
    positions = np.stack([p for p, _ in world.poses])
    rotations = np.stack([R for _, R in world.poses])
    points = mark_points_mm(positions, rotations, world.layout_mm)
    centres = np.array([((c.width - 1) / 2, (c.height - 1) / 2) for c in world.config.cameras])
    calibrations = calibrate_from_poses(points, tool_px, tool_ok, centres_px=centres)
    px, seen = target_pixels(world)
    return target_pose(calibrations, px, seen, target_layout_mm())


def turn_towards(world: KeyedWorld, rotation: FloatArray) -> FloatArray:
    """Turn the tool about the tool point towards the frame `rotation` (3, 3) (the block's,
    as the calibrated cameras see it), by at most `FEED_FORWARD_MAX_DEG`; the turn made,
    a rotation vector in the tool's frame, degrees. A refined orientation stage then starts
    from there: from 34° off (one run in 64, the first stage at I_max) the image servo
    alone did not come back within its 30 turns."""
    from scipy.spatial.transform import Rotation

    relative = world.orientation()[0].T @ np.asarray(rotation, float)
    turn = np.asarray(Rotation.from_matrix(relative).as_rotvec(degrees=True), float)
    size = float(np.linalg.norm(turn))
    if size > FEED_FORWARD_MAX_DEG:
        turn *= FEED_FORWARD_MAX_DEG / size
    world.rotate(turn[None], np.ones(1, dtype=bool))
    return turn


def target_pixels(world: KeyedWorld) -> tuple[FloatArray, NDArray[np.bool_]]:
    """(J, K, 2) each camera's target points, and (J, K) where it has them: each point's
    outline centre, the median of its first frames' fits (`KeyedWorld.target_centres`;
    NaN, and not had, where no frame's fit was kept: not seen, or partly hidden).

    Before 2026-12-25 the points were the median of the tracked points in the first 8
    frames: the templates' points, cut at each mark's feature centroid in the marking
    image, 0.2-0.3 px off the true images for the frame around the hole (perspective),
    0.05-0.3 px for the discs, and up to 5 px for a disc marked while partly hidden
    (docs/orientation.md, "The block's marks on their outlines")."""
    px, count = world.target_centres()
    return px, np.asarray(count > 0, dtype=bool)


def fitting_best(pose: TargetPose, earlier: TargetPose | None) -> TargetPose:
    """A refinement's pose, or the one the stage before used where the new one fits the
    block's layout worse than the pixel noise explains and worse than the earlier one.

    Every calibration triangulates the same pixels (`target_pixels`: the first frames'
    outline centres), so a change of the fit is the camera models' alone. The test is the fit's
    χ² against its own noise: K rms² / σ_X² (σ_X from each camera's estimated pixel
    noise, `core.selfcal.pose.noise_rms_mm`) against χ²(3K − 6)'s `FIT_LEVEL` quantile.
    More frames usually calibrate better, and a fit that the noise explains is kept even
    where the earlier one was smaller (choosing the smaller fit always made 41 of 63
    runs change, by +0.12 ± 0.08 mm and +0.04 ± 0.02° on average); but in one run of 64
    (series 2 run 6) the fit went 0.11 -> 0.52 -> 0.99 mm rms as frames were added (the
    hole triangulated 0.6 -> 2.1 -> 3.4 mm off) and the peg stopped on the rim."""
    from scipy.stats import chi2

    if earlier is None or not earlier.rigid_rms_mm < pose.rigid_rms_mm:
        return pose
    K = len(pose.points_mm)
    dof = 3 * K - 6
    statistic = dof * (pose.rigid_rms_mm / pose.noise_rms_mm) ** 2  # = K rms² / σ_X²
    return earlier if statistic > chi2.ppf(FIT_LEVEL, dof) else pose


def calibrated_goal(
    world: KeyedWorld, for_position: bool, earlier: TargetPose | None = None
) -> tuple[TargetPose, FixedGoal, TargetPose]:
    """The block's pose (`calibrated_target`, or `earlier` where that fits the layout
    better: `fitting_best`), `world` with the goal images of the next refined stage as
    its target points (`FixedGoal`), and the pose calibrated now (for the record).

    For an orientation stage (`for_position` False) the tool is first turned towards the
    block's frame (`turn_towards`); the goal images are the tool's marks turned to that
    frame where the tool point is (the stage turns about it, so no offset's perspective is
    left to contrast). For the last position stage the tool point's goal is on the tool's
    own axis through the triangulated hole, ĝ + R_t Δc: the line the insertion travels
    (on the block's estimated axis instead, the tool's residual axis error moved the tip
    onto the rim in the first paired runs).

    Raises:
        MeasurementError: as `calibrated_target`.
    """
    fresh = calibrated_target(world)
    pose = fitting_best(fresh, earlier)
    if for_position:
        at = pose.origin_mm + world.orientation()[0] @ np.asarray(goal_offset_mm())
    else:
        turn_towards(world, pose.rotation)
        at = world.position_mm()[0]
    px, ok = goal_images(pose.models, at, pose.rotation, world.layout_mm)
    return pose, FixedGoal(world, px[None], ok[None]), fresh
