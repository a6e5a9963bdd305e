"""The true camera of a simulated world: a pinhole with optional radial distortion.

Only worlds and evaluation code use it; the controller never sees one.

Frames: the camera looks along its +z axis, image u to the right (camera +x), v down
(camera +y). `rotation` maps world to camera coordinates: p_c = rotation @ (p_w - centre).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError

__all__ = ["ParallelCamera", "PinholeCamera", "look_at"]

FloatArray = NDArray[np.float64]


def look_at(
    centre_mm: FloatArray,
    target_mm: FloatArray,
    up: tuple[float, float, float] | FloatArray = (0.0, 0.0, 1.0),
) -> FloatArray:
    """World-to-camera rotation for a camera at `centre_mm` looking at `target_mm`.

    `up` (world) appears upwards in the image (towards -v); it must not be parallel to
    the viewing direction.

    Returns:
        (3, 3) rotation whose rows are the camera's x, y, z axes in world coordinates.
    """
    forward = np.asarray(target_mm, float) - np.asarray(centre_mm, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, float))
    if np.linalg.norm(right) < 1e-9:
        raise ConfigError("camera.up", list(up), "a direction not parallel to the view axis")
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


@dataclass(frozen=True)
class PinholeCamera:
    """A true pinhole camera.

    Attributes:
        rotation: (3, 3) world-to-camera rotation.
        centre_mm: (3,) optical centre in the world (robot base) frame, mm.
        focal_mm: focal length f, mm.
        px_per_mm: sensor pixel density, px/mm (the paper: f = 20 mm, 70 px/mm).
        principal_px: (u0, v0), px.
        k1: radial distortion coefficient on normalised coordinates (0 = none).
        resolution: (width, height) px; points outside are not seen.
    """

    rotation: FloatArray
    centre_mm: FloatArray
    focal_mm: float = 20.0
    px_per_mm: float = 70.0
    principal_px: tuple[float, float] = (320.0, 240.0)
    k1: float = 0.0
    resolution: tuple[int, int] | None = None

    def __post_init__(self) -> None:
        R = np.asarray(self.rotation, float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
            raise ConfigError("camera.rotation", R.tolist(), "a 3x3 rotation matrix")
        if not self.focal_mm > 0 or not self.px_per_mm > 0:
            raise ConfigError(
                "camera.focal_mm/px_per_mm", (self.focal_mm, self.px_per_mm), "both > 0"
            )

    @property
    def focal_px(self) -> float:
        return self.focal_mm * self.px_per_mm

    def to_camera(self, points_mm: FloatArray) -> FloatArray:
        """(..., 3) world points -> camera coordinates, mm."""
        return (np.asarray(points_mm) - self.centre_mm) @ np.asarray(self.rotation).T

    def project(self, points_mm: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Project world points.

        Args:
            points_mm: (..., 3) world points, mm.

        Returns:
            (..., 2) image points, px, and (...,) whether each is in front of the camera
            and inside the image.
        """
        pc = self.to_camera(points_mm)
        depth = pc[..., 2]
        in_front = depth > 1e-6
        safe = depth if in_front.all() else np.where(in_front, depth, 1.0)
        xn = pc[..., :2] / safe[..., None]
        if self.k1:
            xn = xn * (1.0 + self.k1 * np.sum(xn**2, axis=-1, keepdims=True))
        px = self.focal_px * xn + np.asarray(self.principal_px)
        seen = in_front
        if self.resolution is not None:
            w, h = self.resolution
            u, v = px[..., 0], px[..., 1]
            seen = seen & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        return px, seen

    @property
    def intrinsics(self) -> FloatArray:
        """(3, 3) K = [[f, 0, u0], [0, f, v0], [0, 0, 1]], px: zero skew, unit aspect (one
        f in px for both axes), the principal point `principal_px`."""
        return np.array(
            [
                [self.focal_px, 0.0, self.principal_px[0]],
                [0.0, self.focal_px, self.principal_px[1]],
                [0.0, 0.0, 1.0],
            ]
        )

    @property
    def projection_matrix(self) -> FloatArray:
        """(3, 4) P = K [R | −R c], px: the distortion-free pinhole as one matrix
        (u = P_1·X̃ / P_3·X̃, v = P_2·X̃ / P_3·X̃); with k1 ≠ 0 it is the undistorted part."""
        R = np.asarray(self.rotation, float)
        extrinsic = np.hstack([R, -(R @ np.asarray(self.centre_mm))[:, None]])
        return np.asarray(self.intrinsics @ extrinsic)

    def affine_at(self, point_mm: FloatArray) -> FloatArray:
        """The true local image Jacobian ∂f/∂m at a point, (2, 3) px/mm (no distortion).

        The parallel-projection R^j of eq. (2) that best matches this camera near
        `point_mm`; evaluation and tests use it, never the controller.
        """
        pc = self.to_camera(point_mm)
        x, y, zc = pc
        J = self.focal_px / zc * np.array([[1.0, 0.0, -x / zc], [0.0, 1.0, -y / zc]])
        return J @ np.asarray(self.rotation)


@dataclass(frozen=True)
class ParallelCamera:
    """A true parallel-projection camera, eq. (2): f = R m + t, exactly the paper's model.

    With these cameras the fusion equation holds exactly, so a noise-free servo must
    converge to the target exactly (a test of the method, not a model of a lens).

    Attributes:
        R: (2, 3) px/mm.
        t: (2,) px.
    """

    R: FloatArray
    t: FloatArray = field(default_factory=lambda: np.zeros(2))

    def project(self, points_mm: FloatArray) -> tuple[FloatArray, NDArray[np.bool_]]:
        """(..., 3) world points -> (..., 2) px, all seen."""
        px = np.asarray(points_mm) @ np.asarray(self.R).T + np.asarray(self.t)
        return px, np.ones(px.shape[:-1], dtype=bool)
