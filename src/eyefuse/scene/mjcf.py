"""Write the MJCF of the peg-in-hole scene: PUMA 560 from DH, tool with peg, holed cube, cameras.

Geometry (world frame, z up; sizes in the docstrings are mm, MJCF is in m and rad):

* The arm: one body per DH link; link i's body sits on frame i-1 and turns about its z,
  frame i is the child body at (a_i, 0, d_i) turned by Rx(alpha_i). Gravity is compensated
  on every body, joints are driven by position servos. Only the peg collides.
* The tool on the flange (frame 6, z_6 along the approach): a 50 mm cube and a ball-tipped
  peg, a steel shaft of radius 2.5 mm ending 70 mm below the cube in an orange ball of
  radius `peg_radius_mm` (the tool mark; the ball sets the clearance in the hole). A ball
  looks the same from every side, so its image centre stays the projection of its centre
  (only the thin shaft hides a sliver). The tool point m is the ball's centre, 155 mm
  along z_6.
* The holed cube: 60 mm, top face at the hole centre; the hole (radius `hole_radius_mm`,
  the in-radius of a 16-sided wall, depth `hole_depth_mm`) is lined by a green annulus
  (the target mark, radii 8-20 mm) on the top face.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .config import CameraConfig, SceneConfig
from .frames import task_to_world
from .puma import PUMA560, DHTable

__all__ = ["HIDDEN_GROUP", "TOOL_POINT_M", "build_mjcf", "camera_axes"]

TOOL_POINT_M = 0.155
"""Distance of the tool point (ball centre) from the flange along z_6, m."""

SHAFT_RADIUS_M = 0.0025
SHOULDER_HEIGHT_M = 0.672  # 26.45 inch, mounting surface to shoulder axis
N_WALL = 16
RING_OUTER_M = 0.020
RING_HALF_THICKNESS_M = 0.0003
TARGET_MARK_CENTRE_MM = 1000.0 * RING_HALF_THICKNESS_M
"""How far the target ring's centre (the middle of the slab, what the centre of its
outline images) lies above the hole's opening, mm."""
CUBE_HALF_M = 0.030

_ARM_KP = (4000.0, 4000.0, 2500.0, 400.0, 400.0, 150.0)
# one servo time constant kv/kp for every joint: the lagging joints then stay on the
# commanded joint path, so a straight Cartesian set-point path stays straight
_SERVO_TAU_S = 0.05
_ARM_KV = tuple(_SERVO_TAU_S * kp for kp in _ARM_KP)
_ARM_MASS = (8.0, 17.4, 4.8, 0.82, 0.34, 0.09)
HIDDEN_GROUP = 3
"""Geom group of collision-only geoms (the peg's capsule); cameras do not render it."""


def _f(values: NDArray[np.float64] | tuple[float, ...] | list[float]) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def camera_axes(
    cam: CameraConfig, lookat_w: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Camera position (m) and its image x (right) and y (up) axes in the world frame."""
    az, el, roll = np.deg2rad([cam.azimuth_deg, cam.elevation_deg, cam.roll_deg])
    offset = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    pos = lookat_w + cam.distance_mm / 1000.0 * offset
    forward = -offset
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    x_axis = np.cos(roll) * right + np.sin(roll) * up
    y_axis = -np.sin(roll) * right + np.cos(roll) * up
    return pos, x_axis, y_axis


def _arm(table: DHTable) -> str:
    parts: list[str] = []
    for i in range(table.n_joints):
        a, d, alpha = table.a[i], table.d[i], table.alpha[i]
        lo, hi = table.qlim[i]
        mass = _ARM_MASS[i]
        inertia = max(mass * 0.01, 1e-3)
        geom = ""
        if abs(a) + abs(d) > 1e-9:
            geom = (
                f'<geom class="link" type="capsule" size="0.045" fromto="0 0 0 {a:.6g} 0 {d:.6g}"/>'
            )
        joint_geom = (
            '<geom class="joint" type="cylinder" size="0.06 0.07"/>'
            if i < 3
            else '<geom class="joint" type="cylinder" size="0.04 0.04"/>'
        )
        parts.append(
            f'<body name="link{i + 1}" gravcomp="1">'
            f'<inertial pos="{a / 2:.6g} 0 {d / 2:.6g}" mass="{mass:g}" '
            f'diaginertia="{inertia:g} {inertia:g} {inertia:g}"/>'
            f'<joint name="j{i + 1}" axis="0 0 1" range="{lo:.6g} {hi:.6g}" armature="0.05"/>'
            f"{joint_geom}{geom}"
            f'<body name="frame{i + 1}" pos="{a:.6g} 0 {d:.6g}" '
            f'quat="{np.cos(alpha / 2):.9g} {np.sin(alpha / 2):.9g} 0 0" gravcomp="1">'
        )
    return "".join(parts)


def _tool(cfg: SceneConfig) -> str:
    r = cfg.peg_radius_mm / 1000.0
    shaft = SHAFT_RADIUS_M
    tip = TOOL_POINT_M
    return (
        '<inertial pos="0 0 0.08" mass="0.5" diaginertia="0.001 0.001 0.001"/>'
        '<geom class="tool" type="cylinder" size="0.035 0.005" pos="0 0 0.005"/>'
        '<geom class="tool" type="box" size="0.025 0.025 0.025" pos="0 0 0.06" '
        'material="toolcube"/>'
        f'<geom class="tool" type="cylinder" fromto="0 0 0.085 0 0 {tip:.6g}" size="{shaft:.6g}" '
        'material="steel"/>'
        f'<geom class="tool" type="sphere" pos="0 0 {tip:.6g}" size="{r:.6g}" '
        'material="toolmark"/>'
        f'<geom name="peg_shaft" class="collide" group="{HIDDEN_GROUP}" type="capsule" '
        f'fromto="0 0 0.085 0 0 {tip:.6g}" size="{shaft:.6g}"/>'
        f'<geom name="peg" class="collide" group="{HIDDEN_GROUP}" type="sphere" '
        f'pos="0 0 {tip:.6g}" size="{r:.6g}"/>'
        f'<site name="tool_point" pos="0 0 {tip:.6g}" size="0.002"/>'
    )


def _holed_cube(cfg: SceneConfig) -> str:
    hole = task_to_world(cfg.hole_mm, cfg.task_origin_mm)
    rh = cfg.hole_radius_mm / 1000.0
    depth = cfg.hole_depth_mm / 1000.0
    h = CUBE_HALF_M
    half_t = RING_OUTER_M * np.tan(np.pi / N_WALL)
    ring = RING_HALF_THICKNESS_M
    rc, half_r = (rh + RING_OUTER_M) / 2, (RING_OUTER_M - rh) / 2
    geoms: list[str] = []
    for k in range(N_WALL):
        phi = 2 * np.pi * k / N_WALL
        c = (rc * np.cos(phi), rc * np.sin(phi))
        geoms.append(
            f'<geom name="wall{k}" class="collide" type="box" '
            f'size="{half_r:.6g} {half_t:.6g} {h:.6g}" '
            f'pos="{c[0]:.6g} {c[1]:.6g} {-h:.6g}" euler="0 0 {phi:.6g}" material="holewall"/>'
            f'<geom class="visual" type="box" size="{half_r:.6g} {half_t:.6g} {ring:.6g}" '
            f'pos="{c[0]:.6g} {c[1]:.6g} {ring:.6g}" euler="0 0 {phi:.6g}" material="targetmark"/>'
        )
    inner = 0.014
    mid, half_w = (inner + h) / 2, (h - inner) / 2
    for sx in (-1, 1):
        geoms.append(
            f'<geom class="collide" type="box" size="{half_w:.6g} {h:.6g} {h:.6g}" '
            f'pos="{sx * mid:.6g} 0 {-h:.6g}" material="wood"/>'
        )
        geoms.append(
            f'<geom class="collide" type="box" size="{inner:.6g} {half_w:.6g} {h:.6g}" '
            f'pos="0 {sx * mid:.6g} {-h:.6g}" material="wood"/>'
        )
    plug_half = (2 * h - depth) / 2
    geoms.append(
        f'<geom name="hole_bottom" class="collide" type="box" '
        f'size="{inner:.6g} {inner:.6g} {plug_half:.6g}" '
        f'pos="0 0 {-2 * h + plug_half:.6g}" material="holewall"/>'
    )
    table_top = hole[2] - 2 * h
    half_height = (table_top + SHOULDER_HEIGHT_M) / 2
    table = (
        f'<geom class="collide" type="box" size="0.35 0.35 {half_height:.6g}" '
        f'pos="{hole[0]:.6g} {hole[1]:.6g} {table_top - half_height:.6g}" '
        'material="table"/>'
    )
    return (
        f'<body name="holed_cube" pos="{_f(hole)}">{"".join(geoms)}'
        '<site name="hole" pos="0 0 0" size="0.002"/></body>' + table
    )


def _cameras(cfg: SceneConfig) -> str:
    lookat = task_to_world(cfg.lookat_mm, cfg.task_origin_mm)
    out = []
    for j, cam in enumerate(cfg.cameras):
        pos, x_axis, y_axis = camera_axes(cam, lookat)
        out.append(
            f'<camera name="cam{j}" pos="{_f(pos)}" xyaxes="{_f(x_axis)} {_f(y_axis)}" '
            f'fovy="{cam.fovy_deg:.6g}" resolution="{cam.width} {cam.height}"/>'
        )
    return "".join(out)


def build_mjcf(
    cfg: SceneConfig, tool: str | None = None, block: str | None = None, assets: str = ""
) -> str:
    """The scene's MJCF document for `cfg` (compile with `mujoco.MjModel.from_xml_string`).

    Args:
        cfg: the scene.
        tool: the tool's bodies and geoms on the flange (default: the ball-tipped peg);
            it must name the site "tool_point" and the collision geoms "peg" and
            "peg_shaft" (`scene.arm.Arm`).
        block: the target's bodies and geoms in the world body (default: the holed cube
            on its table).
        assets: further `<asset>` entries (materials) the tool or block use.
    """
    table = PUMA560
    width = max(c.width for c in cfg.cameras)
    height = max(c.height for c in cfg.cameras)
    actuators = "".join(
        f'<position name="a{i + 1}" joint="j{i + 1}" kp="{_ARM_KP[i]:g}" kv="{_ARM_KV[i]:g}"/>'
        for i in range(table.n_joints)
    )
    close = "</body>" * (2 * table.n_joints)
    return f"""<mujoco model="eyefuse_peg_in_hole">
<compiler angle="radian"/>
<option timestep="0.002" integrator="implicitfast" cone="elliptic"/>
<visual>
  <quality shadowsize="0" offsamples="0"/>
  <global offwidth="{width}" offheight="{height}"/>
  <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  <map znear="0.01" zfar="20"/>
</visual>
<asset>
  <texture name="floor" type="2d" builtin="checker" rgb1="0.32 0.33 0.36" rgb2="0.26 0.27 0.3"
    width="256" height="256"/>
  <texture name="wood" type="2d" builtin="flat" rgb1="0.72 0.55 0.33" rgb2="0.58 0.42 0.24"
    mark="random" random="0.25" width="128" height="128"/>
  <texture name="table" type="2d" builtin="flat" rgb1="0.78 0.76 0.72" rgb2="0.7 0.68 0.64"
    mark="random" random="0.02" width="256" height="256"/>
  <material name="floor" texture="floor" texrepeat="8 8"/>
  <material name="wood" texture="wood" texrepeat="1 1" specular="0.1"/>
  <material name="table" texture="table" texrepeat="2 2" specular="0.05"/>
  <material name="holewall" rgba="0.12 0.08 0.05 1"/>
  <material name="targetmark" rgba="0.1 0.75 0.2 1" specular="0.1"/>
  <material name="toolmark" rgba="1.0 0.45 0.05 1" specular="0" shininess="0"/>
  <material name="toolcube" rgba="0.25 0.4 0.8 1" specular="0.2"/>
  <material name="steel" rgba="0.6 0.62 0.66 1" specular="0.5"/>
  <material name="arm" rgba="0.82 0.82 0.78 1" specular="0.2"/>
  <material name="joint" rgba="0.35 0.35 0.38 1" specular="0.2"/>{assets}
</asset>
<default>
  <geom contype="0" conaffinity="0" friction="0.3 0.005 0.0001" solref="0.002 1"/>
  <default class="link"><geom material="arm"/></default>
  <default class="joint"><geom material="joint"/></default>
  <default class="tool"><geom/></default>
  <default class="visual"><geom/></default>
  <default class="collide"><geom contype="1" conaffinity="1"/></default>
</default>
<worldbody>
  <light name="sun" directional="true" pos="0 0 3" dir="-0.3 0.2 -1" diffuse="0.55 0.55 0.55"
    castshadow="false"/>
  <geom name="floor" type="plane" size="4 4 0.1" pos="0 0 {-SHOULDER_HEIGHT_M}" material="floor"/>
  <geom type="cylinder" size="0.11 {SHOULDER_HEIGHT_M / 2:.6g}"
    pos="0 0 {-SHOULDER_HEIGHT_M / 2:.6g}" material="joint"/>
  {_holed_cube(cfg) if block is None else block}
  {_cameras(cfg)}
  {_arm(table)}{_tool(cfg) if tool is None else tool}{close}
</worldbody>
<actuator>{actuators}</actuator>
</mujoco>
"""
