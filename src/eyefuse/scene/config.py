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

from dataclasses import dataclass, field

from eyefuse.errors import ConfigError
from eyefuse.scene._toml import Table

__all__ = ["CameraConfig", "SceneConfig", "default_cameras", "scene_config_from_table"]

_CAMERA_KEYS = (
    "azimuth_deg",
    "elevation_deg",
    "distance_mm",
    "roll_deg",
    "fovy_deg",
    "width",
    "height",
    "k1",
    "blur_sigma_px",
    "noise_sigma",
)
_SCENE_KEYS = (
    "hole_mm",
    "start_mm",
    "task_origin_mm",
    "lookat_mm",
    "hole_radius_mm",
    "peg_radius_mm",
    "hole_depth_mm",
    "contact_force_n",
    "cameras",
)


@dataclass(frozen=True)
class CameraConfig:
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

    azimuth_deg: float
    elevation_deg: float
    distance_mm: float = 1500.0
    roll_deg: float = 0.0
    fovy_deg: float = 18.0
    width: int = 640
    height: int = 480
    k1: float = 0.0
    blur_sigma_px: float = 0.0
    noise_sigma: float = 2.0


def default_cameras() -> tuple[CameraConfig, ...]:
    """Three arbitrary views about 1.5 m away; one distorted, one blurred (paper Fig. 6)."""
    return (
        CameraConfig(azimuth_deg=-35.0, elevation_deg=35.0, distance_mm=1500.0, roll_deg=4.0),
        CameraConfig(azimuth_deg=55.0, elevation_deg=42.0, distance_mm=1450.0, k1=0.25),
        CameraConfig(azimuth_deg=-110.0, elevation_deg=50.0, distance_mm=1550.0, blur_sigma_px=1.5),
    )


@dataclass(frozen=True)
class SceneConfig:
    """The physical scene. Positions in the task frame (z down), mm.

    Attributes:
        hole_mm: (3,) centre of the hole's opening (top face of the cube).
        start_mm: (3,) start position of the tool point (centre of the peg's ball tip).
        task_origin_mm: (3,) task-frame origin in DH frame 0 (z up), mm.
        lookat_mm: (3,) point the cameras look at.
        hole_radius_mm: radius of the hole (in-radius of its 16-sided wall).
        peg_radius_mm: radius of the peg; the radial clearance is the difference.
        hole_depth_mm: depth of the hole.
        contact_force_n: the guarded move stops when the peg's contact force exceeds it, N.
        cameras: 2 to 6 cameras.
    """

    hole_mm: tuple[float, float, float] = (-30.0, 340.0, 163.0)
    start_mm: tuple[float, float, float] = (150.0, 250.0, 0.0)
    task_origin_mm: tuple[float, float, float] = (450.0, 0.0, -150.0)
    lookat_mm: tuple[float, float, float] = (60.0, 295.0, 90.0)
    hole_radius_mm: float = 8.0
    peg_radius_mm: float = 6.5
    hole_depth_mm: float = 40.0
    contact_force_n: float = 10.0
    cameras: tuple[CameraConfig, ...] = field(default_factory=default_cameras)

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)


def _camera_from_table(t: Table) -> CameraConfig:
    return CameraConfig(
        azimuth_deg=t.number("azimuth_deg", 0.0, -360.0, 360.0),
        elevation_deg=t.number("elevation_deg", 35.0, 5.0, 85.0),
        distance_mm=t.number("distance_mm", 1500.0, 600.0, 4000.0),
        roll_deg=t.number("roll_deg", 0.0, -180.0, 180.0),
        fovy_deg=t.number("fovy_deg", 18.0, 5.0, 90.0),
        width=t.integer("width", 640, 64, 2048),
        height=t.integer("height", 480, 64, 2048),
        k1=t.number("k1", 0.0, -0.5, 0.5),
        blur_sigma_px=t.number("blur_sigma_px", 0.0, 0.0, 5.0),
        noise_sigma=t.number("noise_sigma", 2.0, 0.0, 30.0),
    )


def scene_config_from_table(t: Table) -> SceneConfig:
    """Build a SceneConfig from the `[scene]` table, refusing unknown keys and bad values.

    Raises:
        ConfigError: naming the key, the value and what is allowed.
    """
    t = Table(t.name, t.data, _SCENE_KEYS)
    base = SceneConfig()
    cams = t.tables("cameras", _CAMERA_KEYS, 2, 6)
    cfg = SceneConfig(
        hole_mm=t.vector("hole_mm", base.hole_mm, -1000.0, 1000.0),
        start_mm=t.vector("start_mm", base.start_mm, -1000.0, 1000.0),
        task_origin_mm=t.vector("task_origin_mm", base.task_origin_mm, -1000.0, 1000.0),
        lookat_mm=t.vector("lookat_mm", base.lookat_mm, -1000.0, 1000.0),
        hole_radius_mm=t.number("hole_radius_mm", base.hole_radius_mm, 3.0, 20.0),
        peg_radius_mm=t.number("peg_radius_mm", base.peg_radius_mm, 2.0, 19.0),
        hole_depth_mm=t.number("hole_depth_mm", base.hole_depth_mm, 10.0, 50.0),
        contact_force_n=t.number("contact_force_n", base.contact_force_n, 0.5, 200.0),
        cameras=tuple(_camera_from_table(c) for c in cams) if cams else base.cameras,
    )
    if cfg.peg_radius_mm >= cfg.hole_radius_mm:
        raise ConfigError(
            t.key("peg_radius_mm"),
            cfg.peg_radius_mm,
            f"less than hole_radius_mm = {cfg.hole_radius_mm:g} (the peg must fit)",
        )
    return cfg
