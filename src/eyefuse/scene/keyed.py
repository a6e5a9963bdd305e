"""The keyed peg (issue 11, the scene task): a square peg and a square hole in a block
whose pose is random, and the track points on both (docs/orientation.md, "The scene").

Geometry (tool frame: origin at the tool point m, axes the flange's, z along the peg
towards its tip; target frame: origin at the hole's centre on the block's top face, z
along the hole's axis into the block; both mm, the task frame's conventions):

* The tool: a square peg of half-width `PEG_HALF_MM` whose tip lies `TIP_MM` along z
  from the tool point. The tool point is the centre of an orange ball the peg passes
  through (track point 0); two arms in the ball's plane carry a yellow and a magenta
  ball `MARK_ARM_MM` from the axis (track points 1 and 2).
* The block: `BLOCK_HALF_MM` wide, `BLOCK_DEPTH_MM` high, a square hole of half-width
  `HOLE_HALF_MM` (clearance 1.5 mm a side, as the round peg's) `HOLE_DEPTH_MM` deep. On its
  top face: a green square frame around the hole (track point 0, the target point g) and
  a cyan and a blue disc where the tool's balls are in the tool frame (points 1 and 2).
  The goal pose puts the tool's frame on the target's, `TIP_MM + 50` mm back along the
  hole's axis: the peg's tip 50 mm above the hole, its sides parallel to the hole's, each
  tool ball above its disc. The tool's balls stay `TIP_MM - HOLE_DEPTH_MM` above the
  discs when the peg is at the bottom of the hole: nothing of the marks touches.
* The block's pose: turned about the vertical by up to `MAX_YAW_DEG`, tilted by up to
  `MAX_TILT_DEG` about a horizontal axis of random direction (`sample_block_pose`).

Track points are told apart by their hue (`HueMark`): six saturated colours, one per
point, each with its own feature channel, so that each point is marked and tracked on
its own and has its own validity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from ..vision.features import HueMark
from .frames import R_TASK
from .mjcf import SHOULDER_HEIGHT_M

__all__ = [
    "BLOCK_HALF_MM",
    "GOAL_ABOVE_MM",
    "HOLE_DEPTH_MM",
    "HOLE_HALF_MM",
    "MARK_ARM_MM",
    "MARK_CENTRE_MM",
    "MAX_TILT_DEG",
    "MAX_YAW_DEG",
    "PEG_HALF_MM",
    "TARGET_COLOURS",
    "TIP_MM",
    "TOOL_COLOURS",
    "BlockPose",
    "block_xml",
    "goal_offset_mm",
    "keyed_assets",
    "mark_layout_mm",
    "sample_block_pose",
    "target_layout_mm",
    "tool_xml",
]

FloatArray = NDArray[np.float64]

TIP_MM = 45.0
"""The peg's tip from the tool point along the tool's z, mm."""
PEG_HALF_MM = 6.0
"""Half the square peg's side, mm."""
HOLE_HALF_MM = 7.5
"""Half the square hole's side, mm (1.5 mm clearance a side)."""
HOLE_DEPTH_MM = 30.0
"""The hole's depth, mm."""
BLOCK_HALF_MM = 100.0
"""Half the block's side, mm."""
BLOCK_DEPTH_MM = 60.0
"""The block's height, mm."""
MARK_ARM_MM = 80.0
"""Distance of track points 1 and 2 from the axis, mm (on tool and block alike)."""
MARK_ANGLES_DEG = (0.0, 120.0)
"""Directions of track points 1 and 2 about the z axis, from x towards y, degrees."""
GOAL_ABOVE_MM = 50.0
"""The peg's tip above the hole along the hole's axis at the goal, mm (the paper's Δc)."""
MAX_YAW_DEG = 45.0
"""The block is turned about the vertical by up to this, degrees."""
MAX_TILT_DEG = 15.0
"""The block is tilted by up to this, degrees."""
MARK_CENTRE_MM = 0.3
"""The block's marks' outline centres above its top face, mm: the middle of their 0.6 mm
slabs (`block_xml`), where a camera's view of the slab's side puts the outline's centre
(`scene.keyed_world`; measured on 8 runs' first frames: the outline centres lie 0.11 px
mean from the true images of the slabs' middles, 0.26 px from the face's)."""
_FLANGE_TO_TOOL_M = 0.150
"""The tool point (the orange ball) along the flange's z, m: 65 mm below the tool's cube,
where cameras above the arm still see it (at 110 mm the cube hid it from the third)."""
_BALL_M, _COLLAR_M, _DISC_M = 0.008, 0.011, 0.009


def goal_offset_mm() -> tuple[float, float, float]:
    """Δc of the tool point in the target's frame: `GOAL_ABOVE_MM` above the hole for the
    tip, i.e. the tool point `TIP_MM + GOAL_ABOVE_MM` back along the hole's axis, mm."""
    return (0.0, 0.0, -(TIP_MM + GOAL_ABOVE_MM))


def mark_layout_mm() -> FloatArray:
    """(3, 3) the track points in the tool's frame, and in the target's (the same), mm."""
    angles = np.deg2rad(MARK_ANGLES_DEG)
    arms = MARK_ARM_MM * np.stack([np.cos(angles), np.sin(angles), np.zeros(2)], axis=1)
    return np.vstack([np.zeros(3), arms])


def target_layout_mm() -> FloatArray:
    """(3, 3) the block's track points as their outlines' centres are, in the target's
    frame, mm: `mark_layout_mm()` `MARK_CENTRE_MM` above the top face (its z points into
    the block), so that a layout fitted to them has its origin at the hole's centre on
    the face."""
    return mark_layout_mm() - np.array([0.0, 0.0, MARK_CENTRE_MM])


_TOOL = (
    ("orange", (1.0, 0.35, 0.02)),
    ("yellow", (1.0, 0.95, 0.05)),
    ("magenta", (0.9, 0.05, 0.9)),
)
_TARGET = (("green", (0.1, 0.75, 0.2)), ("cyan", (0.05, 0.75, 0.85)), ("blue", (0.1, 0.2, 0.95)))
TOOL_COLOURS: tuple[HueMark, ...] = tuple(HueMark.of(f"{n} mark", c) for n, c in _TOOL)
"""Track points 0, 1, 2 of the tool: orange (the tool point), yellow, magenta."""
TARGET_COLOURS: tuple[HueMark, ...] = tuple(HueMark.of(f"{n} mark", c) for n, c in _TARGET)
"""Track points 0, 1, 2 of the block: green (around the hole), cyan, blue."""


def keyed_assets() -> str:
    """The materials of the keyed tool and block (`build_mjcf(assets=...)`)."""
    rows = [
        f'<material name="key_{name}" rgba="{" ".join(map(str, rgb))} 1" '
        'specular="0" shininess="0"/>'
        for name, rgb in _TOOL + _TARGET
    ]
    rows.append('<material name="key_grey" rgba="0.45 0.46 0.5 1" specular="0.2"/>')
    # the block is a neutral grey: wood's orange hue lies 12° from the tool point's
    rows.append('<material name="key_block" rgba="0.62 0.6 0.58 1" specular="0.05"/>')
    return "".join(rows)


@dataclass(frozen=True)
class BlockPose:
    """The block's orientation in the task frame.

    Attributes:
        yaw_deg: turn about the vertical (the task's z), degrees.
        tilt_deg: tilt of the hole's axis from the vertical, degrees.
        tilt_towards_deg: direction about the vertical of the horizontal axis the block
            is tilted about, degrees.
    """

    yaw_deg: float = 0.0
    tilt_deg: float = 0.0
    tilt_towards_deg: float = 0.0

    def __post_init__(self) -> None:
        for key, value, top in (
            ("yaw_deg", self.yaw_deg, 90.0),
            ("tilt_deg", self.tilt_deg, 30.0),
            ("tilt_towards_deg", self.tilt_towards_deg, 360.0),
        ):
            if not (np.isfinite(value) and abs(value) <= top):
                raise ConfigError(f"block.{key}", value, f"a number in [-{top:g}, {top:g}]")

    def rotation(self) -> FloatArray:
        """(3, 3) the target frame in the task frame (columns: its axes; z: the hole's
        axis, into the block): the tilt applied after the yaw."""
        from scipy.spatial.transform import Rotation

        phi = np.deg2rad(self.tilt_towards_deg)
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        tilt = Rotation.from_rotvec(np.deg2rad(self.tilt_deg) * axis)
        yaw = Rotation.from_euler("z", self.yaw_deg, degrees=True)
        return np.asarray((tilt * yaw).as_matrix(), dtype=float)


def sample_block_pose(
    rng: np.random.Generator, max_yaw_deg: float = MAX_YAW_DEG, max_tilt_deg: float = MAX_TILT_DEG
) -> BlockPose:
    """A random block pose: yaw uniform in ±`max_yaw_deg`, tilt uniform in
    [0, `max_tilt_deg`] about a horizontal axis of uniform direction."""
    for key, value in (("max_yaw_deg", max_yaw_deg), ("max_tilt_deg", max_tilt_deg)):
        if not (np.isfinite(value) and 0 <= value <= 90):
            raise ConfigError(key, value, "a number in [0, 90] degrees")
    yaw, tilt, towards = rng.uniform(-1, 1), rng.uniform(0, 1), rng.uniform(0, 360)
    return BlockPose(float(yaw * max_yaw_deg), float(tilt * max_tilt_deg), float(towards))


def _f(values: FloatArray | tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def tool_xml() -> str:
    """The keyed tool on the flange (z along the approach): flange, grey cube, a thin rod
    to the orange ball (the tool point), the square peg below it (collision geoms "peg",
    the part that goes into the hole, and "peg_shaft"), the two arms with their balls."""
    c = _FLANGE_TO_TOOL_M
    tip = c + TIP_MM / 1000.0
    w = PEG_HALF_MM / 1000.0
    lower = c + 0.015  # below this the peg may go into the hole
    parts = [
        '<inertial pos="0 0 0.08" mass="0.6" diaginertia="0.001 0.001 0.001"/>',
        '<geom class="tool" type="cylinder" size="0.035 0.005" pos="0 0 0.005"/>',
        '<geom class="tool" type="box" size="0.025 0.025 0.025" pos="0 0 0.06" '
        'material="key_grey"/>',
        f'<geom class="tool" type="cylinder" fromto="0 0 0.085 0 0 {c:.6g}" size="0.0012" '
        'material="key_grey"/>',
        f'<geom class="tool" type="box" size="{w:.6g} {w:.6g} {(tip - c) / 2:.6g}" '
        f'pos="0 0 {(tip + c) / 2:.6g}" material="steel"/>',
        f'<geom name="peg" class="collide" group="3" type="box" '
        f'size="{w:.6g} {w:.6g} {(tip - lower) / 2:.6g}" pos="0 0 {(tip + lower) / 2:.6g}"/>',
        f'<geom name="peg_shaft" class="collide" group="3" type="capsule" size="0.0025" '
        f'fromto="0 0 0.085 0 0 {lower:.6g}"/>',
        f'<geom class="tool" type="sphere" size="{_COLLAR_M}" pos="0 0 {c:.6g}" '
        'material="key_orange"/>',
        f'<site name="tool_point" pos="0 0 {c:.6g}" size="0.002"/>',
    ]
    for (name, _), p in zip(_TOOL[1:], mark_layout_mm()[1:], strict=True):
        end = p / 1000.0  # the tool frame is the flange's, shifted to the tool point
        parts.append(  # the arm leaves the peg below the ball: seen from above, behind it
            f'<geom class="tool" type="capsule" size="0.002" '
            f'fromto="0 0 {c + 0.01:.6g} {end[0]:.6g} {end[1]:.6g} {c:.6g}" material="key_grey"/>'
            f'<geom class="tool" type="sphere" size="{_BALL_M}" '
            f'pos="{end[0]:.6g} {end[1]:.6g} {c:.6g}" material="key_{name}"/>'
        )
    return "".join(parts)


def block_xml(hole_world_m: FloatArray, pose: BlockPose) -> str:
    """The block (body frame: origin at the hole's centre on the top face, z out of the
    top face, x and y the target frame's x and -y) on a column from the floor."""
    R_body = R_TASK @ pose.rotation() @ R_TASK  # the task-convention frame with z up
    quat = np.zeros(4)
    from scipy.spatial.transform import Rotation

    x, y, z, w_ = Rotation.from_matrix(R_body).as_quat()
    quat[:] = (w_, x, y, z)
    L, h = BLOCK_HALF_MM / 1000.0, BLOCK_DEPTH_MM / 1000.0
    w, depth = HOLE_HALF_MM / 1000.0, HOLE_DEPTH_MM / 1000.0
    half_x, mid = (L - w) / 2, (L + w) / 2
    geoms = [
        f'<geom class="collide" type="box" size="{half_x:.6g} {L:.6g} {h / 2:.6g}" '
        f'pos="{s * mid:.6g} 0 {-h / 2:.6g}" material="key_block"/>'
        for s in (-1, 1)
    ] + [
        f'<geom class="collide" type="box" size="{w:.6g} {half_x:.6g} {h / 2:.6g}" '
        f'pos="0 {s * mid:.6g} {-h / 2:.6g}" material="key_block"/>'
        for s in (-1, 1)
    ]
    plug = (h - depth) / 2
    geoms.append(
        f'<geom name="hole_bottom" class="collide" type="box" size="{w:.6g} {w:.6g} {plug:.6g}" '
        f'pos="0 0 {-h + plug:.6g}" material="holewall"/>'
    )
    # the hole's walls seen from above are dark: a thin dark lining just inside the hole
    for s in (-1, 1):
        geoms.append(
            f'<geom class="visual" type="box" size="0.0005 {w:.6g} {depth / 2:.6g}" '
            f'pos="{s * (w - 0.0005):.6g} 0 {-depth / 2:.6g}" material="holewall"/>'
            f'<geom class="visual" type="box" size="{w:.6g} 0.0005 {depth / 2:.6g}" '
            f'pos="0 {s * (w - 0.0005):.6g} {-depth / 2:.6g}" material="holewall"/>'
        )
    inner, outer = w + 0.0015, 0.022
    frame_mid, frame_half = (inner + outer) / 2, (outer - inner) / 2
    for s in (-1, 1):  # the green square frame around the hole (track point 0)
        geoms.append(
            f'<geom class="visual" type="box" size="{frame_half:.6g} {outer:.6g} 0.0003" '
            f'pos="{s * frame_mid:.6g} 0 0.0003" material="key_green"/>'
            f'<geom class="visual" type="box" size="{inner:.6g} {frame_half:.6g} 0.0003" '
            f'pos="0 {s * frame_mid:.6g} 0.0003" material="key_green"/>'
        )
    for (name, _), p in zip(_TARGET[1:], mark_layout_mm()[1:], strict=True):
        body = R_TASK @ p / 1000.0  # target frame -> body frame (y and z flipped)
        geoms.append(
            f'<geom class="visual" type="cylinder" size="{_DISC_M} 0.0003" '
            f'pos="{body[0]:.6g} {body[1]:.6g} 0.0003" material="key_{name}"/>'
        )
    column_top = hole_world_m[2] - h - 0.004
    floor = -SHOULDER_HEIGHT_M
    column = (
        f'<geom class="collide" type="cylinder" size="0.06 {(column_top - floor) / 2:.6g}" '
        f'pos="{hole_world_m[0]:.6g} {hole_world_m[1]:.6g} {(column_top + floor) / 2:.6g}" '
        'material="table"/>'
    )
    return (
        f'<body name="holed_cube" pos="{_f(hole_world_m)}" quat="{_f(quat)}">{"".join(geoms)}'
        '<site name="hole" pos="0 0 0" size="0.002"/></body>' + column
    )
