"""Named camera placements.

`paper`: the set-ups of the paper's simulation (Section 3): cameras about 2 m from the
scene, f = 20 mm, 70 px/mm; camera 1 sees the xz plane (looks along +y), camera 2 the yz
plane (looks along -x), camera 3 the xy plane (looks down along -z).
`paper6`: the paper's cameras for J = 2, 3 and, for J = 6, an extension (the paper has
no six-camera set-up): the three paper views plus the three views half-way between each
pair of them (directions (1, −1, 0)/√2, (0, −1, 1)/√2 and (1, 0, 1)/√2 from the scene
centre, same distance and lens).
`random`: cameras at random directions on the upper hemisphere around the scene, about
the same distance, no two optical axes closer than `min_angle_deg`.
`pair_apart(angle_deg)` (not a registered placement: it takes an angle, not a count): two
cameras at the same distance and elevation whose optical axes are `angle_deg` apart in
azimuth, for studies of weak geometry (`docs/safety.md`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..errors import ConfigError
from .camera import PinholeCamera, look_at

__all__ = ["PLACEMENTS", "pair_apart", "paper6_cameras", "paper_cameras", "random_cameras"]

FloatArray = NDArray[np.float64]

_PAPER_VIEWS = (
    (np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])),  # sees xz
    (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])),  # sees yz
    (np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])),  # sees xy
)


def paper_cameras(
    n_cameras: int = 2,
    distance_mm: float = 2000.0,
    centre_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    focal_mm: float = 20.0,
    px_per_mm: float = 70.0,
    rng: np.random.Generator | None = None,
) -> list[PinholeCamera]:
    """The paper's two (xz, yz) or three (plus xy) cameras looking at `centre_mm`.

    `rng` is accepted for a uniform placement signature and not used: the paper's
    placement is fixed.
    """
    if n_cameras not in (2, 3):
        raise ConfigError("cameras", n_cameras, "2 or 3 for the paper placement")
    centre = np.asarray(centre_mm, float)
    cameras = []
    for direction, up in _PAPER_VIEWS[:n_cameras]:
        position = centre + distance_mm * direction
        cameras.append(PinholeCamera(look_at(position, centre, up), position, focal_mm, px_per_mm))
    return cameras


_EXTRA_VIEWS = (
    np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0),
    np.array([0.0, -1.0, 1.0]) / np.sqrt(2.0),
    np.array([1.0, 0.0, 1.0]) / np.sqrt(2.0),
)


def paper6_cameras(
    n_cameras: int = 6,
    distance_mm: float = 2000.0,
    rng: np.random.Generator | None = None,
) -> list[PinholeCamera]:
    """The paper's cameras (J = 2, 3) or the six-camera extension (J = 6) around the origin.

    `rng` is accepted for a uniform placement signature and not used.
    """
    if n_cameras in (2, 3):
        return paper_cameras(n_cameras, distance_mm=distance_mm)
    if n_cameras != 6:
        raise ConfigError("cameras", n_cameras, "2, 3 or 6 for the paper6 placement")
    cameras = paper_cameras(3, distance_mm=distance_mm)
    for direction in _EXTRA_VIEWS:
        centre = distance_mm * direction
        cameras.append(PinholeCamera(look_at(centre, np.zeros(3)), centre))
    return cameras


def random_cameras(
    n_cameras: int,
    distance_mm: float = 2000.0,
    centre_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    focal_mm: float = 20.0,
    px_per_mm: float = 70.0,
    rng: np.random.Generator | None = None,
    min_angle_deg: float = 30.0,
) -> list[PinholeCamera]:
    """`n_cameras` cameras on the upper hemisphere (elevation 10°-70°) looking near the centre.

    Distances vary by ±10 %, the look-at point by ±50 mm, and no two optical axes are
    closer than `min_angle_deg` (drawn again until they are).
    """
    if n_cameras < 2:
        raise ConfigError("cameras", n_cameras, "an integer >= 2")
    rng = rng if rng is not None else np.random.default_rng(0)
    centre = np.asarray(centre_mm, float)
    directions: list[FloatArray] = []
    for _ in range(10_000):
        if len(directions) == n_cameras:
            break
        azimuth = rng.uniform(0, 2 * np.pi)
        elevation = np.deg2rad(rng.uniform(10, 70))
        d = np.array(
            [
                np.cos(elevation) * np.cos(azimuth),
                np.cos(elevation) * np.sin(azimuth),
                np.sin(elevation),
            ]
        )
        if all(np.degrees(np.arccos(np.clip(d @ e, -1, 1))) >= min_angle_deg for e in directions):
            directions.append(d)
    else:
        raise ConfigError(
            "min_angle_deg", min_angle_deg, f"an angle that {n_cameras} cameras allow"
        )
    cameras = []
    for d in directions:
        position = centre + distance_mm * rng.uniform(0.9, 1.1) * d
        aim = centre + rng.uniform(-50, 50, size=3)
        cameras.append(PinholeCamera(look_at(position, aim), position, focal_mm, px_per_mm))
    return cameras


def pair_apart(
    angle_deg: float, distance_mm: float = 2000.0, elevation_deg: float = 31.0
) -> list[PinholeCamera]:
    """Two cameras looking at the origin from `distance_mm`, `elevation_deg` up, whose
    azimuths differ by `angle_deg` (0: both at the same place, on one optical axis)."""
    if not (np.isfinite(angle_deg) and 0 <= angle_deg <= 180):
        raise ConfigError("angle_deg", angle_deg, "an angle in [0, 180] degrees")
    cameras = []
    up = np.deg2rad(elevation_deg)
    for azimuth in np.deg2rad([0.0, angle_deg]):
        direction = np.array(
            [np.sin(azimuth) * np.cos(up), -np.cos(azimuth) * np.cos(up), np.sin(up)]
        )
        centre = distance_mm * direction
        cameras.append(PinholeCamera(look_at(centre, np.zeros(3)), centre))
    return cameras


PLACEMENTS: dict[str, Callable[..., list[PinholeCamera]]] = {
    "paper": paper_cameras,
    "paper6": paper6_cameras,
    "random": random_cameras,
}
"""Placement name -> `f(n_cameras, distance_mm=..., rng=...)` returning the cameras."""
