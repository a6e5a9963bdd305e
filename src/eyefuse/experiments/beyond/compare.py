"""`eyefuse reproduce compare`: every method against the Cramér–Rao bounds.

Cells: cameras J ∈ {2, 3, 6} × placement {paper, random} × pixel noise σ ∈ {1, 2.2, 5} px.
In a cell every method sees the same starts, targets, cameras and pixel noise draws
(common random numbers: the same seed, and every method draws the same arrays), runs
`MOVES` correction moves in the servo loop at the reproduced gain s with no early
termination, and is scored by the TRUE residual ‖m − g‖ after n moves (the simulator's
tool position when frame n is taken, recorded by `_TruePositions`: exact also when the
servo splits long moves or makes new test moves). Runs whose test moves give an
undetermined H (status UNDETERMINED before any correction, identical for every method)
are left out of every statistic and counted in `undetermined`.

Statistics per method and cell: mean and 95th percentile residual after 10, 20, 50 moves;
`moves_to_2mm`, the median over runs of the first move count after which the residual is
below 2 mm (null when more than half the runs never get there within 50); `diverged`, runs
stopped as DIVERGED or ABORTED or farther from the target after 50 moves than before the
first. Bounds: the mean distance E‖x‖, x ~ N(0, CRB), averaged
over the same runs, for the affine model and for calibrated cameras, along the noise-free
approach (`bounds.nominal_offsets`).

Methods: every estimator of `eyefuse.methods`, each at the reproduced gain s unless its
spec names its own (`km-rls-s1`, s = 1: with a fixed s < 1 the residual after n moves lags
the estimate by about 1/s frames, which no estimator can avoid; that row shows what the
estimate itself is worth). Placements: `paper` is `sim.PLACEMENTS["paper6"]` (the paper's
xz and yz cameras for J = 2, plus the xy camera for J = 3, and the six-camera extension
for J = 6); `random` draws `random_cameras(J)` afresh for every group of runs.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...baselines.calibrated import CameraRig
from ...bounds import affine_bound, calibrated_bound, mean_distance, nominal_offsets
from ...core.estimators import Estimate, Estimator, EstimatorWrapper, Frame
from ...core.status import Status
from ...core.termination import Termination
from ...errors import ConfigError
from ...methods import estimator_names, make_estimator, method_spec
from ...servo import ServoConfig, servo
from ...sim import PLACEMENTS, PinholeCamera, SimWorld, sample_scenario
from .. import register
from ..common import Options, Report, compare_table, generator, progress, write_csv, write_json
from ..paper.settings import REPRODUCED, PaperSettings
from ..plots import residual_figure

__all__ = [
    "CAMERAS",
    "METHODS",
    "MOVES",
    "NOISES",
    "OURS",
    "PLACEMENT_NAMES",
    "CellResult",
    "cameras_for",
    "run_cell",
]

METHODS = tuple(estimator_names())
OURS = ("km-kf", "km-kf-target", "km-rls")
"""eyefuse's estimators at the common gain (the Done criteria of issue 5 look at these)."""
PLACEMENT_NAMES = {"paper": "paper6", "random": "random"}
"""This experiment's placement label -> the `sim.PLACEMENTS` entry it uses."""

CAMERAS = (2, 3, 6)
NOISES = (1.0, 2.2, 5.0)
MOVES = 50
CHECKPOINTS = (10, 20, 50)
GOAL_MM = 2.0
RANDOM_GROUPS = 10
"""Random placements: runs are split into this many groups, each with its own cameras."""


@dataclass(frozen=True)
class CellResult:
    """One cell: per method the residual after n = 0..MOVES moves and the statuses.

    Attributes:
        residual_mm: method -> (MOVES + 1, B) true residual after n moves, mm.
        status: method -> (B,) final `Status` codes.
        included: (B,) runs in the statistics (H determined by the test moves).
        affine_mm, calibrated_mm: n -> (B,) mean-distance bound after n frames, for the
            checkpoints (every n = 1..MOVES with `curves`).
        seconds: method -> wall time of its servo calls, s.
    """

    residual_mm: dict[str, np.ndarray]
    status: dict[str, np.ndarray]
    included: np.ndarray
    affine_mm: dict[int, np.ndarray]
    calibrated_mm: dict[int, np.ndarray]
    seconds: dict[str, float]


class _TruePositions(EstimatorWrapper):
    """Evaluation only: hands every call on to `inner` and notes the simulator's true tool
    position (B, 3) mm each time a frame is estimated, i.e. after 0, 1, 2, ... moves."""

    def __init__(self, inner: Estimator, world: SimWorld) -> None:
        super().__init__(inner)
        self.world = world
        self.positions: list[np.ndarray] = []

    def update(self, frame: Frame) -> Estimate:
        self.positions.append(self.world.tool.copy())
        return super().update(frame)


def _gain(method: str, settings: PaperSettings) -> float:
    """The method's own gain s where its spec names one, else the reproduced s."""
    own = method_spec(method).gain
    return own if own is not None else settings.gain


def cameras_for(
    placement: str, n_cameras: int, distance_mm: float, rng: np.random.Generator
) -> list[PinholeCamera]:
    """The cameras of one group of runs (`placement` one of `PLACEMENT_NAMES`)."""
    if placement not in PLACEMENT_NAMES:
        raise ConfigError("placement", placement, "one of " + ", ".join(PLACEMENT_NAMES))
    return PLACEMENTS[PLACEMENT_NAMES[placement]](n_cameras, distance_mm=distance_mm, rng=rng)


def _bounds(
    cameras: list[Any],
    start: np.ndarray,
    target: np.ndarray,
    noise: float,
    settings: PaperSettings,
    ns: tuple[int, ...],
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Affine and calibrated mean-distance bounds (n -> (B,), mm) for one group of runs."""
    rig = CameraRig(cameras)
    D = np.eye(3) * settings.test_move_mm
    B = start.shape[0]
    after = start + D.sum(axis=1) - target
    tests, offsets = nominal_offsets(after, D, settings.gain, MOVES)
    _, A = rig.project(target)
    cov_a = affine_bound(A, tests, offsets, noise)
    positions = target[:, None] + np.concatenate([tests, offsets], axis=1)
    _, TJ = rig.project(positions.reshape(-1, 3))
    TJ = TJ.reshape(B, positions.shape[1], *A.shape[1:])
    index = np.array(ns) - 1
    cov_c = calibrated_bound(A, TJ, np.asarray(ns, dtype=float), noise)
    affine = mean_distance(cov_a[:, index])
    calibrated = mean_distance(cov_c)
    return (
        {n: affine[:, i] for i, n in enumerate(ns)},
        {n: calibrated[:, i] for i, n in enumerate(ns)},
    )


def run_cell(
    placement: str,
    n_cameras: int,
    noise: float,
    runs: int,
    seed: int,
    settings: PaperSettings = REPRODUCED,
    methods: tuple[str, ...] = METHODS,
    curves: bool = False,
) -> CellResult:
    """Run every method on one cell of `runs` runs (bounds at every n with `curves`)."""
    ns = tuple(range(1, MOVES + 1)) if curves else CHECKPOINTS
    groups = min(RANDOM_GROUPS, runs) if placement == "random" else 1
    sizes = np.diff(np.linspace(0, runs, groups + 1).astype(int))
    D = settings.test_move_mm * np.eye(3)
    configs = {
        m: ServoConfig(
            test_moves_mm=tuple(tuple(float(v) for v in row) for row in D.T),  # type: ignore[misc]
            gain=_gain(m, settings),
            termination=Termination((), MOVES),
            health=None,  # every camera at weight 1: the bounds assume every camera
        )
        for m in methods
    }
    residual: dict[str, list[np.ndarray]] = {m: [] for m in methods}
    status: dict[str, list[np.ndarray]] = {m: [] for m in methods}
    seconds = dict.fromkeys(methods, 0.0)
    affine: list[dict[int, np.ndarray]] = []
    calibrated: list[dict[int, np.ndarray]] = []
    for g, size in enumerate(sizes):
        rng = generator(seed, g)
        cameras = cameras_for(placement, n_cameras, settings.camera_distance_mm, rng)
        scenario = sample_scenario(int(size), rng, settings.travel_mm, settings.target_spread_mm)
        world_seed = int(rng.integers(2**63))
        for method in methods:
            world = SimWorld(cameras, scenario, noise, generator(world_seed))
            t0 = time.perf_counter()
            estimator = make_estimator(method, cameras=cameras, kalman=settings.kalman)
            recorder = _TruePositions(estimator, world)
            result = servo(world, recorder, configs[method])
            seconds[method] += time.perf_counter() - t0
            positions = [*recorder.positions, world.tool.copy()]
            # every run stopped early: it stays where it is
            positions += [positions[-1]] * (MOVES + 1 - len(positions))
            residual[method].append(np.linalg.norm(np.stack(positions) - scenario.target, axis=2))
            status[method].append(result.status)
        a, c = _bounds(cameras, scenario.start, scenario.target, noise, settings, ns)
        affine.append(a)
        calibrated.append(c)
    res = {m: np.concatenate(v, axis=1) for m, v in residual.items()}
    st = {m: np.concatenate(v) for m, v in status.items()}
    first = res[methods[0]]
    included = ~((st[methods[0]] == Status.UNDETERMINED) & np.all(first == first[:1], axis=0))

    def joined(parts: list[dict[int, np.ndarray]]) -> dict[int, np.ndarray]:
        return {n: np.concatenate([p[n] for p in parts]) for n in ns}

    return CellResult(res, st, included, joined(affine), joined(calibrated), seconds)


def _moves_to(residual: np.ndarray, mm: float) -> float | None:
    """Median over runs of the first n with residual < mm (None if that is never)."""
    below = residual < mm
    first = np.where(below.any(axis=0), below.argmax(axis=0), np.iinfo(np.int64).max)
    median = float(np.median(first))
    return median if median <= residual.shape[0] - 1 else None


def cell_rows(
    cell: CellResult, meta: dict[str, Any]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The compare.json rows of one cell and its bounds entry."""
    keep = cell.included
    rows = []
    for method, residual in cell.residual_mm.items():
        r = residual[:, keep]
        # diverged: stopped as DIVERGED/ABORTED, or ended farther away than it started
        bad = np.isin(cell.status[method][keep], [Status.DIVERGED, Status.ABORTED])
        bad |= r[-1] > r[0]
        rows.append(
            {
                "method": method,
                **meta,
                "d_mean": {str(n): float(r[n].mean()) for n in CHECKPOINTS},
                "d_p95": {str(n): float(np.percentile(r[n], 95)) for n in CHECKPOINTS},
                "d_se": {
                    str(n): float(r[n].std(ddof=1) / np.sqrt(r.shape[1])) for n in CHECKPOINTS
                },
                "moves_to_2mm": _moves_to(r, GOAL_MM),
                "diverged": int(bad.sum()),
                "runs": int(keep.sum()),
                "undetermined": int((~keep).sum()),
                "seconds": round(cell.seconds[method], 3),
            }
        )
    bounds = {
        **meta,
        "affine": {str(n): float(cell.affine_mm[n][keep].mean()) for n in CHECKPOINTS},
        "calibrated": {str(n): float(cell.calibrated_mm[n][keep].mean()) for n in CHECKPOINTS},
    }
    return rows, bounds


def done_check(rows: list[dict[str, Any]], bounds: list[dict[str, Any]]) -> dict[str, Any]:
    """Issue 5's criteria in the paper's two-camera set-up at σ = 5 px."""

    def pick(items: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [
            x
            for x in items
            if x["cameras"] == 2 and x["placement"] == "paper" and x["noise_px"] == 5.0
        ]

    cell, bound = pick(rows), pick(bounds)
    if not cell or not bound:
        return {}
    ours = [r for r in cell if r["method"] in OURS]
    best = min(ours, key=lambda r: r["d_mean"]["50"])
    kf = next(r for r in cell if r["method"] == "paper-kf")
    ratio_bound = best["d_mean"]["50"] / bound[0]["affine"]["50"]
    ratio_kf = kf["d_mean"]["20"] / best["d_mean"]["20"]
    full = next((r for r in cell if r["method"] == "km-rls-s1"), None)
    # eyefuse's estimators with their own gain too (km-rls-s1 takes full moves)
    anyg = min(ours + ([full] if full else []), key=lambda r: r["d_mean"]["50"])
    anyg_bound = anyg["d_mean"]["50"] / bound[0]["affine"]["50"]
    anyg_kf = kf["d_mean"]["20"] / anyg["d_mean"]["20"]
    return {
        "best_any_gain": anyg["method"],
        "any_gain_d50_over_affine_bound": anyg_bound,
        "any_gain_within_15_percent": anyg_bound <= 1.15,
        "any_gain_paper_kf_d20_over_best_d20": anyg_kf,
        "any_gain_twice_as_close": anyg_kf >= 2.0,
        "km_rls_s1_d20": full["d_mean"]["20"] if full else None,
        "paper_kf_d20_over_km_rls_s1_d20": kf["d_mean"]["20"] / full["d_mean"]["20"]
        if full
        else None,
        "best": best["method"],
        "d50_over_affine_bound": ratio_bound,
        "within_15_percent": ratio_bound <= 1.15,
        "paper_kf_d20_over_best_d20": ratio_kf,
        "twice_as_close": ratio_kf >= 2.0,
        "affine_bound_d20": bound[0]["affine"]["20"],
        "paper_kf_d20": kf["d_mean"]["20"],
    }


@register(
    "compare",
    "paper LS/KF, baselines and eyefuse's estimators against the Cramér–Rao bounds",
    1000,
)
def compare(options: Options) -> Report:
    runs = options.n_runs
    grid = [(p, J, s) for J in CAMERAS for p in PLACEMENT_NAMES for s in NOISES]
    rows: list[dict[str, Any]] = []
    bounds: list[dict[str, Any]] = []
    curves: dict[int, dict[str, Any]] = {}
    t0 = time.perf_counter()
    for i, (placement, J, noise) in enumerate(
        progress(grid, len(grid), "compare", options.progress)
    ):
        figure = placement == "paper" and noise == 5.0
        cell = run_cell(placement, J, noise, runs, options.seed * 1000 + i, curves=figure)
        meta = {"cameras": J, "placement": placement, "noise_px": noise}
        r, b = cell_rows(cell, meta)
        rows += r
        bounds.append(b)
        if figure:
            keep = cell.included
            curves[J] = {
                "methods": {m: v[:, keep].mean(axis=1) for m, v in cell.residual_mm.items()},
                "affine": np.array([v[keep].mean() for v in cell.affine_mm.values()]),
                "calibrated": np.array([v[keep].mean() for v in cell.calibrated_mm.values()]),
            }
    elapsed = time.perf_counter() - t0
    done = done_check(rows, bounds)
    data = {
        "rows": rows,
        "bounds": bounds,
        "done": done,
        "settings": {
            "runs": runs,
            "seed": options.seed,
            "moves": MOVES,
            "gain": REPRODUCED.gain,
            "travel_mm": REPRODUCED.travel_mm,
            "test_move_mm": REPRODUCED.test_move_mm,
            "camera_distance_mm": REPRODUCED.camera_distance_mm,
            "seconds": round(elapsed, 1),
        },
    }
    flat = [
        {k: v for k, v in r.items() if not isinstance(v, dict)}
        | {f"d_mean_{n}": r["d_mean"][str(n)] for n in CHECKPOINTS}
        | {f"d_p95_{n}": r["d_p95"][str(n)] for n in CHECKPOINTS}
        for r in rows
    ]
    files = [write_json(options.out, "compare", data), write_csv(options.out, "compare", flat)]
    if curves:
        files.append(residual_figure(curves, options.out / "compare.png"))
    return Report(_text(rows, bounds, done, elapsed), tuple(files), data)


def _text(
    rows: list[dict[str, Any]], bounds: list[dict[str, Any]], done: dict[str, Any], elapsed: float
) -> str:
    header = ["J", "placement", "σ", "method", "d10", "d20", "d50", "p95@50", "to2mm", "div"]
    table = []
    for b in bounds:
        key = (b["cameras"], b["placement"], b["noise_px"])
        for r in rows:
            if (r["cameras"], r["placement"], r["noise_px"]) == key:
                d, p = r["d_mean"], r["d_p95"]
                table.append(
                    [
                        *key,
                        r["method"],
                        d["10"],
                        d["20"],
                        d["50"],
                        p["50"],
                        r["moves_to_2mm"],
                        r["diverged"],
                    ]
                )
        for name in ("affine", "calibrated"):
            a = b[name]
            table.append([*key, f"bound:{name}", a["10"], a["20"], a["50"], None, None, None])
    lines = [compare_table(header, table, digits=2), f"({elapsed:.0f} s)"]
    if done:
        lines.append(
            f"Done check (paper J=2, σ=5), best eyefuse estimator at any gain, "
            f"{done['best_any_gain']}: d50/affine bound = "
            f"{done['any_gain_d50_over_affine_bound']:.3f} "
            f"(≤ 1.15: {done['any_gain_within_15_percent']}); paper-kf d20 / its d20 = "
            f"{done['any_gain_paper_kf_d20_over_best_d20']:.2f} "
            f"(≥ 2: {done['any_gain_twice_as_close']})"
        )
        lines.append(
            f"At the paper's gain s: best {done['best']} d50/affine bound = "
            f"{done['d50_over_affine_bound']:.3f} (≤ 1.15: {done['within_15_percent']}); "
            f"paper-kf d20 / best d20 = {done['paper_kf_d20_over_best_d20']:.2f} "
            f"(≥ 2: {done['twice_as_close']}; "
            f"affine bound at 20 = {done['affine_bound_d20']:.2f} mm)"
        )
        if done.get("km_rls_s1_d20") is not None:
            lines.append(
                f"  with full moves (km-rls-s1): d20 = {done['km_rls_s1_d20']:.2f} mm, "
                f"paper-kf d20 / that = {done['paper_kf_d20_over_km_rls_s1_d20']:.2f}"
            )
    return "\n".join(lines)
