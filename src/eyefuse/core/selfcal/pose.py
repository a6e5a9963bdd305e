"""The target's pose from self-calibrated cameras, and goal images of the tool's marks.

The calibrated perspective correction of the keyed scene (issue 11, docs/orientation.md).
The robot knows where each of the tool's track points was in every frame (its encoders
give the tool point p_t and the orientation R_t; the mark's layout r_k is the tool's
design: X_tk = p_t + R_t r_k, base frame, mm), so every frame of the servo so far is a
calibration set for every camera, spread by the test moves and the test turns:

1. each camera is self-calibrated from those points (`calibrate_from_poses`: P and radial
   k about the image's centre, in the robot's frame);
2. the target's track points are triangulated (`triangulate`: every calibrated camera
   that saw them, the distortion inverted by the model, refined on the reprojection
   error);
3. the target's frame is the rigid fit of its layout to them (`fit_frame`: scipy
   `Rotation.align_vectors` on the centred points), `target_pose` does 2 and 3;
4. `goal_images`: each camera's model projects the tool's marks at a pose the caller
   chooses (a tool point p and the target's frame R_g: p + R_g r_k), with its distortion.

A servo then brings the tracked tool points onto those goal images, so the lens and the
perspective of the goal offset are in the cameras' models, where the measured secant of
`core.orientation.offset` is a pinhole's extrapolation of the trackers' images. The goal
lies where the tool has been (the first stages brought it there): the models interpolate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ...errors import MeasurementError
from .calibrate import Calibration, CalibrationSettings, calibrate
from .camera import CameraModel

__all__ = [
    "MAX_RIGID_RMS_MM",
    "TargetPose",
    "calibrate_from_poses",
    "fit_frame",
    "goal_images",
    "mark_points_mm",
    "noise_rms_mm",
    "target_pose",
    "triangulate",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

MAX_RIGID_RMS_MM = 3.0
"""The rigid fit of the target's layout to its triangulated points is refused beyond this
rms, mm (a mistracked or mistriangulated point; the scene's fits are 0.2-0.6 mm)."""


def mark_points_mm(
    positions_mm: FloatArray, rotations: FloatArray, layout_mm: FloatArray
) -> FloatArray:
    """(T, K, 3) the track points p_t + R_t r_k, base frame, mm.

    Args:
        positions_mm: (T, 3) the tool point as the robot reports it, mm.
        rotations: (T, 3, 3) the tool's orientation (tool to base) as the robot reports it.
        layout_mm: (K, 3) the track points in the tool's frame, mm.

    Raises:
        MeasurementError: shapes that do not match.
    """
    p, R = np.asarray(positions_mm, float), np.asarray(rotations, float)
    r = np.asarray(layout_mm, float)
    if (
        p.ndim != 2
        or p.shape[1] != 3
        or R.shape != (len(p), 3, 3)
        or r.ndim != 2
        or r.shape[1] != 3
    ):
        raise MeasurementError(
            f"positions {p.shape}, rotations {R.shape}, layout {r.shape}: expected (T, 3), "
            "(T, 3, 3) and (K, 3)"
        )
    return np.asarray(p[:, None, :] + np.einsum("tij,kj->tki", R, r))


def calibrate_from_poses(
    points_mm: FloatArray,
    tool_px: FloatArray,
    valid: BoolArray,
    settings: CalibrationSettings | None = None,
    centres_px: FloatArray | None = None,
) -> list[Calibration]:
    """Each camera calibrated from the track points at the robot's known poses.

    Args:
        points_mm: (T, K, 3) the points' positions (`mark_points_mm`), mm.
        tool_px: (T, J, K, 2) their recorded images, px.
        valid: (T, J, K) where camera j saw point k in frame t.
        settings: `calibrate`'s tests (None: the defaults).
        centres_px: (J, 2) each camera's distortion centre, px (the image's centre, where
            the lens's axis is); None: the DLT's principal point. Known, it is worth
            having: with the DLT's centre the goal images of three saved scene runs were
            0.1-0.5 px off with true pixels, with the image's 0.03-0.1 px.

    Returns:
        J `Calibration`s (each says whether it is `determined`).

    Raises:
        MeasurementError: shapes that do not match.
    """
    X, px, ok = np.asarray(points_mm, float), np.asarray(tool_px, float), np.asarray(valid, bool)
    if ok.ndim != 3:
        raise MeasurementError(f"valid has shape {ok.shape}; expected (T, J, K)")
    T, J, K = ok.shape
    if X.shape != (T, K, 3) or px.shape != (T, J, K, 2):
        raise MeasurementError(
            f"points {X.shape}, pixels {px.shape}, valid {ok.shape}: expected (T, K, 3), "
            "(T, J, K, 2), (T, J, K)"
        )
    centres = None if centres_px is None else np.asarray(centres_px, float)
    if centres is not None and centres.shape != (J, 2):
        raise MeasurementError(f"centres_px has shape {centres.shape}; expected ({J}, 2) px")
    flat = X.reshape(-1, 3)
    return [
        calibrate(
            flat,
            px[:, j].reshape(-1, 2),
            ok[:, j].reshape(-1),
            settings=settings,
            centre_px=None if centres is None else centres[j],
        )
        for j in range(J)
    ]


def triangulate(
    models: Sequence[CameraModel | None], px: FloatArray, seen: BoolArray
) -> FloatArray:
    """(3,) the point whose recorded images are `px` (J, 2) in the cameras where `seen`
    (J,) and a model is given; NaN where fewer than two are (or the point would lie behind
    one). Linear (DLT on the undistorted pixels, rows normalised) then least squares on
    the recorded pixels."""
    use = [
        j
        for j, m in enumerate(models)
        if m is not None and bool(seen[j]) and np.all(np.isfinite(px[j]))
    ]
    cams = [m for j, m in enumerate(models) if j in use and m is not None]
    rows = []
    for j, m in zip(use, cams, strict=True):
        u, v = m.undistort(px[j])
        if np.isfinite(u) and np.isfinite(v):
            for r in (u * m.P[2] - m.P[0], v * m.P[2] - m.P[1]):
                rows.append(r / np.linalg.norm(r[:3]))
    if len(rows) < 4:
        return np.full(3, np.nan)
    h = np.linalg.svd(np.array(rows))[2][-1]
    if not abs(h[3]) > 1e-12:
        return np.full(3, np.nan)
    target = np.stack([px[j] for j in use]).ravel()

    def residual(X: FloatArray) -> FloatArray:
        return np.concatenate([m.project(X) for m in cams]) - target

    from scipy.optimize import least_squares  # on use: scipy.optimize costs 0.3 s to import

    X = np.asarray(least_squares(residual, h[:3] / h[3], method="lm", xtol=1e-10).x, float)
    in_front = all(float(m.depth(X)) > 0 for m in cams)
    return X if in_front and np.all(np.isfinite(X)) else np.full(3, np.nan)


def fit_frame(points_mm: FloatArray, layout_mm: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """The rigid motion that puts the layout on the points.

    Args:
        points_mm: (K, 3) the measured points, mm.
        layout_mm: (K, 3) the same points in their own frame, mm (K >= 3, not collinear).

    Returns:
        The origin (3,) and the frame R (3, 3), points ≈ origin + R layout, and the fit's
        rms, mm.

    Raises:
        MeasurementError: shapes that differ, fewer than three points, non-finite values,
            or a collinear layout (it fixes no turn about its line).
    """
    from scipy.spatial.transform import Rotation

    a, b = np.asarray(points_mm, float), np.asarray(layout_mm, float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(a) < 3:
        raise MeasurementError(
            f"points {a.shape} and layout {b.shape}: expected the same (K, 3), K >= 3"
        )
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise MeasurementError("fit_frame: non-finite points; triangulate them first")
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    s = np.linalg.svd(b - cb, compute_uv=False)
    if not s[1] > 1e-6 * max(s[0], 1e-300):
        raise MeasurementError(f"the layout is collinear (singular values {s.round(6).tolist()})")
    rotation, _ = Rotation.align_vectors(a - ca, b - cb)
    R = np.asarray(rotation.as_matrix(), float)
    origin = ca - R @ cb
    rms = float(np.sqrt(np.mean(np.sum((origin + b @ R.T - a) ** 2, axis=1))))
    return origin, R, rms


def noise_rms_mm(
    models: Sequence[CameraModel | None],
    noise_px: Sequence[float],
    points_mm: FloatArray,
    seen: BoolArray,
) -> float:
    """The rigid fit's rms the pixel noise alone would leave, mm: σ_X, the triangulated
    points' per-coordinate standard deviation (each point's covariance (Σ_j J_jᵀ J_j /
    σ_j²)⁻¹, J_j the model's projection Jacobian there, σ_j the camera's `noise_px`;
    trace / 3, averaged over the points), times √((3K − 6) / K), the share of the
    3K coordinates a rigid fit of K points leaves in its residual.

    Args:
        models: J cameras' models (None: not calibrated, not used).
        noise_px: J cameras' pixel noise σ_j, px (the calibrations' residual scale).
        points_mm: (K, 3) the triangulated points, mm.
        seen: (J, K) where each camera saw each point.
    """
    X = np.asarray(points_mm, float)
    K = len(X)
    variances = []
    h = 1e-3  # mm: the Jacobian by central differences
    for k in range(K):
        info = np.zeros((3, 3))
        for j, m in enumerate(models):
            if m is None or not bool(seen[j, k]):
                continue
            jac = np.stack(
                [(m.project(X[k] + h * e) - m.project(X[k] - h * e)) / (2 * h) for e in np.eye(3)],
                axis=1,
            )
            info += jac.T @ jac / float(noise_px[j]) ** 2
        variances.append(float(np.trace(np.linalg.pinv(info))) / 3)
    return float(np.sqrt(np.mean(variances) * max(3 * K - 6, 0) / K))


@dataclass(frozen=True)
class TargetPose:
    """The target's pose as the self-calibrated cameras see it (`target_pose`).

    Attributes:
        points_mm: (K, 3) its triangulated track points, base frame, mm.
        origin_mm: (3,) its frame's origin (point 0's place in the layout), mm.
        rotation: (3, 3) its frame (target to base).
        rigid_rms_mm: the rigid fit's rms, mm.
        models: each camera's model, None where the camera did not calibrate.
        noise_rms_mm: the rms the fit would have from the calibrations' pixel noise
            alone (`noise_rms_mm`), mm.
    """

    points_mm: FloatArray
    origin_mm: FloatArray
    rotation: FloatArray
    rigid_rms_mm: float
    models: tuple[CameraModel | None, ...]
    noise_rms_mm: float = float("nan")


def target_pose(
    calibrations: Sequence[Calibration],
    target_px: FloatArray,
    target_seen: BoolArray,
    layout_mm: FloatArray,
) -> TargetPose:
    """The target's pose (the module docstring, steps 2-3).

    Args:
        calibrations: J cameras' calibrations (only the `determined` ones are used).
        target_px: (J, K, 2) the target's track points, px (e.g. a median over frames).
        target_seen: (J, K) where they were seen.
        layout_mm: (K, 3) the target's track points in its own frame, mm.

    Raises:
        MeasurementError: shapes that do not match; fewer than two cameras calibrated; a
            target point not seen by two calibrated cameras; a rigid fit worse than
            `MAX_RIGID_RMS_MM` (a mistracked point). Each message says which.
    """
    seen = np.asarray(target_seen, bool)
    px = np.asarray(target_px, float)
    layout = np.asarray(layout_mm, float)
    if seen.ndim != 2 or px.shape != (*seen.shape, 2) or len(calibrations) != seen.shape[0]:
        raise MeasurementError(
            f"{len(calibrations)} calibrations, target_px {px.shape}, target_seen "
            f"{seen.shape}: expected J, (J, K, 2), (J, K)"
        )
    if layout.shape != (seen.shape[1], 3):
        raise MeasurementError(f"layout has shape {layout.shape}; expected ({seen.shape[1]}, 3)")
    models = tuple(c.model if c.determined else None for c in calibrations)
    n = sum(m is not None for m in models)
    if n < 2:
        reasons = "; ".join(f"camera {j}: {c.reason}" for j, c in enumerate(calibrations))
        raise MeasurementError(f"{n} calibrated cameras, need 2 ({reasons})")
    points = np.stack([triangulate(models, px[:, k], seen[:, k]) for k in range(seen.shape[1])])
    missing = np.flatnonzero(~np.all(np.isfinite(points), axis=1)).tolist()
    if missing:
        raise MeasurementError(
            f"target points {missing} not triangulated (seen by fewer than two calibrated "
            "cameras, or behind one)"
        )
    origin, R, rms = fit_frame(points, layout)
    if not rms <= MAX_RIGID_RMS_MM:
        raise MeasurementError(
            f"the target's triangulated points fit its layout to {rms:.3g} mm rms "
            f"(> {MAX_RIGID_RMS_MM} mm): a point is mistracked"
        )
    noise = [c.noise_px for c in calibrations]
    return TargetPose(points, origin, R, rms, models, noise_rms_mm(models, noise, points, seen))


def goal_images(
    models: Sequence[CameraModel | None],
    tool_point_mm: FloatArray,
    rotation: FloatArray,
    layout_mm: FloatArray,
) -> tuple[FloatArray, BoolArray]:
    """Where each camera would see the tool's marks with the tool point at
    `tool_point_mm` (3,) and the tool's frame `rotation` (3, 3): p + R r_k, projected by
    each model with its distortion.

    Returns:
        (J, K, 2) px and (J, K) where known (a model, the point in front of it).
    """
    p, R = np.asarray(tool_point_mm, float), np.asarray(rotation, float)
    r = np.asarray(layout_mm, float)
    if p.shape != (3,) or R.shape != (3, 3) or r.ndim != 2 or r.shape[1] != 3:
        raise MeasurementError(
            f"tool point {p.shape}, rotation {R.shape}, layout {r.shape}: expected (3,), "
            "(3, 3), (K, 3)"
        )
    X = p + r @ R.T
    px = np.full((len(models), len(r), 2), np.nan)
    ok = np.zeros((len(models), len(r)), dtype=bool)
    for j, m in enumerate(models):
        if m is not None:
            px[j] = m.project(X)
            ok[j] = (m.depth(X) > 0) & np.all(np.isfinite(px[j]), axis=1)
    return px, ok
