"""`eyefuse reproduce compare`: every method against the Cramér–Rao bounds.

Cells: cameras J ∈ {2, 3, 6} × placement {paper, random} × pixel noise σ ∈ {1, 2.2, 5} px.
In a cell every method sees the same starts, targets, cameras and pixel noise draws
(common random numbers: the same seed, and every method draws the same arrays), runs
`MOVES` correction moves in the servo loop at the reproduced gain s with no early
termination, and is scored by the TRUE residual ‖m − g‖ after n moves (the simulator's
tool position when frame n is taken, recorded by `TruePositions`: exact also when the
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

import itertools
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
from ..chunks import COUPLED_CHUNK, Mean, Quantile, Sum, plan
from ..common import Options, Report, compare_table, generator, progress, write_csv, write_json
from ..paper.settings import REPRODUCED, PaperSettings
from ..plots import residual_figure
from ..streams import RunStreams

__all__ = [
    "CAMERAS",
    "METHODS",
    "MOVES",
    "NOISES",
    "OURS",
    "PLACEMENT_NAMES",
    "CellResult",
    "CompareTally",
    "blocks",
    "bound_frames",
    "cameras_for",
    "cell_rows",
    "first_below",
    "run_block",
    "run_cell",
]

METHODS = tuple(estimator_names(moves="translations"))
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


class TruePositions(EstimatorWrapper):
    """Evaluation only: hands every call on to `inner` and notes the simulator's true tool
    position (B, 3) mm each time a frame is estimated, i.e. after 0, 1, 2, ... moves, and
    at every tool-only pose the estimator is told of (`poses`, from `test_poses`)."""

    def __init__(self, inner: Estimator, world: SimWorld) -> None:
        super().__init__(inner)
        self.world = world
        self.positions: list[np.ndarray] = []
        self.poses: list[np.ndarray] = []

    def test_poses(self, offsets_mm: np.ndarray, tool_px: np.ndarray, valid: np.ndarray) -> None:
        self.poses += list(self.world.tool[None] + offsets_mm)  # the robot reports the truth
        super().test_poses(offsets_mm, tool_px, valid)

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


def bound_frames(
    start: np.ndarray,
    target: np.ndarray,
    settings: PaperSettings,
    gain: float | None = None,
    tool_only_mm: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The tool's offsets from the target (mm) in the frames the bounds count (`_bounds`):
    (B, T, 3) tool-only (`tool_only_mm`, by default the four nominal test-move poses) and
    (B, MOVES, 3) the noise-free approach at `gain` (default the settings' s)."""
    D = np.eye(3) * settings.test_move_mm
    after = start + D.sum(axis=1) - target
    tests, offsets = nominal_offsets(after, D, settings.gain if gain is None else gain, MOVES)
    return (tests if tool_only_mm is None else tool_only_mm), offsets


def _bounds(
    cameras: list[Any],
    start: np.ndarray,
    target: np.ndarray,
    noise: float,
    settings: PaperSettings,
    ns: tuple[int, ...],
    gain: float | None = None,
    tool_only_mm: np.ndarray | None = None,
) -> tuple[dict[int, np.ndarray], dict[int, np.ndarray]]:
    """Affine and calibrated mean-distance bounds (n -> (B,), mm) for one group of runs.

    The iteration frames follow the noise-free approach at `gain` (default the settings'
    s); the tool-only frames are `tool_only_mm` (B, T, 3), the tool's offsets from the
    target where the estimator was told of it alone (`TruePositions.poses`, each taken
    as seen by every camera), by default the four nominal test-move poses."""
    rig = CameraRig(cameras)
    B = start.shape[0]
    tests, offsets = bound_frames(start, target, settings, gain, tool_only_mm)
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


def blocks(placement: str, runs: int) -> list[tuple[int, range]]:
    """The servo calls of a cell: (group, runs) with the runs of each group of cameras
    (`RANDOM_GROUPS` for random placements, one for the paper's) cut into chunks of at
    most `COUPLED_CHUNK` runs (the cut depends on `runs` alone)."""
    groups = min(RANDOM_GROUPS, runs) if placement == "random" else 1
    edges = np.linspace(0, runs, groups + 1).astype(int)
    return [
        (g, block)
        for g, (a, b) in enumerate(itertools.pairwise(edges))
        if b > a
        for block in plan(int(b - a), COUPLED_CHUNK, int(a))
    ]


def _configs(methods: tuple[str, ...], settings: PaperSettings) -> dict[str, ServoConfig]:
    D = settings.test_move_mm * np.eye(3)
    return {
        m: ServoConfig(
            test_moves_mm=tuple(tuple(float(v) for v in row) for row in D.T),  # type: ignore[misc]
            gain=_gain(m, settings),
            termination=Termination((), MOVES),
            health=None,  # every camera at weight 1: the bounds assume every camera
        )
        for m in methods
    }


def run_block(
    placement: str,
    n_cameras: int,
    noise: float,
    block: tuple[int, range],
    seed: int,
    settings: PaperSettings = REPRODUCED,
    methods: tuple[str, ...] = METHODS,
    curves: bool = False,
) -> CellResult:
    """Every method on the runs of one block (`blocks`): the cameras of its group (drawn
    from the group's generator), the starts, targets and noise of its runs (each run's
    own stream, `experiments.streams`; every method draws the same numbers)."""
    ns = tuple(range(1, MOVES + 1)) if curves else CHECKPOINTS
    g, runs = block
    cameras = cameras_for(placement, n_cameras, settings.camera_distance_mm, generator(seed, g))
    streams = RunStreams(seed, runs)
    configs = _configs(methods, settings)
    residual, status, seconds = {}, {}, {}
    for method in methods:
        rng = streams.generator()  # the same scenario and noise for every method
        scenario = sample_scenario(len(runs), rng, settings.travel_mm, settings.target_spread_mm)
        world = SimWorld(cameras, scenario, noise, rng)
        t0 = time.perf_counter()
        estimator = make_estimator(method, cameras=cameras, kalman=settings.kalman)
        recorder = TruePositions(estimator, world)
        result = servo(world, recorder, configs[method])
        seconds[method] = time.perf_counter() - t0
        positions = [*recorder.positions, world.tool.copy()]
        # every run stopped early: it stays where it is
        positions += [positions[-1]] * (MOVES + 1 - len(positions))
        residual[method] = np.linalg.norm(np.stack(positions) - scenario.target, axis=2)
        status[method] = result.status
    affine, calibrated = _bounds(cameras, scenario.start, scenario.target, noise, settings, ns)
    first = residual[methods[0]]
    included = ~((status[methods[0]] == Status.UNDETERMINED) & np.all(first == first[:1], axis=0))
    return CellResult(residual, status, included, affine, calibrated, seconds)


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
    """Run every method on one cell of `runs` runs (bounds at every n with `curves`):
    its blocks joined."""
    parts = [
        run_block(placement, n_cameras, noise, b, seed, settings, methods, curves)
        for b in blocks(placement, runs)
    ]

    def joined(field: str) -> dict[Any, np.ndarray]:
        first: dict[Any, np.ndarray] = getattr(parts[0], field)
        axis = 1 if field == "residual_mm" else 0
        return {k: np.concatenate([getattr(p, field)[k] for p in parts], axis) for k in first}

    return CellResult(
        joined("residual_mm"),
        joined("status"),
        np.concatenate([p.included for p in parts]),
        joined("affine_mm"),
        joined("calibrated_mm"),
        {m: sum(p.seconds[m] for p in parts) for m in methods},
    )


def first_below(residual: np.ndarray, mm: float) -> np.ndarray:
    """(B,) the first n with residual (MOVES + 1, B) below `mm`, int64 max where never."""
    below = residual < mm
    return np.where(below.any(axis=0), below.argmax(axis=0), np.iinfo(np.int64).max)


class CompareTally:
    """The statistics of one cell (its compare.json rows, bounds and curves), streamed
    over its blocks; exact whatever the blocks (`experiments.chunks`).

    Args:
        runs: the cell's runs.
        methods: the methods of its `CellResult`s.
        curves: also the mean residual after every n and the bounds at every n.
    """

    def __init__(self, runs: int, methods: tuple[str, ...], curves: bool = False) -> None:
        self.methods, self.curves = methods, curves
        self.d = {m: {n: Mean() for n in CHECKPOINTS} for m in methods}
        self.d_order = {m: {n: Quantile(runs, 0.95) for n in CHECKPOINTS} for m in methods}
        self.first = {m: Quantile(runs) for m in methods}
        self.diverged = dict.fromkeys(methods, 0)
        self.seconds = dict.fromkeys(methods, 0.0)
        self.runs = self.undetermined = 0
        self.affine = {n: Mean() for n in CHECKPOINTS}
        self.calibrated = {n: Mean() for n in CHECKPOINTS}
        self.curve = {m: Sum((MOVES + 1,)) for m in methods}
        self.affine_curve, self.calibrated_curve = Sum((MOVES,)), Sum((MOVES,))

    def add(self, cell: CellResult) -> None:
        keep = cell.included
        self.runs += int(keep.sum())
        self.undetermined += int((~keep).sum())
        for m in self.methods:
            r = cell.residual_mm[m]
            for n in CHECKPOINTS:
                self.d[m][n].add(r[n], keep)
                self.d_order[m][n].add(r[n], keep)
            self.first[m].add(first_below(r, GOAL_MM), keep)
            # diverged: stopped as DIVERGED/ABORTED, or ended farther away than it started
            bad = np.isin(cell.status[m], [Status.DIVERGED, Status.ABORTED]) | (r[-1] > r[0])
            self.diverged[m] += int(np.sum(bad & keep))
            self.seconds[m] += cell.seconds[m]
            if self.curves:
                self.curve[m].add(np.where(keep, r, 0.0).T)
        for n in CHECKPOINTS:
            self.affine[n].add(cell.affine_mm[n], keep)
            self.calibrated[n].add(cell.calibrated_mm[n], keep)
        if self.curves:
            ns = range(1, MOVES + 1)
            self.affine_curve.add(np.where(keep, np.stack([cell.affine_mm[n] for n in ns]), 0).T)
            stacked = np.stack([cell.calibrated_mm[n] for n in ns])
            self.calibrated_curve.add(np.where(keep, stacked, 0).T)

    def rows(self, meta: dict[str, Any]) -> tuple[list[dict[str, Any]], dict[str, Any]]:
        """The compare.json rows of the cell and its bounds entry."""
        rows = []
        for m in self.methods:
            moves = self.first[m].median
            rows.append(
                {
                    "method": m,
                    **meta,
                    "d_mean": {str(n): self.d[m][n].mean for n in CHECKPOINTS},
                    "d_p95": {str(n): self.d_order[m][n].percentile(95) for n in CHECKPOINTS},
                    "d_se": {str(n): self.d[m][n].se for n in CHECKPOINTS},
                    # the median first passage; None when more than half the runs never
                    "moves_to_2mm": moves if moves is not None and moves <= MOVES else None,
                    "diverged": self.diverged[m],
                    "runs": self.runs,
                    "undetermined": self.undetermined,
                    "seconds": round(self.seconds[m], 3),
                }
            )
        bounds = {
            **meta,
            "affine": {str(n): self.affine[n].mean for n in CHECKPOINTS},
            "calibrated": {str(n): self.calibrated[n].mean for n in CHECKPOINTS},
        }
        return rows, bounds

    def curve_means(self) -> dict[str, Any]:
        """The figure's curves: each method's mean residual after n = 0..MOVES moves and
        the bounds after n = 1..MOVES frames, over the included runs."""
        n = max(self.runs, 1)
        return {
            "methods": {m: np.asarray(self.curve[m].total) / n for m in self.methods},
            "affine": np.asarray(self.affine_curve.total) / n,
            "calibrated": np.asarray(self.calibrated_curve.total) / n,
        }


def cell_rows(
    cell: CellResult, meta: dict[str, Any]
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """The compare.json rows of one whole cell and its bounds entry."""
    tally = CompareTally(cell.included.size, tuple(cell.residual_mm))
    tally.add(cell)
    return tally.rows(meta)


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
    tasks = [(i, b) for i, (placement, _, _) in enumerate(grid) for b in blocks(placement, runs)]
    bar = progress(tasks, len(tasks), "compare", options.progress)
    for i, cell_blocks in itertools.groupby(bar, key=lambda t: t[0]):
        placement, J, noise = grid[i]
        figure = placement == "paper" and noise == 5.0
        tally = CompareTally(runs, METHODS, figure)
        for _, block in cell_blocks:  # one block at a time, let go once tallied
            tally.add(run_block(placement, J, noise, block, options.seed * 1000 + i, curves=figure))
        r, b = tally.rows({"cameras": J, "placement": placement, "noise_px": noise})
        rows += r
        bounds.append(b)
        if figure:
            curves[J] = tally.curve_means()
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
