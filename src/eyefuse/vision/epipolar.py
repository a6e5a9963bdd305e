"""Epipolar transfer: a point marked in ONE view found in the others along its epipolar line.

The user marks the target in one camera (in the scene: the detector finds it there). With
camera models (`Camera`: a 3x4 projection P on undistorted pixels, and the lens'
`undistort`), every other camera k has the epipolar line l_k = F_k x of the marked point:
the target's image in k lies on it. Each view k is searched along that line only:

1. the band of +-`band_px` around l_k is resampled into a straight strip (`cv2.remap`
   through the inverse of k's lens distortion), so the line is the strip's middle row;
2. a patch around the marked point (in the mark's colour feature channel, smoothed) is
   warped by a grid of affine maps (rotation, scale, anisotropy; the marked view's
   epipolar direction turned onto the strip's) and matched with normalised correlation
   (``cv2.matchTemplate``), coarse grid first, then a finer one around the best;
3. the best peak (sub-pixel, parabola) is the match; it is *refused*, never guessed,
   when its score is low, its contrast is off, a second peak of nearly the same score
   lies elsewhere on the line, or it sits on the band's edge (off the line);
4. a third view confirms: the point triangulated from the marked view and view k
   (``cv2.triangulatePoints``) must project into every other found view m within
   `confirm_px` of m's match; a pair of views that disagree is refused (with three views
   nobody can say which of the two is wrong).

Only the warp grid and the strip are hand-written; matching, remapping and triangulation
are OpenCV's. No camera geometry constant is in here: the band and the tolerances are in
pixels of the views, the warp grid in relative scale and angle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from ..errors import ConfigError
from .features import MarkColour
from .template import subpixel_peak

__all__ = ["Camera", "EpipolarConfig", "Transfer", "distort", "epipolar_line", "transfer"]

FloatArray = NDArray[np.float64]
Image = NDArray[np.uint8]


class Camera(Protocol):
    """What epipolar transfer needs of a camera model (e.g. `core.selfcal.CameraModel`)."""

    @property
    def P(self) -> FloatArray:
        """(3, 4) projection of points (any metric frame the cameras share) to
        undistorted pixels."""
        ...

    def project(self, X: FloatArray) -> FloatArray:
        """(..., 3) points -> (..., 2) distorted (observed) pixels."""
        ...

    def undistort(self, px: FloatArray) -> FloatArray:
        """(..., 2) observed pixels -> (..., 2) undistorted pixels (those P projects to)."""
        ...


@dataclass(frozen=True)
class EpipolarConfig:
    """Parameters of the transfer (pixels of the searched views; angles in degrees).

    Attributes:
        band_px: half-width of the band searched around the epipolar line, px; covers
            the camera models' error at the target.
        min_score: lowest normalised correlation accepted as a match, in (0, 1].
        ambiguity: a second peak (farther than the mark's size from the best) scoring
            within this of the best makes the match ambiguous: refused.
        min_contrast: lowest ratio of a window's contrast to the warped template's (and
            of the template's to the window's), in (0, 1]; other windows are no match.
        confirm_px: largest disagreement with a third view's match, px; covers the
            models' error where the point is (self-calibrated from a survey several of
            its sizes away: one model up to 4.8 px off, two views' reprojections up to
            8 px apart, measured in the scene). A wrong match elsewhere on the line is off
            by about the mark's size (the scene's target: ~40 px) or more.
        smooth_px: Gaussian smoothing of patch and strip, px.
        angles_deg: coarse rotations of the patch relative to the epipolar directions.
        scales: coarse relative scales.
        anisotropies: coarse ratios of the two principal stretches (1 = none), each
            applied along 0, 45, 90 and 135 degrees.
    """

    band_px: float = 8.0
    min_score: float = 0.7
    ambiguity: float = 0.08
    min_contrast: float = 0.5
    confirm_px: float = 10.0
    smooth_px: float = 1.0
    angles_deg: tuple[float, ...] = (-30.0, -15.0, 0.0, 15.0, 30.0)
    scales: tuple[float, ...] = (0.8, 1.0, 1.25)
    anisotropies: tuple[float, ...] = (1.0, 0.75, 0.56)

    def __post_init__(self) -> None:
        checks = (
            ("band_px", self.band_px > 0, "a number > 0 px"),
            ("min_score", 0 < self.min_score <= 1, "a number in (0, 1]"),
            ("ambiguity", 0 <= self.ambiguity < 1, "a number in [0, 1)"),
            ("min_contrast", 0 < self.min_contrast <= 1, "a number in (0, 1]"),
            ("confirm_px", self.confirm_px > 0, "a number > 0 px"),
            ("smooth_px", self.smooth_px >= 0, "a number >= 0 px"),
            ("scales", all(s > 0 for s in self.scales) and self.scales, "numbers > 0"),
            (
                "anisotropies",
                all(0 < a <= 1 for a in self.anisotropies) and self.anisotropies,
                "numbers in (0, 1]",
            ),
        )
        for key, ok, allowed in checks:
            if not ok:
                raise ConfigError(f"epipolar.{key}", getattr(self, key), allowed)


@dataclass(frozen=True)
class Transfer:
    """The marked point in one view.

    Attributes:
        camera: the view.
        px: (2,) found (u, v) in the view's observed pixels; NaN when refused.
        found: a match was accepted.
        score: its normalised correlation (NaN: not searched).
        line_px: distance of the match from the epipolar line, px (undistorted).
        second_score: the best score of any other peak on the line (NaN: none).
        scale: the matched warp's scale relative to the marked view.
        confirmed_by: the views whose matches agree with this one by reprojection.
        reason: why the match was refused (None: accepted).
    """

    camera: int
    px: FloatArray
    found: bool
    score: float = float("nan")
    line_px: float = float("nan")
    second_score: float = float("nan")
    scale: float = float("nan")
    confirmed_by: tuple[int, ...] = field(default=())
    reason: str | None = None


def distort(camera: Camera, ideal_px: FloatArray, iterations: int = 20) -> FloatArray:
    """Observed pixels whose undistorted image is `ideal_px`: the model's own `distort`
    where it has one, else a fixed-point inversion of its `undistort`.

    Args:
        camera: the model.
        ideal_px: (..., 2) undistorted pixels.
    """
    own = getattr(camera, "distort", None)
    if callable(own):
        out: FloatArray = np.asarray(own(ideal_px), dtype=float)
        return out
    target = np.asarray(ideal_px, dtype=float)
    p = target.copy()
    for _ in range(iterations):
        p = p + (target - camera.undistort(p))
    return p


def epipolar_line(marked: Camera, other: Camera, ideal_px: FloatArray) -> FloatArray:
    """(3,) line (a, b, c), a^2 + b^2 = 1, in `other`'s undistorted pixels on which the
    point seen at `ideal_px` (2,) (undistorted) in `marked` must lie.

    From the projections themselves: the images in `other` of the marked camera's centre
    (null space of its P) and of a point on the ray (P^+ x).
    """
    P0, P1 = np.asarray(marked.P, float), np.asarray(other.P, float)
    centre = np.linalg.svd(P0)[2][-1]
    x = np.array([ideal_px[0], ideal_px[1], 1.0])
    on_ray = np.linalg.pinv(P0) @ x
    line = np.cross(P1 @ centre, P1 @ on_ray)
    norm = float(np.hypot(line[0], line[1]))
    if not norm > 0 or not np.all(np.isfinite(line)):
        raise ValueError("the two cameras share a centre: no epipolar line")
    return line / norm


def _feature(image: Image, colour: MarkColour | None, sigma: float) -> NDArray[np.float32]:
    cv2 = import_cv2()
    feat = colour.feature(image) if colour is not None else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    out = feat.astype(np.float32)
    return out if sigma <= 0 else cv2.GaussianBlur(out, (0, 0), sigma)


def _warps(
    angles: Sequence[float], scales: Sequence[float], anisotropies: Sequence[float]
) -> list[tuple[FloatArray, float]]:
    """(2x2 linear map, its scale) for every grid point; both senses of the line."""
    out = []
    for flip in (0.0, 180.0):
        for ang in angles:
            rot = _rotation(ang + flip)
            for s in scales:
                for a in anisotropies:
                    for phi in (0.0,) if a == 1.0 else (0.0, 45.0, 90.0, 135.0):
                        r = _rotation(phi)
                        stretch = r @ np.diag([np.sqrt(a), 1 / np.sqrt(a)]) @ r.T
                        out.append((s * rot @ stretch, s))
    return out


def _rotation(deg: float) -> FloatArray:
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[c, -s], [s, c]])


class _Strip:
    """The band around a line of view k resampled straight: row `half` is the line."""

    def __init__(self, camera: Camera, line: FloatArray, shape: tuple[int, int], half: int):
        h, w = shape
        normal = line[:2]
        direction = np.array([-normal[1], normal[0]])
        foot = -line[2] * normal  # the line's point nearest the origin
        corners = np.array([[0, 0], [w - 1, 0], [0, h - 1], [w - 1, h - 1]], float)
        ideal_corners = camera.undistort(corners)
        along = (ideal_corners - foot) @ direction
        t0, t1 = float(along.min()) - half, float(along.max()) + half
        self.origin, self.direction, self.normal, self.half = foot, direction, normal, half
        self.t0 = t0
        length = int(np.ceil(t1 - t0)) + 1
        ts = t0 + np.arange(length)
        ns = np.arange(-half, half + 1, dtype=float)
        ideal = foot + ts[None, :, None] * direction + ns[:, None, None] * normal
        observed = distort(camera, ideal.reshape(-1, 2)).reshape(ideal.shape)
        self.map_u = observed[..., 0].astype(np.float32)
        self.map_v = observed[..., 1].astype(np.float32)
        inside = (observed[..., 0] >= 0) & (observed[..., 0] <= w - 1)
        self.inside = inside & (observed[..., 1] >= 0) & (observed[..., 1] <= h - 1)

    def sample(self, feature: NDArray[np.float32]) -> NDArray[np.float32]:
        cv2 = import_cv2()
        out: NDArray[np.float32] = cv2.remap(
            feature, self.map_u, self.map_v, cv2.INTER_LINEAR, borderValue=0.0
        )
        return out

    def ideal(self, col: float, row: float) -> FloatArray:
        """Undistorted pixel of strip position (column, row)."""
        return self.origin + (self.t0 + col) * self.direction + (row - self.half) * self.normal


def _template(patch: NDArray[np.float32], linear: FloatArray, side: int) -> NDArray[np.float32]:
    """`patch` (square, centre = the marked point) mapped by `linear` into side x side."""
    cv2 = import_cv2()
    c_in = (patch.shape[1] - 1) / 2
    c_out = (side - 1) / 2
    inv = np.linalg.inv(linear)
    m = np.hstack([inv, (np.array([c_in, c_in]) - inv @ [c_out, c_out])[:, None]])
    out: NDArray[np.float32] = cv2.warpAffine(
        patch, m, (side, side), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP, borderValue=0.0
    )
    return out


@dataclass
class _Best:
    score: float = -1.0
    col: float = 0.0
    row: float = 0.0
    linear: FloatArray = field(default_factory=lambda: np.eye(2))
    scale: float = 1.0
    profile: NDArray[np.float32] | None = None  # best score per strip column, all warps


def _search(
    strip_feat: NDArray[np.float32],
    inside: NDArray[np.bool_],
    patch: NDArray[np.float32],
    warps: list[tuple[FloatArray, float]],
    side: int,
    config: EpipolarConfig,
    best: _Best,
) -> _Best:
    cv2 = import_cv2()
    half = side // 2
    # each window's contrast (std), the shape of matchTemplate's output
    mean = cv2.boxFilter(
        strip_feat, -1, (side, side), normalize=True, borderType=cv2.BORDER_CONSTANT
    )
    sq = cv2.boxFilter(
        strip_feat * strip_feat, -1, (side, side), normalize=True, borderType=cv2.BORDER_CONSTANT
    )
    rows, cols = strip_feat.shape[0] - side + 1, strip_feat.shape[1] - side + 1
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))[half : half + rows, half : half + cols]
    valid = inside[half : half + rows, half : half + cols]
    for linear, scale in warps:
        tmpl = _template(patch, linear, side)
        t_std = float(tmpl.std())
        if t_std <= 1e-6 or strip_feat.shape[0] < side or strip_feat.shape[1] < side:
            continue
        scores = cv2.matchTemplate(strip_feat, tmpl, cv2.TM_CCOEFF_NORMED)
        np.nan_to_num(scores, copy=False, nan=-1.0, posinf=-1.0, neginf=-1.0)
        # the template's centre must fall on imaged pixels, and the window's contrast be
        # the template's within the factor (correlation alone is blind to amplitude)
        ratio = std / t_std
        keep = valid & (ratio >= config.min_contrast) & (ratio <= 1 / config.min_contrast)
        scores[~keep] = -1.0
        column_best = scores.max(axis=0)
        if best.profile is None or best.profile.shape != column_best.shape:
            best.profile = column_best.copy()
        else:
            np.maximum(best.profile, column_best, out=best.profile)
        _, top, _, (ix, iy) = cv2.minMaxLoc(scores)
        if top > best.score:
            sub = subpixel_peak(scores, iy, ix)
            best.score, best.linear, best.scale = float(top), linear, scale
            best.col, best.row = sub[0] + half, sub[1] + half
    return best


def _refined_warps(best: _Best, config: EpipolarConfig) -> list[tuple[FloatArray, float]]:
    """A finer grid about the best coarse warp (half the coarse steps)."""
    out = []
    for ang in (-7.5, -3.75, 0.0, 3.75, 7.5):
        for ds in (0.9, 0.95, 1.0, 1.05, 1.11):
            for a in (1.0, 0.9):
                for phi in (0.0,) if a == 1.0 else (0.0, 45.0, 90.0, 135.0):
                    r = _rotation(phi)
                    stretch = r @ np.diag([np.sqrt(a), 1 / np.sqrt(a)]) @ r.T
                    out.append((ds * _rotation(ang) @ stretch @ best.linear, best.scale * ds))
    return out


def _one_view(
    image: Image,
    camera: Camera,
    marked: Camera,
    marked_ideal: FloatArray,
    patch: NDArray[np.float32],
    marked_direction: FloatArray,
    size_px: float,
    colour: MarkColour | None,
    config: EpipolarConfig,
    k: int,
) -> tuple[Transfer, FloatArray | None]:
    """Search view k; (result, undistorted match or None)."""
    h, w = image.shape[:2]
    line = epipolar_line(marked, camera, marked_ideal)
    side = patch.shape[0]
    band = int(np.ceil(config.band_px))
    strip = _Strip(camera, line, (h, w), band + side // 2)
    feat = strip.sample(_feature(image, colour, config.smooth_px))
    # turn the marked view's epipolar direction onto the strip's x axis
    d0 = marked_direction / np.linalg.norm(marked_direction)
    align = np.array([[d0[0], d0[1]], [-d0[1], d0[0]]])  # rotates d0 onto (1, 0)
    coarse = [
        (lin @ align, s) for lin, s in _warps(config.angles_deg, config.scales, config.anisotropies)
    ]
    best = _search(feat, strip.inside, patch, coarse, side, config, _Best())
    if best.score > -1.0:
        best = _search(feat, strip.inside, patch, _refined_warps(best, config), side, config, best)
    nan2 = np.full(2, np.nan)
    if best.profile is None:
        return Transfer(k, nan2, False, reason="the epipolar line misses the image"), None
    if best.score <= -1.0:
        why = "no match on the epipolar line (no window there has the mark's contrast)"
        return Transfer(k, nan2, False, reason=why), None
    # the best other peak: farther than the mark's size along the line
    profile = best.profile.copy()
    centre_col = round(best.col - side // 2)
    reach = int(np.ceil(max(size_px * best.scale, 3.0)))
    profile[max(centre_col - reach, 0) : centre_col + reach + 1] = -1.0
    second = float(profile.max()) if profile.size else -1.0
    off_line = abs(best.row - strip.half)
    ideal = strip.ideal(best.col, best.row)
    px = distort(camera, ideal)

    def refused(why: str) -> tuple[Transfer, None]:
        return Transfer(k, nan2, False, best.score, off_line, second, best.scale, (), why), None

    if best.score < config.min_score:
        why = f"no match on the epipolar line (best score {best.score:.2f} < {config.min_score})"
        return refused(why)
    if second >= best.score - config.ambiguity:
        why = (
            f"ambiguous: two matches on the epipolar line (scores {best.score:.2f} "
            f"and {second:.2f})"
        )
        return refused(why)
    if off_line >= band - 0.5:
        why = f"the best match lies {off_line:.1f} px off the epipolar line (band +-{band})"
        return refused(why)
    return Transfer(k, px, True, best.score, off_line, second, best.scale), ideal


def transfer(
    images: Sequence[Image],
    cameras: Sequence[Camera],
    marked: int,
    marked_px: FloatArray,
    size_px: float,
    colour: MarkColour | None = None,
    config: EpipolarConfig | None = None,
) -> list[Transfer]:
    """Find the point marked in view `marked` in every other view.

    Args:
        images: (J,) (H, W, 3) uint8 RGB images, one per camera, taken at the same time.
        cameras: (J,) their models (a common metric frame).
        marked: the view the point was marked in.
        marked_px: (2,) the marked point in that view's observed pixels.
        size_px: the mark's size in the marked view (its larger side), px.
        colour: the mark's colour feature (None: grey levels).
        config: the transfer's parameters.

    Returns:
        (J,) one `Transfer` per view; the marked view's is the marked point itself.

    Raises:
        ConfigError: `marked` is not a view, `marked_px` is not a finite pixel inside its
            image, or `size_px` is not positive.
    """
    cv2 = import_cv2()
    config = config or EpipolarConfig()
    n = len(images)
    if len(cameras) != n:
        raise ConfigError("cameras", len(cameras), f"one model per image ({n})")
    if not (isinstance(marked, int) and 0 <= marked < n):
        raise ConfigError("marked", marked, f"a view index in [0, {n - 1}]")
    p0 = np.asarray(marked_px, dtype=float).reshape(-1)
    h0, w0 = images[marked].shape[:2]
    if (
        p0.shape != (2,)
        or not np.all(np.isfinite(p0))
        or not (0 <= p0[0] <= w0 - 1 and 0 <= p0[1] <= h0 - 1)
    ):
        raise ConfigError("marked_px", marked_px, f"(u, v) inside the {w0}x{h0} image")
    if not size_px > 0:
        raise ConfigError("size_px", size_px, "a size > 0 px")
    # the patch: the mark and a margin, square, odd, from the marked view's feature
    half = int(np.ceil(0.6 * size_px)) + 3
    feat0 = _feature(images[marked], colour, config.smooth_px)
    m = np.array([[1.0, 0.0, half - p0[0]], [0.0, 1.0, half - p0[1]]])
    patch = cv2.warpAffine(feat0, m, (2 * half + 1, 2 * half + 1), flags=cv2.INTER_LINEAR)
    ideal0 = cameras[marked].undistort(p0)
    results: list[Transfer] = []
    ideals: dict[int, FloatArray] = {}
    for k in range(n):
        if k == marked:
            results.append(Transfer(k, p0.copy(), True, score=1.0, line_px=0.0, scale=1.0))
            continue
        # the marked view's epipolar direction: from the epipole (view k's centre) on
        epipole = np.asarray(cameras[marked].P, float) @ _centre(cameras[k])
        direction = ideal0 * epipole[2] - epipole[:2]
        result, ideal = _one_view(
            images[k],
            cameras[k],
            cameras[marked],
            ideal0,
            patch,
            direction,
            size_px,
            colour,
            config,
            k,
        )
        results.append(result)
        if ideal is not None:
            ideals[k] = ideal
    return _confirm(results, ideals, cameras, marked, ideal0, config)


def _centre(camera: Camera) -> FloatArray:
    """(4,) homogeneous centre of a camera: the null space of its P."""
    centre: FloatArray = np.linalg.svd(np.asarray(camera.P, float))[2][-1]
    return centre


def _confirm(
    results: list[Transfer],
    ideals: dict[int, FloatArray],
    cameras: Sequence[Camera],
    marked: int,
    ideal0: FloatArray,
    config: EpipolarConfig,
) -> list[Transfer]:
    """Cross-check every found view against every other found one by reprojection."""
    cv2 = import_cv2()
    found = sorted(ideals)
    agree: dict[int, list[int]] = {k: [] for k in found}
    disagree: dict[int, list[tuple[int, float]]] = {k: [] for k in found}
    P0 = np.asarray(cameras[marked].P, float)
    err: dict[tuple[int, int], float] = {}
    for k in found:
        X = cv2.triangulatePoints(
            P0,
            np.asarray(cameras[k].P, float),
            ideal0.reshape(2, 1),
            ideals[k].reshape(2, 1),
        )
        X = (X[:3] / X[3]).ravel()
        for m in found:
            if m != k:
                err[k, m] = float(np.linalg.norm(cameras[m].project(X) - results[m].px))
    for k in found:
        for m in found:
            if m == k:
                continue
            worst = max(err[k, m], err[m, k])  # the pair agrees both ways or not at all
            if worst <= config.confirm_px:
                agree[k].append(m)
            else:
                disagree[k].append((m, worst))
    out = []
    for r in results:
        k = r.camera
        if k not in ideals:
            out.append(r)
            continue
        ok = agree[k]
        bad = disagree[k]
        if bad and not ok:
            view, gap = max(bad, key=lambda t: t[1])
            why = (
                f"not confirmed: the matches in views {k} and {view} disagree by "
                f"{gap:.1f} px (each triangulated with the marked view and projected "
                f"into the other; > {config.confirm_px} px)"
            )
            out.append(
                Transfer(
                    k,
                    np.full(2, np.nan),
                    False,
                    r.score,
                    r.line_px,
                    r.second_score,
                    r.scale,
                    (),
                    why,
                )
            )
        else:
            out.append(
                Transfer(k, r.px, True, r.score, r.line_px, r.second_score, r.scale, tuple(ok))
            )
    return out
