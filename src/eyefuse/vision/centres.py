"""Sub-pixel centre models of the marks: where a mark's centre is, from its outline.

The detector (`vision.detect`) puts a mark's centre at the smallest enclosing circle of
its thresholded pixels: whole pixels, so its centre jumps by up to half a pixel as the
mark's outline crosses pixel boundaries (measured on the target: 0.3-0.7 px mean from its
true image, per camera). A centre model fits the outline at sub-pixel precision instead:

* **The hole's outline** (`hole_centre`): the target is a ring around the hole, seen as
  an elliptical annulus. Along rays from an approximate centre, the mark's feature rises
  from the dark hole to the ring; the half-level crossing (linear interpolation between
  samples) is a sub-pixel point of the hole's outline, and OpenCV's `fitEllipse` through
  those points gives the centre. The inner outline, not the outer one: a circle's image
  centre is off the image of its centre by about f r^2 / d^2 (perspective), and lens
  distortion bends a larger outline more; the hole (8 mm) is the smaller of the two
  (measured against the true images, 2 seeds x 4 camera placements x 8 poses: inner
  ellipse 0.05-0.14 px mean per camera, outer 0.10-0.27 px, enclosing circle 0.29-0.67).

* **The ball** (`ball_centre`): the tool mark is a ball whose top the peg's shaft hides;
  its outline, where the shaft does not cross it, is a circle about the ball's centre.
  Along rays from an approximate centre, the outline is where the ball covers half of
  the pixel. With a picture of the static background B (the camera's image with the
  ball elsewhere) that is measured, not assumed: the feature is linear in the image
  (`MarkColour.linear`), so a pixel covering a fraction a of the ball reads
  F = B + a (F_ball - B), a = (F - B) / (F_ball - B), and the outline is a = 1/2 on
  each ray (the *coverage* model). Without B, or where B is not behind the ball (a ray
  whose coverage is not 0 beyond the ball), the outline is where the clipped feature
  falls below the mark's detection threshold (the *threshold* model, the detector's
  rule at sub-pixel precision). The centre is the smallest circle enclosing the outline
  points (OpenCV's `minEnclosingCircle`): the shaft's sliver lies inside it. Measured
  against the true images (seeds 2 and 3, 4 camera placements, 12 poses from the start
  to the goal; ball radius about 6.6 px): template tracking 0.14 / 0.19 / 0.34 px mean
  in the three cameras (the third blurred by 1.5 px), the threshold model 0.13 / 0.16 /
  0.22, the coverage model 0.08 / 0.10 / 0.17 (0.20 near the goal, where the template
  and the threshold model err by 0.45 px: the blur mixes the ring and the cube behind
  the ball into its edge, and the threshold moves with what is mixed in).

* **A flat disc** (`disc_centre`): the keyed block's cyan and blue marks, seen as
  ellipses. Along rays from an approximate centre, a pixel covering a fraction a of the
  disc reads I = B + a (C - B) (C the disc's colour, B the ray's surround's: blur and a
  pixel's partial cover mix colours linearly), so a is measured on the colours, and the
  outline is a = 1/2 on each ray (the coverage model); an ellipse through those points
  gives the centre. The feature centroid (the scene's marking before) weights every
  pixel of the edge through the hue feature's clips and ramps, which are not linear in
  a: on synthetic discs 0.06 px mean off in sharp images, the coverage ellipse 0.02 px.
  A disc partly hidden (an arm in front of it) has outline points off any ellipse: they
  are dropped as outliers against the fit's own scatter, and a disc with more than a
  quarter of its outline dropped or not found is refused (`str`), not fitted. A cap cut
  off by a straight edge is not found this way (the rest is near another ellipse); the
  scene takes the median of several frames' fits.

What the centre is the centre *of*: the ring is a slab 0.6 mm thick on the cube's top
face, so its outline's centre is the image of the slab's middle, 0.3 mm above the hole's
opening (`scene.mjcf.TARGET_MARK_CENTRE_MM`); the scene accounts for that in the goal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import NDArray

from .._optional import import_cv2
from .features import MarkColour

__all__ = [
    "BallFit",
    "OutlineFit",
    "ball_centre",
    "disc_centre",
    "hole_centre",
    "ray_profiles",
    "square_centre",
]

FloatArray = NDArray[np.float64]

RAYS = 72
"""Rays from the approximate centre (every 5 degrees)."""
RAY_STEP_PX = 0.25
"""Sampling step along a ray, px."""
MIN_OUTLINE_POINTS = 36
"""Fewest outline points (of `RAYS`) an ellipse is fitted through."""
MAX_OUTLINE_RMS = 0.15
"""Largest rms distance of the outline points from the fitted ellipse, in units of its
mean semi-axis (a hole's outline fits to a few hundredths)."""


def ray_profiles(
    feature: NDArray[np.floating] | NDArray[np.uint8],
    centre_px: FloatArray,
    length_px: float,
    rays: int = RAYS,
    step_px: float = RAY_STEP_PX,
) -> tuple[FloatArray, FloatArray, NDArray[np.float32]]:
    """The feature sampled (bilinearly) along `rays` rays from `centre_px`.

    Returns:
        angles (rays,) rad, radii (S,) px, profiles (rays, S).
    """
    cv2 = import_cv2()
    angles = np.linspace(0.0, 2.0 * np.pi, rays, endpoint=False)
    radii = np.arange(0.0, length_px, step_px)
    map_u = (centre_px[0] + np.cos(angles)[:, None] * radii[None]).astype(np.float32)
    map_v = (centre_px[1] + np.sin(angles)[:, None] * radii[None]).astype(np.float32)
    image = np.ascontiguousarray(feature, dtype=np.float32)
    profiles = cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return angles, radii, profiles


def _colour_profiles(
    image: NDArray[np.uint8], colour: MarkColour, centre_px: FloatArray, length_px: float, rays: int
) -> tuple[FloatArray, FloatArray, NDArray[np.float32], NDArray[np.float32]]:
    """`ray_profiles` of the image's colours (rays, S, 3) and of `colour`'s feature
    (rays, S) along the same rays: angles, radii, colours, feature."""
    angles, radii, samples = ray_profiles(image, centre_px, length_px, rays)
    _, _, feature = ray_profiles(colour.feature(image), centre_px, length_px, rays)
    return angles, radii, samples, feature


@dataclass(frozen=True)
class OutlineFit:
    """An ellipse fitted through sub-pixel outline points.

    Attributes:
        centre_px: (2,) the ellipse's centre (u, v), px.
        axes_px: (2,) its full axes, px.
        points: number of outline points it was fitted through.
        rms: rms distance of the points from the ellipse over its mean semi-axis.
    """

    centre_px: FloatArray
    axes_px: FloatArray
    points: int
    rms: float


_Ellipse = tuple[FloatArray, FloatArray, float]  # centre (2,), semi-axes (2,), angle (rad)


def _ellipse_params(points: FloatArray) -> _Ellipse:
    cv2 = import_cv2()
    (cu, cv), (a, b), angle = cv2.fitEllipse(points.astype(np.float32))
    semi = np.array([max(a, 1e-6), max(b, 1e-6)]) / 2
    return np.array([cu, cv], dtype=float), semi, float(np.deg2rad(angle))


def _radial(ellipse: _Ellipse, points: FloatArray) -> FloatArray:
    """Each point's radius in units of the ellipse (1 on it)."""
    centre, semi, t = ellipse
    rot = np.array([[np.cos(t), np.sin(t)], [-np.sin(t), np.cos(t)]])
    local = (points - centre) @ rot.T  # ellipse axes along x, y
    return np.asarray(np.hypot(local[:, 0] / semi[0], local[:, 1] / semi[1]), dtype=float)


def _ellipse(points: FloatArray) -> OutlineFit:
    """OpenCV's ellipse through `points` (n, 2), with the rms of their radial deviation."""
    ellipse = _ellipse_params(points)
    rms = float(np.sqrt(np.mean((_radial(ellipse, points) - 1.0) ** 2)))
    centre, semi, _ = ellipse
    return OutlineFit(centre, 2 * semi, len(points), rms)


def _rising_edges(
    angles: FloatArray, radii: FloatArray, profiles: NDArray[np.float32], outer_px: float
) -> FloatArray:
    """Per ray, the first sub-pixel crossing of half the way from the hole's level (the
    ray's start) to the ring's (the ray's maximum within `outer_px`): (n, 2) offsets."""
    within = radii <= outer_px
    out = []
    for angle, p in zip(angles, profiles, strict=True):
        low, high = float(p[0]), float(p[within].max())
        if high - low <= 0.0:
            continue
        level = 0.5 * (low + high)
        above = np.flatnonzero(p[within] >= level)
        k = int(above[0]) if above.size else 0
        if k == 0:
            continue
        f = (level - p[k - 1]) / (p[k] - p[k - 1])
        r = radii[k - 1] + f * (radii[k] - radii[k - 1])
        out.append(r * np.array([np.cos(angle), np.sin(angle)]))
    return np.array(out).reshape(-1, 2)


def hole_centre(
    feature: NDArray[np.uint8], centre_px: FloatArray, outer_radius_px: float
) -> OutlineFit | str:
    """The centre of the hole inside a ring mark, from an ellipse through its outline.

    Args:
        feature: (H, W) the ring's feature channel (`MarkColour.feature`): the ring bright,
            the hole dark.
        centre_px: (2,) an approximate centre (the detector's), within about a third of the
            hole's radius.
        outer_radius_px: the ring's outer radius in the image, px (its blob's half size).

    Returns:
        The fit, or why there is none (too few outline points; an outline that is no
        ellipse: something in front of the ring).
    """
    centre = np.asarray(centre_px, dtype=float)
    fit: OutlineFit | None = None
    for _ in range(2):  # the second pass from the first pass's centre
        angles, radii, profiles = ray_profiles(feature, centre, 1.2 * outer_radius_px + 2.0)
        edges = _rising_edges(angles, radii, profiles, 1.2 * outer_radius_px)
        if len(edges) < MIN_OUTLINE_POINTS:
            return (
                f"the hole's outline found on {len(edges)} of {RAYS} rays "
                f"(fewer than {MIN_OUTLINE_POINTS})"
            )
        fit = _ellipse(centre + edges)
        if not np.all(np.isfinite(fit.centre_px)) or fit.rms > MAX_OUTLINE_RMS:
            return f"the hole's outline is no ellipse (rms {fit.rms:.2f} of its radius)"
        if np.linalg.norm(fit.centre_px - np.asarray(centre_px)) > outer_radius_px:
            return "the hole's outline is centred outside the ring"
        centre = fit.centre_px
    assert fit is not None
    return fit


MIN_DISC_RAYS = 54
"""Fewest rays (of `RAYS`) whose outline point fits a disc's ellipse: a disc with more than a
quarter of its outline hidden, cut off or not found is refused."""
OUTLIER_SIGMAS = 4.0
"""An outline point further from the disc's ellipse than this many times the points' own
robust scatter (1.4826 MAD of their distances, px) is dropped; never closer than
`RAY_STEP_PX`, the sampling step, below which a point's distance is interpolation."""


SURROUND_PX = (2.0, 4.0)
"""Where a ray's surround is sampled, px beyond the disc's edge as its feature's threshold
puts it: past the blur's reach (σ up to 1.5 px: the threshold is already outside the
half-cover point), and near enough the edge that another object a few px away (a ball
beside the disc) is not taken for what the edge mixes in."""


def _disc_edges(
    image: NDArray[np.uint8],
    colour: MarkColour,
    centre_px: FloatArray,
    radius_px: float,
    rays: int = RAYS,
) -> tuple[FloatArray, FloatArray] | str:
    """Per ray from `centre_px`, where the disc covers half of the image (the coverage
    model on the colours): with the disc's colour C (the median over all rays within
    half the radius) and the ray's surround's B (its median `SURROUND_PX` beyond where
    the disc's feature falls below its threshold), a pixel covering a fraction a of the
    disc reads I = B + a (C - B), so a = (I - B)·(C - B) / |C - B|², linear in the image
    (blur and a pixel's partial cover mix colours linearly; a feature's threshold or
    clip does not); the outline is the first crossing of a = 1/2 beyond half the radius.

    Returns:
        (rays, 2) offsets of the outline points from `centre_px`, NaN where a ray does not
        cross or its surround differs from the disc less than half the median surround
        does (something else there); and C (3,). Or why there is no disc.
    """
    length = 1.5 * radius_px + SURROUND_PX[1] + 2.0
    angles, radii, samples, feature = _colour_profiles(image, colour, centre_px, length, rays)
    inner = radii < 0.5 * radius_px
    first = int(np.flatnonzero(inner)[-1]) + 1
    disc = np.median(samples[:, inner].reshape(-1, 3), axis=0)
    window = (np.array(SURROUND_PX) / RAY_STEP_PX).astype(int)
    surround = np.full((rays, 3), np.nan)
    for i in range(rays):
        off = np.flatnonzero(feature[i, first:] < colour.threshold)
        if off.size and first + off[0] + window[1] < len(radii):
            k = first + int(off[0])
            surround[i] = np.median(samples[i, k + window[0] : k + window[1] + 1], axis=0)
    contrast = disc[None] - surround
    power = np.einsum("ij,ij->i", contrast, contrast)  # NaN where no surround
    if not np.isfinite(power).any() or not float(np.nanmedian(power)) > 0.0:
        return "no disc: its colour is its surround's, or it has no edge"
    usable = np.isfinite(power) & (power > 0.25 * float(np.nanmedian(power)))
    out = np.full((rays, 2), np.nan)
    for i in map(int, np.flatnonzero(usable)):
        a = (samples[i] - surround[i]) @ contrast[i] / power[i]
        below = np.flatnonzero(a[first:] < 0.5)
        if below.size == 0:
            continue
        k = first + int(below[0])
        if not a[k - 1] >= 0.5:
            continue
        f = (a[k - 1] - 0.5) / (a[k - 1] - a[k])
        r = radii[k - 1] + f * (radii[k] - radii[k - 1])
        out[i] = r * np.array([np.cos(angles[i]), np.sin(angles[i])])
    return out, cast(FloatArray, disc)  # float32, as OpenCV samples it


def _robust_ellipse(points: FloatArray) -> OutlineFit | str:
    """An ellipse through the points that lie on one: first through the `MIN_DISC_RAYS`
    points nearest a fit through all of them (a least-squares ellipse bends towards a
    hidden part's outline, and the points off it then hide among the rest), then
    through every point within `OUTLIER_SIGMAS` of those points' own scatter of it."""
    ellipse = _ellipse_params(points)
    keep = np.zeros(len(points), dtype=bool)
    keep[np.argsort(np.abs(_radial(ellipse, points) - 1.0))[:MIN_DISC_RAYS]] = True
    for _ in range(2):
        ellipse = _ellipse_params(points[keep])
        distance = (_radial(ellipse, points) - 1.0) * float(ellipse[1].mean())  # px
        d = distance[keep]
        scatter = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        keep = np.abs(distance) <= max(OUTLIER_SIGMAS * scatter, RAY_STEP_PX)
        if int(keep.sum()) < MIN_DISC_RAYS:
            return (
                f"the disc's outline fits an ellipse on {int(keep.sum())} of {RAYS} rays "
                f"(fewer than {MIN_DISC_RAYS}: partly hidden or cut off)"
            )
    return _ellipse(points[keep])


def disc_centre(
    image: NDArray[np.uint8], colour: MarkColour, centre_px: FloatArray, radius_px: float
) -> OutlineFit | str:
    """The centre of a flat disc mark from an ellipse through its outline (module docstring).

    Args:
        image: (H, W, 3) uint8 RGB.
        colour: the disc's feature channel (what says the inside is the disc).
        centre_px: (2,) an approximate centre (the detector's or the tracker's), within
            about a third of the disc's radius.
        radius_px: the disc's largest radius in the image, px (its blob's half size).

    Returns:
        The fit through the outline points kept (`points`; `rms` over the mean semi-axis),
        or why there is none: not the disc's colour inside, fewer than `MIN_DISC_RAYS`
        outline points on an ellipse (a disc partly hidden or cut off), or an ellipse not
        about the given disc.
    """
    centre = np.asarray(centre_px, dtype=float)
    fit: OutlineFit | str = "no outline"
    for _ in range(2):  # the second pass from the first pass's centre
        found = _disc_edges(image, colour, centre, radius_px)
        if isinstance(found, str):
            return found
        edges, disc = found
        pixel = np.clip(np.rint(disc), 0, 255).astype(np.uint8).reshape(1, 1, 3)
        if int(colour.feature(pixel)[0, 0]) < colour.threshold:
            return f"no disc: the colour inside is not the {colour.name}'s"
        points = centre + edges[np.all(np.isfinite(edges), axis=1)]
        if len(points) < MIN_DISC_RAYS:
            return (
                f"the disc's outline found on {len(points)} of {RAYS} rays "
                f"(fewer than {MIN_DISC_RAYS}: partly hidden or cut off)"
            )
        fit = _robust_ellipse(points)
        if isinstance(fit, str):
            return fit
        if not np.all(np.isfinite(fit.centre_px)) or not 0.0 < max(fit.axes_px) < 3 * radius_px:
            return f"the disc's outline is no ellipse of about {2 * radius_px:.1f} px"
        if np.linalg.norm(fit.centre_px - np.asarray(centre_px)) > radius_px:
            return "the disc's outline is centred more than its radius from the given point"
        centre = fit.centre_px
    return fit


SQUARE_RAYS = 180
"""Rays from the approximate centre of a square mark (every 2 degrees)."""
MIN_SIDE_POINTS = 6
"""Fewest outline points away from the corners a side's line is fitted through."""


def _line(points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Total-least-squares line through `points` (n, 2): a point on it and its normal."""
    mean = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - mean)
    return mean, vt[1]


def _meet(a: tuple[FloatArray, FloatArray], b: tuple[FloatArray, FloatArray]) -> FloatArray:
    """The intersection of two lines given as (point, normal)."""
    n = np.stack([a[1], b[1]])
    return np.asarray(np.linalg.solve(n, [a[1] @ a[0], b[1] @ b[0]]), dtype=float)


def square_centre(
    image: NDArray[np.uint8], colour: MarkColour, centre_px: FloatArray, size_px: FloatArray
) -> OutlineFit | str:
    """The centre of a flat square mark (the keyed block's frame around the hole) from the
    diagonals of its outer outline: the image of a square's centre is where the diagonals
    of its image cross, in any perspective (a centre of symmetry, an ellipse's or the
    centroid's, is off it by about f a² sin θ cos θ / d², 0.16 px for the 22 mm frame at
    1.5 m and 45°). The outline is where the mark covers half of a pixel on the colours
    (the coverage model, `disc_centre`) between its colour and its outer surround's; the
    four sides are lines through the outline points away from the (blurred) corners.

    Args:
        image: (H, W, 3) uint8 RGB.
        colour: the mark's feature channel.
        centre_px: (2,) an approximate centre, within a few px.
        size_px: (2,) the mark's blob size (width, height), px.

    Returns:
        The fit (`axes_px`: the diagonals' lengths; `points`: outline points on the four
        sides; `rms`: their rms distance from the sides over the mean half-diagonal), or
        why there is none (the outline is no quadrilateral: hidden, cut off).
    """
    c0 = np.asarray(centre_px, dtype=float)
    length = 0.75 * float(np.hypot(*size_px)) + 8.0
    angles, radii, samples, feature = _colour_profiles(image, colour, c0, length, SQUARE_RAYS)
    direction = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    on = feature >= colour.threshold
    if on.sum() < SQUARE_RAYS:
        return "the square's colour is not around the given point"
    mark = np.median(samples[on], axis=0)
    gap = int(np.ceil(3.0 / RAY_STEP_PX))  # the surround from 3 px past the mark's last pixel
    points = []
    for i in range(SQUARE_RAYS):
        last = np.flatnonzero(on[i])
        if last.size == 0 or last[-1] + 2 * gap >= len(radii):
            continue
        k = int(last[-1])
        surround = np.median(samples[i, k + gap : k + 2 * gap], axis=0)
        contrast = mark - surround
        power = float(contrast @ contrast)
        if power <= 0.0:
            continue
        a = (samples[i, : k + 2 * gap] - surround) @ contrast / power
        above = np.flatnonzero(a >= 0.5)
        if above.size == 0 or above[-1] + 1 >= len(a):
            continue
        m = int(above[-1])
        f = (a[m] - 0.5) / (a[m] - a[m + 1])
        points.append(c0 + (radii[m] + f * RAY_STEP_PX) * direction[i])
    if len(points) < 4 * MIN_SIDE_POINTS:
        return f"the square's outline found on {len(points)} of {SQUARE_RAYS} rays"
    pts = np.array(points)
    cv2 = import_cv2()
    hull = cv2.convexHull(pts.astype(np.float32))
    corners = cv2.approxPolyDP(hull, 0.04 * cv2.arcLength(hull, True), True).reshape(-1, 2)
    if len(corners) != 4:
        return f"the square's outline has {len(corners)} corners, not 4"
    lines = []
    on_sides = 0
    for i in range(4):
        a, b = corners[i].astype(float), corners[(i + 1) % 4].astype(float)
        side = b - a
        t = (pts - a) @ side / float(side @ side)
        normal = np.array([-side[1], side[0]]) / float(np.linalg.norm(side))
        near = (t > 0.2) & (t < 0.8) & (np.abs((pts - a) @ normal) < 0.1 * np.linalg.norm(side))
        if near.sum() < MIN_SIDE_POINTS:
            return f"a side of the square's outline has {int(near.sum())} points"
        lines.append(_line(pts[near]))
        on_sides += int(near.sum())
    quad = np.array([_meet(lines[i - 1], lines[i]) for i in range(4)])
    diagonals = (quad[0], (quad[2] - quad[0])), (quad[1], (quad[3] - quad[1]))
    normals = [np.array([-d[1], d[0]]) / np.linalg.norm(d) for _, d in diagonals]
    centre = _meet((diagonals[0][0], normals[0]), (diagonals[1][0], normals[1]))
    if not np.all(np.isfinite(centre)) or np.linalg.norm(centre - c0) > 0.5 * min(size_px):
        return "the square's diagonals cross away from the given point"
    half = 0.5 * np.array([np.linalg.norm(d) for _, d in diagonals])
    distances = np.min(np.abs(np.stack([(pts - p0) @ n for p0, n in lines])), axis=0)
    rms = float(np.sqrt(np.mean(distances**2))) / float(half.mean())
    return OutlineFit(centre, 2 * half, on_sides, rms)


BALL_RAYS = 90
"""Rays from the approximate ball centre (every 4 degrees)."""
MIN_BALL_RAYS = 45
"""Fewest rays with an outline point a ball's centre is fitted from."""
MAX_FAR_COVERAGE = 0.25
"""Largest |coverage| 3-5 px beyond the ball's outline on a ray the coverage model uses:
more says the background picture is not what is behind the ball there."""
MIN_BALL_CONTRAST = 50.0
"""Smallest difference of the ball's feature from the background's on a ray (units of
the feature, grey levels for a unit weight), for the coverage to be measured there."""


@dataclass(frozen=True)
class BallFit:
    """A ball's centre from its outline.

    Attributes:
        centre_px: (2,) the centre (u, v), px.
        radius_px: the enclosing circle's radius, px.
        rays: rays that gave an outline point.
        coverage: True: the coverage model (with a background); False: the threshold model.
    """

    centre_px: FloatArray
    radius_px: float
    rays: int
    coverage: bool


def _crossings(
    values: NDArray[np.float32], radii: FloatArray, level: float, first: int
) -> FloatArray:
    """Per ray (row), the radius where `values` first falls below `level` after sample
    `first`, linearly interpolated (NaN: it does not)."""
    out = np.full(len(values), np.nan)
    for i, p in enumerate(values):
        below = np.flatnonzero(p[first:] < level)
        if below.size == 0:
            continue
        k = first + int(below[0])
        if k == 0 or not p[k - 1] >= level:  # the ray starts below the level
            continue
        f = (p[k - 1] - level) / (p[k - 1] - p[k])
        out[i] = radii[k - 1] + f * (radii[k] - radii[k - 1])
    return out


def ball_centre(
    image: NDArray[np.uint8],
    colour: MarkColour,
    centre_px: FloatArray,
    radius_px: float,
    background: NDArray[np.uint8] | None = None,
) -> BallFit | str:
    """The centre of a ball mark from its outline (coverage model with `background`,
    else the threshold model; module docstring).

    Args:
        image: (H, W, 3) uint8 RGB.
        colour: the ball's feature channel.
        centre_px: (2,) approximate centre (the template tracker's), within about half
            the ball's radius.
        radius_px: approximate radius, px.
        background: (H, W, 3) uint8 RGB, the same camera's image with the ball elsewhere
            (at least `2 radius + 8` px away from `centre_px`).

    Returns:
        The fit, or why there is none (too few outline points; a circle far from the
        approximate one).
    """
    cv2 = import_cv2()
    h, w = image.shape[:2]
    half = int(np.ceil(2.0 * radius_px + 8.0))
    c0 = np.asarray(centre_px, dtype=float)
    u0, v0 = int(np.floor(c0[0])) - half, int(np.floor(c0[1])) - half
    if u0 < 0 or v0 < 0 or u0 + 2 * half + 2 > w or v0 + 2 * half + 2 > h:
        return "the ball is too close to the image border"
    rows, cols = slice(v0, v0 + 2 * half + 2), slice(u0, u0 + 2 * half + 2)
    patch = np.ascontiguousarray(image[rows, cols])
    origin = np.array([u0, v0], dtype=float)
    centre, radius = c0 - origin, float(radius_px)
    fit: BallFit | None = None
    for _ in range(2):  # the second pass from the first one's circle
        length = radius + 6.0
        angles, radii, values = ray_profiles(colour.linear(patch), centre, length, BALL_RAYS)
        first = int(np.searchsorted(radii, 0.5 * radius))
        inside = float(np.median(values[:, : first + 1]))
        r = np.full(BALL_RAYS, np.nan)
        coverage = background is not None
        if background is not None:
            back = np.ascontiguousarray(background[rows, cols])
            _, _, behind = ray_profiles(colour.linear(back), centre, length, BALL_RAYS)
            contrast = inside - behind
            cover = (values - behind) / np.where(np.abs(contrast) > 1e-6, contrast, np.inf)
            far = (radii >= radius + 3.0) & (radii <= radius + 5.0)
            usable = np.all(np.abs(cover[:, far]) <= MAX_FAR_COVERAGE, axis=1)
            usable &= np.all(contrast[:, far] >= MIN_BALL_CONTRAST, axis=1)
            r = np.where(usable, _crossings(cover.astype(np.float32), radii, 0.5, first), np.nan)
            coverage = int(np.isfinite(r).sum()) >= MIN_BALL_RAYS
        if not coverage:
            _, _, clipped = ray_profiles(colour.feature(patch), centre, length, BALL_RAYS)
            r = _crossings(clipped, radii, float(colour.threshold), first)
        ok = np.isfinite(r)
        if int(ok.sum()) < MIN_BALL_RAYS:
            return f"the ball's outline found on {int(ok.sum())} of {BALL_RAYS} rays"
        points = centre + r[ok, None] * np.stack([np.cos(angles[ok]), np.sin(angles[ok])], axis=1)
        (cu, cv), found = cv2.minEnclosingCircle(points.astype(np.float32))
        if not 0.5 * radius_px <= found <= 1.5 * radius_px:
            return f"the ball's outline spans a circle of {found:.1f} px, not about {radius_px:.1f}"
        centre, radius = np.array([cu, cv], dtype=float), float(found)
        fit = BallFit(centre + origin, radius, int(ok.sum()), coverage)
    assert fit is not None
    if np.linalg.norm(fit.centre_px - c0) > radius_px:
        return "the ball's outline is centred more than a radius from the tracked point"
    return fit
