"""Scene parameters: the arm's task frame, the hole, the peg, the cameras.

Frames (all positions the controller and the user see are in the *task frame*):

* MuJoCo world frame = PUMA DH frame 0: origin on the shoulder, z up, metres.
* Task frame (the paper's robot frame, the `World` protocol's base frame): x along
  x_0, y along -y_0, z along -z_0 (z points *down*), origin at `task_origin_mm` in frame 0,
  millimetres. With z down the paper's goal offset dc = (0, 0, -50) mm is 50 mm *above*
  the hole, and the paper's hole centre (-30, 340, 163) mm and start (150, 250, 0) mm are
  used verbatim. The origin offset puts them in the middle of the PUMA 560's reach (the
  paper used a smaller PUMA 200).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import msgspec

from ..errors import ConfigError
from ..vision.template import TrackerConfig
from ._schema import Position, Settings, integer, number, read
from .procedure import ProcedureConfig

__all__ = [
    "CameraConfig",
    "DemoConfig",
    "MarkingConfig",
    "SceneConfig",
    "default_cameras",
    "load_demo_config",
]


class CameraConfig(Settings, frozen=True):
    """One camera, placed by spherical coordinates around the look-at point.

    Attributes:
        azimuth_deg: direction from the look-at point to the camera in the horizontal
            plane, measured from x_0 towards y_0 (MuJoCo world frame), degrees.
        elevation_deg: angle of the camera above the horizontal, degrees.
        distance_mm: distance from the look-at point, mm.
        roll_deg: rotation of the image about the optical axis, degrees.
        fovy_deg: vertical field of view, degrees.
        width: image width, px.
        height: image height, px.
        k1: radial lens distortion applied to the rendered image (0 = none); a pixel at
            normalised radius r (half-diagonal = 1) shows the scene at r (1 + k1 r^2).
        blur_sigma_px: Gaussian blur applied to the image, px (0 = none).
        noise_sigma: Gaussian sensor noise added per pixel and channel, grey levels.
    """

    azimuth_deg: Annotated[float, number(-360.0, 360.0)]
    elevation_deg: Annotated[float, number(5.0, 85.0)]
    distance_mm: Annotated[float, number(600.0, 4000.0)] = 1500.0
    roll_deg: Annotated[float, number(-180.0, 180.0)] = 0.0
    fovy_deg: Annotated[float, number(5.0, 90.0)] = 18.0
    width: Annotated[int, integer(64, 2048)] = 640
    height: Annotated[int, integer(64, 2048)] = 480
    k1: Annotated[float, number(-0.5, 0.5)] = 0.0
    blur_sigma_px: Annotated[float, number(0.0, 5.0)] = 0.0
    noise_sigma: Annotated[float, number(0.0, 30.0)] = 2.0


def default_cameras() -> tuple[CameraConfig, ...]:
    """Three arbitrary views about 1.5 m away; one distorted, one blurred (paper Fig. 6)."""
    return (
        CameraConfig(azimuth_deg=-35.0, elevation_deg=35.0, distance_mm=1500.0, roll_deg=4.0),
        CameraConfig(azimuth_deg=55.0, elevation_deg=42.0, distance_mm=1450.0, k1=0.25),
        CameraConfig(azimuth_deg=-110.0, elevation_deg=50.0, distance_mm=1550.0, blur_sigma_px=1.5),
    )


class SceneConfig(Settings, frozen=True):
    """The physical scene. Positions in the task frame (z down), mm.

    Attributes:
        hole_mm: (3,) centre of the hole's opening (top face of the cube).
        start_mm: (3,) start position of the tool point (centre of the peg's ball tip).
        task_origin_mm: (3,) task-frame origin in DH frame 0 (z up), mm.
        lookat_mm: (3,) point the cameras look at.
        hole_radius_mm: radius of the hole (in-radius of its 16-sided wall).
        peg_radius_mm: radius of the peg, less than the hole's; the radial clearance is the
            difference.
        hole_depth_mm: depth of the hole.
        contact_force_n: the guarded move stops when the peg's contact force exceeds it, N.
        cameras: 2 to 6 cameras.
    """

    hole_mm: Position = (-30.0, 340.0, 163.0)
    start_mm: Position = (150.0, 250.0, 0.0)
    task_origin_mm: Position = (450.0, 0.0, -150.0)
    lookat_mm: Position = (60.0, 295.0, 90.0)
    hole_radius_mm: Annotated[float, number(3.0, 20.0)] = 8.0
    peg_radius_mm: Annotated[float, number(2.0, 19.0)] = 6.5
    hole_depth_mm: Annotated[float, number(10.0, 50.0)] = 40.0
    contact_force_n: Annotated[float, number(0.5, 200.0)] = 10.0
    cameras: Annotated[tuple[CameraConfig, ...], msgspec.Meta(min_length=2, max_length=6)] = (
        msgspec.field(default_factory=default_cameras)
    )

    def __post_init__(self) -> None:
        if self.peg_radius_mm >= self.hole_radius_mm:
            raise ConfigError(
                "scene.peg_radius_mm",
                self.peg_radius_mm,
                f"less than hole_radius_mm = {self.hole_radius_mm:g} (the peg must fit)",
            )

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)


class MarkingConfig(Settings, frozen=True):
    """How the tool and the target are found in the cameras' first images.

    The default marks both by their colours in every camera (`vision.marks`). The other
    choices make a survey first (`scene.survey`): the tool visits the corners of the box
    its three test moves span (`core.selfcal.spread_moves`) and returns to the start,
    every camera imaging it at each corner; the cameras are calibrated from those images
    and the robot's known positions.

    Attributes:
        target: "every-view": the target found by its colour in every camera;
            "one-view": found in one camera only (`target_view`, or the next one that
            sees it whole), and in the others along its epipolar line
            (`vision.epipolar`); a camera whose match is refused is left out.
        target_view: the camera the target is marked in (one-view).
        tool: "mark": the tool's orange ball found by its colour; "motion": found as the
            part that moves with the survey's known moves (`vision.motion`), tracked in a
            colour channel learnt from it.
        cameras: the camera models of the one-view transfer: "selfcal" (calibrated from
            the survey, `core.selfcal.calibrate`) or "true" (the scene's exact cameras;
            evaluation only).
        centres: where a mark's centre is: "enclosing-circle", the centre of its
            thresholded blob's smallest enclosing circle (`vision.detect`); "outline", a
            sub-pixel fit of its outline (the target: the ellipse of the hole's outline,
            `vision.centres`), and the goal taken from the ring's centre, which lies
            `scene.mjcf.TARGET_MARK_CENTRE_MM` above the hole's opening (the ring's
            middle; the servo's dc is shifted by it).
        survey_mm: the survey box's side, mm (each corner's move is flipped to stay
            inside the procedure's workspace box). The models must reach the target,
            several box sides away: 35 mm left them 2-16 px off there, 70 mm 0.2-4.6 px.
    """

    target: Literal["every-view", "one-view"] = "every-view"
    target_view: Annotated[int, integer(0, 5)] = 0
    tool: Literal["mark", "motion"] = "mark"
    cameras: Literal["selfcal", "true"] = "selfcal"
    centres: Literal["enclosing-circle", "outline"] = "enclosing-circle"
    survey_mm: Annotated[float, number(10.0, 150.0)] = 100.0

    @property
    def surveys(self) -> bool:
        """Whether this marking needs the survey (anything but the default)."""
        return self.target != "every-view" or self.tool != "mark"


class DemoConfig(Settings, frozen=True):
    """Everything `eyefuse demo` reads from its TOML file: ``[scene]`` (with
    ``[[scene.cameras]]``), ``[tracking]``, ``[marking]`` and ``[procedure]``; every table
    may be left out."""

    scene: SceneConfig = msgspec.field(default_factory=SceneConfig)
    tracking: TrackerConfig = msgspec.field(default_factory=TrackerConfig)
    marking: MarkingConfig = msgspec.field(default_factory=MarkingConfig)
    procedure: ProcedureConfig = msgspec.field(default_factory=ProcedureConfig)

    def __post_init__(self) -> None:
        if self.marking.target_view >= self.scene.n_cameras:
            raise ConfigError(
                "marking.target_view",
                self.marking.target_view,
                f"a camera index in [0, {self.scene.n_cameras - 1}]",
            )


def load_demo_config(path: str | Path | None = None) -> DemoConfig:
    """Read a demo TOML file.

    Args:
        path: the file; None gives the defaults (those of examples/scene.toml).

    Raises:
        ConfigError: the file cannot be read as TOML, or holds an unknown key, a value of
            the wrong type or out of range; named by its path, with what is allowed.
    """
    if path is None:
        return DemoConfig()
    return read(path, DemoConfig)
