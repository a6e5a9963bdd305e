"""The goal images corrected for the perspective of a goal offset Δc (issue 11, scene).

At the goal the tool's marks are Δc away from the target's: each camera sees them from
another direction (|Δc⊥|/Z, 2–4° for 95 mm at 1.5 m) and nearer or farther (a scale
Δc∥/Z, 3–5 %). The contrasts cannot tell either from a turn: in the keyed scene the
orientation stage stops about 5° off the target's frame. The point servo's goal image
f_g + R̂Δc, the test moves' secants extrapolated over Δc, errs likewise (1.5–2 mm).

The correction is measured with a move the robot knows, as the paper measures H: the
tool's track points where they are and after a move of `test_mm` towards the target
along −v (v the tool point's offset from the target point, base frame). Under a pinhole
each point k moves along a line towards the vanishing point of −v, and its image at
distance s along it is x_k(s) = V + (x_k(0) − V)/(1 + γ_k s) (a homothety; γ_k = b/Z_k,
b the move's depth rate, Z_k the point's depth). The image change over the whole offset
L = |v| is then, from each point's own secant and a common factor,

    D_k = x_k(0) − x_k(L) = (x_k(0) − x_k(d)) · (L/d) · (1 + γd) / (1 + γL),

with γd = 1/λ − 1 from a least-squares fit x_k(d) = λ x_k(0) + t over the points (their
depths differ by a few per cent, which changes only the small factor). The goal images
are the target's plus D (`OffsetCorrected`): the orientation stage then compares the
tool's contrasts with those the tool would have at the target, and a position stage with
Δc = 0 brings the tool point to f_g + D_0. D depends on the tool's orientation, so it is
measured where an orientation stage has brought the tool's frame near the target's, and
measured again after the next one.

What it leaves (keyed scene, tool at the true goal pose, docs/orientation.md): with true
projections 0.02–0.06 px between the points of a pinhole camera, 0.6 px in the camera
with lens distortion k1 = 0.25 (the line is bent; the model is a pinhole's); with the
tracked points, the trackers' pose-dependent biases (0.2–0.5 px) times L/d ≈ 2.7. A
parabola through a third pose (60 mm away from the target) removes the lens's share but
multiplies the trackers' biases by 6.3: worse in the scene (tried, not kept).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ...errors import ConfigError
from ...world import Observation, PointsObservation, PoseWorld, WorldWrapper

__all__ = ["FixedGoal", "OffsetCorrected", "measure_offset_shift", "offset_corrected"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _mean_points(world: PoseWorld, frames: int) -> tuple[FloatArray, BoolArray]:
    """The tool's points (B, J, K, 2) averaged over the frames of `frames` that saw them,
    and where at least one did."""
    total, count = None, None
    for _ in range(frames):
        p = world.observe_points()
        ok = np.asarray(p.tool_valid, bool)
        px = np.where(ok[..., None], np.asarray(p.tool_px, float), 0.0)
        total = px if total is None else total + px
        count = ok.astype(int) if count is None else count + ok
    assert total is not None and count is not None
    return total / np.maximum(count, 1)[..., None], count > 0


def _depth_factor(
    near: FloatArray, far: FloatArray, ok: BoolArray, d: float, L: float
) -> FloatArray:
    """(1 + γd)/(1 + γL) per camera (J,) of one run, γd = 1/λ − 1 from the fit
    x_k(d) = λ x_k(0) + t over the points seen (1 where fewer than two were)."""
    J = ok.shape[0]
    factor = np.ones(J)
    for j in range(J):
        k = np.flatnonzero(ok[j])
        if k.size < 2:
            continue
        A = np.zeros((2 * k.size, 3))
        A[0::2, 0], A[1::2, 0] = far[j, k, 0], far[j, k, 1]
        A[0::2, 1], A[1::2, 2] = 1.0, 1.0
        lam = float(np.linalg.lstsq(A, near[j, k].reshape(-1), rcond=None)[0][0])
        if np.isfinite(lam) and lam > 0:
            gamma = (1.0 / lam - 1.0) / d
            factor[j] = (1.0 + gamma * d) / (1.0 + gamma * L)
    return factor


def measure_offset_shift(
    world: PoseWorld, offset_mm: FloatArray, test_mm: float, frames: int = 4
) -> tuple[FloatArray, BoolArray]:
    """D_k of the module docstring, for every run, camera and point.

    Args:
        world: the tool at `offset_mm` from the target (its frame near the target's).
        offset_mm: (B, 3) or (3,) v, the tool point's offset from the target point, base
            frame, mm (where the position stage has put it: R Δc, R the frame of its moves).
        test_mm: the move towards the target, mm (it must keep the tool clear of it).
        frames: frames averaged at each of the two poses.

    Returns:
        (B, J, K, 2) the image change of the tool's points over the offset, px, and
        (B, J, K) where it was measured (seen at both poses). The tool ends where it
        started.
    """
    B = world.n_runs
    v = np.broadcast_to(np.asarray(offset_mm, dtype=float), (B, 3))
    length = np.linalg.norm(v, axis=1)
    if not np.all(np.isfinite(length)) or np.any(length <= test_mm) or not test_mm > 0:
        raise ConfigError("test_mm", test_mm, f"a move in (0, |Δc| = {length.min():g}) mm")
    active = np.ones(B, dtype=bool)
    towards = -v / length[:, None] * test_mm  # base frame, mm
    far, far_ok = _mean_points(world, frames)
    world.move(towards, active)
    near, near_ok = _mean_points(world, frames)
    world.move(-towards, active)
    ok = far_ok & near_ok
    factor = np.stack(
        [_depth_factor(near[b], far[b], ok[b], test_mm, float(length[b])) for b in range(B)]
    )
    L = length[:, None, None, None]
    shift = (far - near) * (L / test_mm) * factor[:, :, None, None]
    return np.where(ok[..., None], shift, 0.0), ok


class OffsetCorrected(WorldWrapper):
    """A `PoseWorld` whose target points are shifted by `shift` (B, J, K, 2): the images
    the tool's points would have at the offset the shift was measured for. A target point
    whose shift was not measured (`measured` (B, J, K) False) is invalid; everything else
    is the world's (`WorldWrapper`)."""

    world: PoseWorld

    def __init__(self, world: PoseWorld, shift: FloatArray, measured: BoolArray) -> None:
        super().__init__(world)
        self._shift = np.asarray(shift, float)
        self._measured = np.asarray(measured, bool)

    @property
    def n_points(self) -> int:
        return self.world.n_points

    def observe_points(self) -> PointsObservation:
        p = self.world.observe_points()
        valid = np.asarray(p.target_valid, bool) & self._measured
        return PointsObservation(
            p.tool_px, np.asarray(p.target_px, float) + self._shift, p.tool_valid, valid
        )

    def observe(self) -> Observation:
        """Point 0 of each mark, the target's shifted (a position stage with Δc = 0)."""
        p = self.observe_points()
        return Observation(
            p.tool_px[:, :, 0], p.target_px[:, :, 0], p.tool_valid[:, :, 0], p.target_valid[:, :, 0]
        )

    def rotate(self, rotvec_deg: FloatArray, active: BoolArray) -> None:
        self.world.rotate(rotvec_deg, active)

    def orientation(self) -> FloatArray:
        return self.world.orientation()


class FixedGoal(OffsetCorrected):
    """A `PoseWorld` whose target points are fixed goal images `goal_px` (B, J, K, 2),
    valid where `known` (B, J, K) (`core.selfcal.pose.goal_images`): not the tracked
    target plus a shift, since with the tool over the target its arms and balls hide
    parts of the target's discs (up to 4 px of tracking error in the keyed scene)."""

    def __init__(self, world: PoseWorld, goal_px: FloatArray, known: BoolArray) -> None:
        super().__init__(world, np.zeros_like(goal_px, dtype=float), known)
        self._goal = np.asarray(goal_px, float)

    def observe_points(self) -> PointsObservation:
        p = self.world.observe_points()
        return PointsObservation(p.tool_px, self._goal.copy(), p.tool_valid, self._measured.copy())


def offset_corrected(
    world: PoseWorld, offset_mm: FloatArray, test_mm: float, frames: int = 4
) -> OffsetCorrected:
    """`world` with its goal images corrected for the offset (`measure_offset_shift`,
    then `OffsetCorrected`)."""
    shift, measured = measure_offset_shift(world, offset_mm, test_mm, frames)
    return OffsetCorrected(world, shift, measured)
