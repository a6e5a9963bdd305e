"""KeyedWorld: the MuJoCo PUMA with the keyed peg and the posed block, as a `PoseWorld`.

B = 1 run, J rendered cameras, K = 3 track points on the tool and on the block
(`scene.keyed`), each point marked by its hue in the first image that shows it whole
and then tracked by its own template, with its own validity. Each tool ball's point is
moved onto its outline in every frame (`tool_outline`); the block's marks are centred on
their outlines in the first `OUTLINE_FRAMES` frames that track them (`target_centres`,
for the calibrated goal: `keyed_goal.target_pixels`). The robot moves the tool
point (task frame, mm) and turns the tool about it (a rotation vector in the tool's
frame, degrees) through `Arm.move_by(..., orientation=R)`; it reports its position and
orientation from its joint encoders. Ground truth (`tool_true_mm`, `target_rotation`,
`orientation_error_deg`, `tip_true_mm`) serves evaluation only.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..vision.centres import OutlineFit, ball_centre, disc_centre, hole_centre, square_centre
from ..vision.detect import detect_mark
from ..vision.features import HueMark
from ..vision.marks import MAX_TARGET_HOLE_OFFSET, TARGET_SEARCH_PX
from ..vision.template import TemplateTracker, TrackerConfig
from ..world import Observation, PointsObservation
from .frames import R_TASK, task_to_world, world_to_task
from .keyed import (
    HOLE_DEPTH_MM,
    TARGET_COLOURS,
    TIP_MM,
    TOOL_COLOURS,
    BlockPose,
    block_xml,
    keyed_assets,
    mark_layout_mm,
    tool_xml,
)
from .mjcf import build_mjcf
from .world import ArmScene, InsertionResult, MarkingError

if TYPE_CHECKING:
    from .config import SceneConfig

__all__ = ["MIN_DISC_AREA", "OUTLINE_FRAMES", "KeyedWorld"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]

OUTLINE_FRAMES = 8
"""Frames in which each of the block's marks is centred on its outline, from its first
tracked frame on (`KeyedWorld.target_centres`): the start and its test moves. Later
frames are taken with the tool over the block, whose arms and balls hide parts of the
discs (a disc was tracked up to 4 px off there in three saved runs)."""


def _centroid(
    colour: HueMark, image: Image, centre: FloatArray, size: NDArray[np.int64]
) -> FloatArray:
    """The feature-weighted centroid of a mark in its bounding box (plus a 2 px margin)."""
    half = np.ceil(np.asarray(size) / 2).astype(int) + 2
    c = np.rint(centre).astype(int)
    h, w = image.shape[:2]
    u0, v0 = max(c[0] - half[0], 0), max(c[1] - half[1], 0)
    u1, v1 = min(c[0] + half[0] + 1, w), min(c[1] + half[1] + 1, h)
    f = colour.feature(np.ascontiguousarray(image[v0:v1, u0:u1])).astype(float)
    total = f.sum()
    if total <= 0:
        return centre
    v, u = np.mgrid[v0:v1, u0:u1]
    return np.array([(f * u).sum() / total, (f * v).sum() / total])


MIN_DISC_AREA = 0.5
"""A disc's outline whose ellipse is smaller than this share of the largest disc ellipse
its camera fitted is refused (`KeyedWorld.target_centres`): both discs are 9 mm on the
block's face, so perspective makes their images differ by about 20 % in area (±10 % in
distance at 1.3 m and more); one much smaller is partly hidden (the peg and an arm in
front of it at the start: a sliver fitted 5 px off in one run)."""


def _outline_centre(
    colour: HueMark, image: Image, centre: FloatArray, size: NDArray[np.int64], frame: bool
) -> OutlineFit | str:
    """A flat mark's centre from its outline in a patch about `centre`.

    A disc: its ellipse's centre (`vision.centres.disc_centre`). The frame around the
    hole: the mean of where the diagonals of its outer outline cross (`square_centre`:
    exact in perspective, but the outline is long and its far corners blur) and of the
    centre of an ellipse through its inner outline (`hole_centre`: the inner square is
    small, so its symmetric centre's perspective bias is too, but it borders the hole,
    whose walls a camera sees on one side only); either alone where the other is
    refused. Measured on the first frames of 8 runs (3 cameras each) against the true
    images of the slab's middle: outer 0.13 px mean, inner 0.11, their mean 0.077.

    Each centre is the image of the middle of the mark's 0.6 mm slab
    (`scene.keyed.MARK_CENTRE_MM`): a camera sees the slab's side that faces it, so
    the outline is the top face's on the far side and the bottom face's on the near one.
    """
    half = int(np.ceil(1.5 * max(size))) + 10
    c = np.rint(centre).astype(int)
    h, w = image.shape[:2]
    u0, v0 = max(c[0] - half, 0), max(c[1] - half, 0)
    patch = np.ascontiguousarray(image[v0 : min(c[1] + half + 1, h), u0 : min(c[0] + half + 1, w)])
    origin = np.array([u0, v0], dtype=float)
    at = centre - origin
    if frame:
        outer = square_centre(patch, colour, at, size.astype(float))
        inner = hole_centre(colour.feature(patch), at, float(max(size)) / 2)
        if isinstance(outer, str) or isinstance(inner, str):
            fit = inner if isinstance(outer, str) else outer
        else:
            fit = OutlineFit(
                (outer.centre_px + inner.centre_px) / 2, outer.axes_px, outer.points, outer.rms
            )
    else:
        fit = disc_centre(patch, colour, at, float(max(size)) / 2)
    if isinstance(fit, str):
        return fit
    return OutlineFit(fit.centre_px + origin, fit.axes_px, fit.points, fit.rms)


class _PointTracker:
    """One track point in one camera: marked when first seen whole, then tracked; a flat
    (static) mark is also centred on its outline in its first `OUTLINE_FRAMES` tracked
    frames (`centres`; `refused`: why a frame gave none); a ball, with `ball`, on its
    outline in every frame (`ball_frames`: frames from the outline, from the template)."""

    def __init__(
        self,
        colour: HueMark,
        tracking: TrackerConfig,
        static: bool,
        ring: bool,
        ball: bool = False,
    ):
        self.colour, self.tracking, self.static, self.ring = colour, tracking, static, ring
        self.ball = ball
        self.tracker: TemplateTracker | None = None
        self.size = np.zeros(2, dtype=np.int64)
        self.radius_px = 0.0
        self.centres: list[OutlineFit] = []
        self.refused: list[str] = []
        self.ball_frames = [0, 0]

    def track(self, image: Image) -> tuple[FloatArray, bool]:
        if self.tracker is None:
            blob = detect_mark(image, self.colour)
            whole = blob is not None and not blob.touches_border
            if whole and self.ring:  # a frame around the hole, seen closed and concentric
                whole = blob is not None and blob.hole_offset < MAX_TARGET_HOLE_OFFSET
            if whole and blob is not None:
                centre = blob.centre_px
                if self.static:  # a flat mark: the centroid of its feature (the enclosing
                    centre = _centroid(self.colour, image, centre, blob.size_px)  # circle's
                    # centre, right for a ball the shaft hides a sliver of, is set by the
                    # two or three outermost pixels of a disc seen at a slant)
                search = TARGET_SEARCH_PX if self.static else None
                self.tracker = TemplateTracker(
                    image, centre, blob.size_px, self.colour, self.tracking, search
                )
                self.size = np.asarray(blob.size_px, dtype=np.int64)
                self.radius_px = float(max(blob.size_px)) / 2
            return np.full(2, np.nan), False  # it counts from the next frame on
        result = self.tracker.track(image)
        tried = len(self.centres) + len(self.refused)
        if result.valid and self.static and tried < OUTLINE_FRAMES:
            fit = _outline_centre(self.colour, image, result.position_px, self.size, self.ring)
            if isinstance(fit, str):
                self.refused.append(fit)
            else:
                self.centres.append(fit)
        if result.valid and self.ball:
            ball = ball_centre(image, self.colour, result.position_px, self.radius_px)
            if not isinstance(ball, str):
                self.ball_frames[0] += 1
                self.radius_px = ball.radius_px
                return ball.centre_px, True
            self.ball_frames[1] += 1
        return (result.position_px if result.valid else np.full(2, np.nan)), result.valid


class KeyedWorld(ArmScene):
    """The keyed-peg scene as a `PoseWorld` with one run (see the module docstring).

    Args:
        config: the scene (cameras, start of the tool point, the hole's centre, the
            contact force threshold); its peg and hole sizes are the round peg's and
            are not used (`scene.keyed` has the keyed ones).
        block: the block's pose.
        rng: the image noise (camera j draws from the j-th child, as `SceneWorld`).
        tracking: the template trackers' parameters.
        tool_outline: the tool's balls centred on their outlines in every frame
            (`vision.centres.ball_centre`, its threshold model on the hue feature, seeded
            by the template's point; the template's point where it is refused); False:
            the template's point (before 2026-12-25). Measured at the goal pose of 4 runs:
            0.20-0.29 px mean from the true images, the templates 0.28-0.34 (cut at the
            start pose, they drift as the tool turns); the blurred and the distorted
            camera stay near 0.3 px, the sharp one falls from 0.08-0.27 to 0.01-0.22.

    Raises:
        MarkingError: fewer than two cameras see the tool point and the target point in
            their first images.
    """

    def __init__(
        self,
        config: SceneConfig,
        block: BlockPose,
        rng: np.random.Generator,
        tracking: TrackerConfig | None = None,
        tool_outline: bool = True,
    ) -> None:
        hole_w = task_to_world(config.hole_mm, config.task_origin_mm)
        xml = build_mjcf(
            config, tool=tool_xml(), block=block_xml(hole_w, block), assets=keyed_assets()
        )
        super().__init__(config, rng, xml)
        self.block = block
        self.target_rotation = block.rotation()
        self.layout_mm = mark_layout_mm()
        self.observations: list[PointsObservation] = []
        self.poses: list[tuple[FloatArray, FloatArray]] = []
        """The tool point (3,) and orientation (3, 3) the encoders gave at each observation."""
        tracking = tracking or TrackerConfig()
        self._points = [
            [_PointTracker(c, tracking, False, False, tool_outline) for c in TOOL_COLOURS]
            + [_PointTracker(c, tracking, True, k == 0) for k, c in enumerate(TARGET_COLOURS)]
            for _ in range(config.n_cameras)
        ]
        try:
            self.frames.first = self._track(self.render_all())[2]
            self.frames.last = self.frames.first
            seen = [
                t[0].tracker is not None and t[len(TOOL_COLOURS)].tracker is not None
                for t in self._points
            ]
            if sum(seen) < 2:
                raise MarkingError(
                    "the tool point and the target point must be found in at least two "
                    f"cameras' first images (found in cameras {np.flatnonzero(seen).tolist()}); "
                    "move the cameras or the start position"
                )
        except BaseException:
            self.rig.close()
            raise

    # --- the PoseWorld protocol (the World part: `ArmScene`) -------------------------

    @property
    def n_points(self) -> int:
        return len(TOOL_COLOURS)

    def _track(self, images: list[Image]) -> tuple[FloatArray, NDArray[np.bool_], list[Image]]:
        t0 = time.perf_counter()
        K, J = self.n_points, self.n_cameras
        px = np.full((J, 2 * K, 2), np.nan)
        ok = np.zeros((J, 2 * K), dtype=bool)
        for j, image in enumerate(images):
            for k, point in enumerate(self._points[j]):
                px[j, k], ok[j, k] = point.track(image)
        self.times.track_s += time.perf_counter() - t0
        return px, ok, images

    def target_centres(self) -> tuple[FloatArray, NDArray[np.int64]]:
        """The block's marks centred on their outlines: (J, K, 2) each camera's median
        of its first `OUTLINE_FRAMES` tracked frames' outline centres (NaN where no frame
        gave one: not seen, refused, or a disc partly hidden: `MIN_DISC_AREA`), and
        (J, K) how many frames gave one. The block and the cameras do not move: the
        median averages the image noise and drops a minority of frames with something
        in front of the mark."""
        K, J = self.n_points, self.n_cameras
        px = np.full((J, K, 2), np.nan)
        count = np.zeros((J, K), dtype=np.int64)
        for j in range(J):
            marks = self._points[j][K:]
            areas = [[float(np.prod(f.axes_px)) for f in m.centres] for m in marks]
            largest = max((a for k in range(1, K) for a in areas[k]), default=0.0)
            for k, point in enumerate(marks):
                kept = [
                    f.centre_px
                    for f, area in zip(point.centres, areas[k], strict=True)
                    if k == 0 or area >= MIN_DISC_AREA * largest
                ]
                if kept:
                    px[j, k] = np.median(np.stack(kept), axis=0)
                    count[j, k] = len(kept)
        return px, count

    def observe_points(self) -> PointsObservation:
        """Render every camera and track every point in each image."""
        px, ok, images = self._track(self.render_all())
        self.frames.last = images
        K = self.n_points
        obs = PointsObservation(px[None, :, :K], px[None, :, K:], ok[None, :, :K], ok[None, :, K:])
        self.observations.append(obs)
        self.poses.append((self.position_mm()[0], self.orientation()[0]))
        return obs

    def observe(self) -> Observation:
        """A frame of point 0 of each mark (the tool point and the target point)."""
        p = self.observe_points()
        return Observation(
            p.tool_px[:, :, 0], p.target_px[:, :, 0], p.tool_valid[:, :, 0], p.target_valid[:, :, 0]
        )

    def rotate(self, rotvec_deg: FloatArray, active: NDArray[np.bool_]) -> None:
        """Turn the tool about the tool point by `rotvec_deg` (1, 3), a rotation vector in
        the tool's frame, degrees, and settle."""
        if not bool(np.asarray(active).reshape(-1)[0]):
            return
        t0 = time.perf_counter()
        self.arm.move_by(np.zeros(3), orientation=self._turned(rotvec_deg))
        self.times.control_s += time.perf_counter() - t0
        self.times.moves += 1

    def can_rotate(self, rotvec_deg: FloatArray, active: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """(1,) whether the arm reaches every waypoint of `rotate(rotvec_deg)` within its
        joint limits (`Arm.can_move_by`), nothing moved; True where not `active`."""
        if not bool(np.asarray(active).reshape(-1)[0]):
            return np.ones(1, dtype=bool)
        return np.array([self.arm.can_move_by(np.zeros(3), orientation=self._turned(rotvec_deg))])

    def _turned(self, rotvec_deg: FloatArray) -> FloatArray:
        """(3, 3) the commanded orientation turned by `rotvec_deg` (tool frame, deg)."""
        from scipy.spatial.transform import Rotation

        turn = Rotation.from_rotvec(np.deg2rad(np.asarray(rotvec_deg, float).reshape(3)))
        return np.asarray(self.arm.orientation) @ turn.as_matrix()

    def orientation(self) -> FloatArray:
        """(1, 3, 3) the tool's orientation from the joint encoders (tool to task frame)."""
        return (R_TASK @ self.arm.tool_orientation())[None]

    # --- the insertion --------------------------------------------------------------

    def insert(
        self, max_travel_mm: float = 120.0, direction: FloatArray | None = None
    ) -> InsertionResult:
        """Force-guarded move along `direction` (task frame; default the tool's own z, the
        peg's axis as the robot reports it) until the contact force threshold.

        Returns:
            The outcome measured from ground truth: depth of the tip below the hole's top
            face along the true hole axis, the tip's distance from that axis at the start.
        """
        t0 = time.perf_counter()
        axis = self.target_rotation[:, 2]
        hole = np.asarray(self.config.hole_mm, dtype=float)
        offset = self.tip_true_mm() - hole
        lateral = float(np.linalg.norm(offset - (offset @ axis) * axis))
        u = self.orientation()[0][:, 2] if direction is None else np.asarray(direction, float)
        res = self.arm.guarded_move(R_TASK @ u, max_travel_mm / 1000.0, self.config.contact_force_n)
        self.times.control_s += time.perf_counter() - t0
        depth = float((self.tip_true_mm() - hole) @ axis)
        return InsertionResult(depth >= HOLE_DEPTH_MM / 2, depth, lateral, float(res.force_n))

    # --- evaluation only ------------------------------------------------------------

    def tool_true_mm(self) -> FloatArray:
        """(3,) the true tool point, task frame, mm (evaluation only)."""
        return world_to_task(self.arm.tool_point_m(), self.config.task_origin_mm)

    def tip_true_mm(self) -> FloatArray:
        """(3,) the true centre of the peg's tip, task frame, mm (evaluation only)."""
        return self.tool_true_mm() + self.orientation()[0] @ np.array([0.0, 0.0, TIP_MM])

    def orientation_error_deg(self) -> float:
        """The true angle between the tool's frame and the target's, degrees."""
        R = self.target_rotation.T @ self.orientation()[0]
        return float(np.rad2deg(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))))

    def project_true(self, j: int, p_task_mm: FloatArray) -> FloatArray:
        """(N, 2) true pixel positions of task-frame points in camera j (evaluation only)."""
        self._mj.mj_forward(self.model, self.data)
        p_w = task_to_world(np.atleast_2d(p_task_mm), self.config.task_origin_mm)
        return self.rig.project(self.data, j, p_w)
