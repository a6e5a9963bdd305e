"""The scene's cameras: offscreen rendering, lens distortion, blur and sensor noise.

Pixel coordinates follow OpenCV: (u, v) with u to the right, v down, the centre of the
top-left pixel at (0, 0). The true projection (`project`) exists for evaluation and tests
only; the controller never sees it.

Radial distortion model: the distorted image shows at pixel p_d the scene the ideal
pinhole camera sees at p_u = c + (p_d - c)(1 + k1 r_d^2), r_d = |p_d - c| / half-diagonal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from .config import CameraConfig
from .mjcf import HIDDEN_GROUP

__all__ = ["CameraRig", "TrueCamera", "camera_noise"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


def camera_noise(seed: int, j: int) -> np.random.Generator:
    """Camera j's image-noise generator in a rig seeded `seed`.

    The same as `np.random.default_rng(seed).spawn(J)[j]`, the generator `SceneWorld`
    gives camera j: so a camera node rendering camera j (`eyefuse node camera --source
    scene --index j --seed seed`) draws the noise the in-process scene would.
    """
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(j,)))


@dataclass(frozen=True)
class TrueCamera:
    """A scene camera's exact model (evaluation, tests, and the `true` camera source).

    The interface of a self-calibrated `core.selfcal.CameraModel` (what epipolar transfer
    uses): `P` maps task-frame points relative to the start position (mm) to undistorted
    pixels; the lens is the scene's own model (module docstring), so `undistort` is
    closed-form and `project` inverts it by Newton's method.

    Attributes:
        P: (3, 4) projection, px per mm.
        k1: the scene's radial distortion coefficient.
        c: (2,) distortion centre, px.
        half_diag: the radius normalising r, px.
    """

    P: FloatArray
    k1: float
    c: FloatArray
    half_diag: float

    def undistort(self, px: FloatArray) -> FloatArray:
        """(..., 2) observed pixels -> undistorted (pinhole) pixels."""
        d = np.asarray(px, dtype=float) - self.c
        r2 = np.sum(d * d, axis=-1, keepdims=True) / self.half_diag**2
        out: FloatArray = self.c + d * (1.0 + self.k1 * r2)
        return out

    def project(self, X: FloatArray) -> FloatArray:
        """(..., 3) points (task frame relative to the start, mm) -> (..., 2) observed px."""
        X = np.asarray(X, dtype=float)
        h = X @ self.P[:, :3].T + self.P[:, 3]
        return self.distort(h[..., :2] / h[..., 2:3])

    def distort(self, ideal: FloatArray) -> FloatArray:
        """(..., 2) undistorted pixels -> observed pixels."""
        ideal = np.asarray(ideal, dtype=float)
        if self.k1 == 0.0:
            return ideal
        d = ideal - self.c
        r_u = np.sqrt(np.sum(d * d, axis=-1)) / self.half_diag
        r_d = r_u.copy()
        for _ in range(20):  # Newton on r_d (1 + k1 r_d^2) = r_u
            r_d -= (r_d * (1 + self.k1 * r_d**2) - r_u) / (1 + 3 * self.k1 * r_d**2)
        ratio = np.divide(r_d, r_u, out=np.ones_like(r_u), where=r_u > 0)
        out: FloatArray = self.c + d * ratio[..., None]
        return out


class CameraRig:
    """Renders the J scene cameras and degrades their images like real lenses and sensors.

    Use as a context manager (it owns OpenGL renderers).

    Args:
        mujoco: the imported mujoco module.
        model: compiled scene model with cameras cam0..cam{J-1}.
        cameras: (J,) their configurations (resolution, distortion, blur, noise).
    """

    def __init__(self, mujoco: Any, model: Any, cameras: tuple[CameraConfig, ...]) -> None:
        self._mj, self._cv2 = mujoco, import_cv2()
        self.model, self.cameras = model, cameras
        self._renderers: dict[tuple[int, int], Any] = {}
        for cam in cameras:
            key = (cam.height, cam.width)
            if key not in self._renderers:
                self._renderers[key] = mujoco.Renderer(model, cam.height, cam.width)
        self._option = mujoco.MjvOption()
        self._option.geomgroup[HIDDEN_GROUP] = 0
        self._maps = [self._distortion_map(c) for c in cameras]
        self._pose = mujoco.MjData(model)  # the scene posed at given joints (render_at)

    def __enter__(self) -> CameraRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Release the renderers."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()

    @property
    def n_cameras(self) -> int:
        return len(self.cameras)

    def _distortion_map(self, cam: CameraConfig) -> tuple[Any, Any] | None:
        if cam.k1 == 0.0:
            return None
        h, w = cam.height, cam.width
        c = np.array([(w - 1) / 2, (h - 1) / 2])
        half_diag = np.hypot(w / 2, h / 2)
        v, u = np.mgrid[0:h, 0:w].astype(np.float32)
        du, dv = u - c[0], v - c[1]
        scale = 1.0 + cam.k1 * (du * du + dv * dv) / half_diag**2
        return (c[0] + du * scale).astype(np.float32), (c[1] + dv * scale).astype(np.float32)

    def render(self, data: Any, j: int, rng: np.random.Generator) -> Image:
        """One image of camera j: (H, W, 3) uint8 RGB, distorted, blurred, with noise.

        Args:
            data: the MjData to render.
            j: camera index.
            rng: source of the sensor noise.
        """
        return self.degrade(self.render_raw(data, j), j, rng)

    def render_at(self, qpos: FloatArray, j: int, rng: np.random.Generator) -> Image:
        """Camera j's image (as `render`) of the scene with the joints at `qpos`.

        The image depends on the joint positions alone (forward kinematics, no
        dynamics): `SceneWorld` renders its arm's `qpos` so, and a camera node the joints
        the robot node reports, so both see the same images.

        Args:
            qpos: (nq,) joint positions, rad.
            j: camera index.
            rng: source of the sensor noise.
        """
        pose = self._pose
        pose.qpos[:] = qpos
        self._mj.mj_kinematics(self.model, pose)
        self._mj.mj_camlight(self.model, pose)
        return self.render(pose, j, rng)

    def render_raw(self, data: Any, j: int) -> Image:
        """(H, W, 3) uint8 RGB ideal pinhole image of camera j, straight from MuJoCo."""
        cam = self.cameras[j]
        renderer = self._renderers[(cam.height, cam.width)]
        renderer.update_scene(data, camera=f"cam{j}", scene_option=self._option)
        image: Image = renderer.render()
        return image

    def degrade(self, image: Image, j: int, rng: np.random.Generator) -> Image:
        """Camera j's lens distortion, blur and sensor noise applied to an ideal image."""
        cam, cv2 = self.cameras[j], self._cv2
        maps = self._maps[j]
        if maps is not None:
            image = cv2.remap(image, maps[0], maps[1], cv2.INTER_LINEAR)
        if cam.blur_sigma_px > 0:
            image = cv2.GaussianBlur(image, (0, 0), cam.blur_sigma_px)
        if cam.noise_sigma > 0:
            noise = rng.standard_normal((cam.height, cam.width, 1), dtype=np.float32)
            noisy = image.astype(np.float32) + cam.noise_sigma * noise
            image = np.clip(noisy, 0, 255).astype(np.uint8)
        return image

    def true_camera(
        self, data: Any, j: int, task_origin_mm: FloatArray, start_mm: FloatArray
    ) -> TrueCamera:
        """Camera j's exact model on task-frame points relative to `start_mm` (mm).

        Args:
            data: MjData whose camera poses are current.
            j: camera index.
            task_origin_mm: (3,) the task frame's origin in the world frame, mm.
            start_mm: (3,) the task-frame point the model's coordinates start from, mm.
        """
        from .frames import R_TASK

        cam = self.cameras[j]
        rot = data.cam_xmat[j].reshape(3, 3)
        f = (cam.height / 2) / np.tan(np.deg2rad(self.model.cam_fovy[j]) / 2)
        K = np.array([[f, 0, cam.width / 2 - 0.5], [0, -f, cam.height / 2 - 0.5], [0, 0, 1]])
        M = np.stack([rot[:, 0], rot[:, 1], -rot[:, 2]])  # world -> (x, y, depth)
        origin_w = (np.asarray(task_origin_mm) + R_TASK @ np.asarray(start_mm)) / 1000.0
        P = K @ np.hstack([M @ R_TASK / 1000.0, (M @ (origin_w - data.cam_xpos[j]))[:, None]])
        c = np.array([(cam.width - 1) / 2, (cam.height - 1) / 2])
        return TrueCamera(P, cam.k1, c, float(np.hypot(cam.width / 2, cam.height / 2)))

    def project(self, data: Any, j: int, points_w: FloatArray) -> FloatArray:
        """True image (u, v) of world points in camera j, px (evaluation and tests only).

        Args:
            data: MjData whose camera poses are current (after mj_forward/kinematics).
            j: camera index.
            points_w: (N, 3) world points, m.

        Returns:
            (N, 2) pixel coordinates, including the camera's lens distortion.
        """
        cam = self.cameras[j]
        rot = data.cam_xmat[j].reshape(3, 3)
        pc = (np.atleast_2d(points_w) - data.cam_xpos[j]) @ rot
        f = (cam.height / 2) / np.tan(np.deg2rad(self.model.cam_fovy[j]) / 2)
        depth = -pc[:, 2]
        u = cam.width / 2 + f * pc[:, 0] / depth - 0.5
        v = cam.height / 2 - f * pc[:, 1] / depth - 0.5
        px = np.stack([u, v], axis=1)
        if cam.k1 == 0.0:
            return px
        c = np.array([(cam.width - 1) / 2, (cam.height - 1) / 2])
        half_diag = np.hypot(cam.width / 2, cam.height / 2)
        r_u = np.linalg.norm(px - c, axis=1) / half_diag
        r_d = r_u.copy()
        for _ in range(20):  # Newton on r_d (1 + k1 r_d^2) = r_u
            r_d -= (r_d * (1 + cam.k1 * r_d**2) - r_u) / (1 + 3 * cam.k1 * r_d**2)
        ratio = np.divide(r_d, r_u, out=np.ones_like(r_u), where=r_u > 0)
        out: FloatArray = c + (px - c) * ratio[:, None]
        return out
