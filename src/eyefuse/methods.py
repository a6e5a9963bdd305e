"""THE estimator registry: every estimator eyefuse offers, named once.

Every other place that turns a name into an estimator (the command line's `--method`
choices, the TOML `estimator` key, the experiments, the fit and the tests) reads this
table, the way qpsolvers' `solve_function` is the one map from a solver's name to its code.
Old names stay as aliases, so stored results keep their labels ("KF" in `table1.json`).

| name | aliases | what |
|---|---|---|
| `paper-ls` | `LS`, `least_squares` | the paper's least squares, eq. (9) |
| `paper-kf` | `KF`, `kalman`, `paper` | the paper's Kalman filter, eq. (10)-(11) |
| `broyden` | | baseline: Broyden Jacobian updates (Jägersand et al. 1997) |
| `kf-jacobian` | | baseline: Kalman-filter Jacobian (Qian & Su 2002) |
| `calibrated` | | baseline: triangulation with the TRUE cameras (needs `cameras`) |
| `km-kf` | | known-motion Kalman filter on p, H fixed |
| `km-kf-target` | | the same with the static target in the state |
| `km-rls` | | known motion + filtered target + H refined by every move |
| `km-rls-s1` | | `km-rls` with full correction moves, s = 1 |
| `selfcal` | | `km-rls` (s = 1) until its model fails and the cameras calibrate, then pinhole |
| `ml-selfcal` | | maximum likelihood with every camera's P_j unknown (CRB_self's model), s = 1 |
| `km-rls-rotation` | | `km-rls` for the orientation stage (its curvature in px/deg²) |
| `km-rls-turn` | | orientation: contrast rows linear in the rotation matrix, exact turns |

Adding an estimator: one module with the class, one `_register(MethodSpec(...))` line here.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .baselines import BroydenBaseline, CalibratedTriangulation, KalmanJacobianBaseline
from .core.estimators import (
    Estimator,
    KalmanFilter,
    KalmanSettings,
    KnownMotionKalman,
    KnownMotionRLS,
    KnownMotionSettings,
    LeastSquares,
    RLSSettings,
)
from .core.orientation.turn_rls import TurnRLS
from .core.orientation.views import ROTATION_CURVATURE
from .errors import ConfigError

if TYPE_CHECKING:
    from .sim.camera import PinholeCamera

__all__ = ["ESTIMATORS", "MethodSpec", "estimator_names", "make_estimator", "method_spec"]


@dataclass(frozen=True)
class MethodSpec:
    """One registered estimator.

    Attributes:
        name: the canonical name (lower case, hyphenated).
        summary: one line for `--help` and the docs.
        factory: builds a fresh estimator from the keyword arguments of `make_estimator`
            (`cameras`, `kalman`); factories ignore what they do not need.
        gain: the gain s this method runs at when it names its own (None: the caller's).
        aliases: older names that resolve to this one.
        needs_cameras: True for the calibrated oracle, which must be given the TRUE cameras.
        moves: what the estimator's model takes the moves for: "translations" (mm, the
            point servo's and every experiment's of the position) or "turns" (rotation
            vectors in degrees, the orientation stage's `OrientationView`, whose model of
            a turn is not a translation's).
    """

    name: str
    summary: str
    factory: Callable[..., Estimator]
    gain: float | None = None
    aliases: tuple[str, ...] = ()
    needs_cameras: bool = False
    moves: str = "translations"

    def __post_init__(self) -> None:
        if self.moves not in ("translations", "turns"):
            raise ConfigError("method moves", self.moves, '"translations" or "turns"')


ESTIMATORS: dict[str, MethodSpec] = {}
"""Canonical name → spec, in the order the comparison tables list them."""
_ALIASES: dict[str, str] = {}


def _register(spec: MethodSpec) -> None:
    for key in (spec.name, *spec.aliases):
        if key in _ALIASES:
            raise ConfigError("method name", key, "a name not registered yet")
        _ALIASES[key] = spec.name
    ESTIMATORS[spec.name] = spec


def _kalman(kalman: KalmanSettings | None = None, **_: Any) -> Estimator:
    return KalmanFilter(kalman)


def _calibrated(cameras: Sequence[PinholeCamera] | None = None, **_: Any) -> Estimator:
    if cameras is None:
        raise ConfigError("cameras", None, "the TRUE cameras for the calibrated oracle")
    return CalibratedTriangulation(cameras)


_register(MethodSpec(
    "paper-ls", "the paper's least squares, eq. (9)", lambda **_: LeastSquares(),
    aliases=("LS", "least_squares"),
))  # fmt: skip
_register(MethodSpec(
    "paper-kf", "the paper's Kalman filter, eq. (10)-(11)", _kalman,
    aliases=("KF", "kalman", "paper"),
))  # fmt: skip
_register(MethodSpec(
    "broyden", "baseline: Broyden Jacobian updates (Jägersand et al. 1997)",
    lambda **_: BroydenBaseline(),
))  # fmt: skip
_register(MethodSpec(
    "kf-jacobian", "baseline: Kalman-filter image Jacobian (Qian & Su 2002)",
    lambda **_: KalmanJacobianBaseline(),
))  # fmt: skip
_register(MethodSpec(
    "calibrated", "baseline: triangulation with the TRUE cameras (an oracle)", _calibrated,
    needs_cameras=True,
))  # fmt: skip
_register(MethodSpec(
    "km-kf", "known-motion Kalman filter on the error p, H fixed",
    lambda **_: KnownMotionKalman(KnownMotionSettings(filter_target=False)),
))  # fmt: skip
_register(MethodSpec(
    "km-kf-target", "known-motion Kalman filter with the static target in the state",
    lambda **_: KnownMotionKalman(KnownMotionSettings(filter_target=True)),
))  # fmt: skip
_register(MethodSpec(
    "km-rls", "known motion, filtered target, H refined by every correction move",
    lambda **_: KnownMotionRLS(),
))  # fmt: skip
_register(MethodSpec(
    "km-rls-s1", "km-rls with full correction moves (s = 1)", lambda **_: KnownMotionRLS(),
    gain=1.0,
))  # fmt: skip
_register(MethodSpec(
    "selfcal", "km-rls-s1 until its affine model fails and the cameras calibrate, then pinhole",
    lambda **_: _self_calibrating(), gain=1.0,
))  # fmt: skip
_register(MethodSpec(
    "ml-selfcal", "maximum likelihood with every camera's 3x4 P_j unknown (CRB_self's model)",
    lambda **_: _ml_self_calibration(), gain=1.0,
))  # fmt: skip


_register(MethodSpec(
    "km-rls-rotation", "km-rls for the orientation stage (curvature in px/deg^2)",
    lambda **_: KnownMotionRLS(RLSSettings(curvature_px_per_mm2=ROTATION_CURVATURE)),
))  # fmt: skip
_register(MethodSpec(
    "km-rls-turn", "orientation stage: contrast rows linear in the rotation matrix, exact turns",
    lambda **_: TurnRLS(), moves="turns",
))  # fmt: skip


def _self_calibrating() -> Estimator:
    """`SelfCalibrating`, imported on use: it needs scipy (optimize, stats), which every
    command would otherwise import with this registry (0.3-0.5 s)."""
    from .core.estimators.perspective import SelfCalibrating

    return SelfCalibrating()


def _ml_self_calibration() -> Estimator:
    from .core.estimators.ml_selfcal import MaximumLikelihoodSelfCalibration

    return MaximumLikelihoodSelfCalibration()


def method_spec(name: str) -> MethodSpec:
    """The spec registered as `name` or as one of its aliases."""
    try:
        return ESTIMATORS[_ALIASES[name]]
    except (KeyError, TypeError):
        raise ConfigError(
            "method", name, "one of " + ", ".join(estimator_names(aliases=True))
        ) from None


def estimator_names(aliases: bool = False, moves: str | None = None) -> list[str]:
    """The canonical names (and, with `aliases`, every accepted name); with `moves`, only
    those of estimators for such moves (`MethodSpec.moves`)."""
    names = list(_ALIASES) if aliases else list(ESTIMATORS)
    return [n for n in names if moves is None or ESTIMATORS[_ALIASES[n]].moves == moves]


def make_estimator(
    name: str,
    *,
    cameras: Sequence[PinholeCamera] | None = None,
    kalman: KalmanSettings | None = None,
) -> Estimator:
    """A fresh estimator called `name` (canonical or alias).

    Args:
        name: a registered name, e.g. "paper-kf" or its alias "KF".
        cameras: the TRUE cameras; only the calibrated oracle reads them.
        kalman: the Kalman filter's settings (None: `KalmanSettings()`); only "paper-kf".
    """
    return method_spec(name).factory(cameras=cameras, kalman=kalman)
