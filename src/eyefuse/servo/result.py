"""What the servo loop returns: the outcome of B runs and its per-iteration record."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..core.health import Decision, HealthEvents
from ..core.status import Status

__all__ = ["IterationLog", "ServoResult"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(frozen=True)
class IterationLog:
    """Per-iteration record, K = the most iterations any run made.

    Rows after a run stopped repeat nothing: its move there is zero and `active` False.

    Attributes:
        z: (K, B, 2J) image error of the cameras in use, px.
        xi: (K, B, 3) fusion coefficients.
        error_mm: (K, B, 3) estimated Cartesian error d_e, mm.
        move_mm: (K, B, 3) commanded correction move, mm.
        weights: (K, B, J) camera weights used.
        tool_px: (K, B, J, 2) observed tool image, px.
        goal_px: (K, B, J, 2) goal image, px.
        active: (K, B) whether the run was still running at that iteration.
        camera_state: (K, B, J) `core.health.CameraState` codes.
        flags: (K, B, J) `core.health.Check` bits raised by the monitor (and by an
            estimator that judges cameras itself: `Check.CALIBRATION`).
        mode: (K, B) int8, the estimator's model for that frame (`Estimate.mode`: the
            perspective estimator's 0 affine, 1 pinhole; -1 for one-model estimators).
        sigma_px: (K, B, J) the monitor's noise estimate σ̂ per camera, px (NaN with
            detection off: the paper's loop estimates no noise).
        held: (K, B) the run held still because its cameras did not determine a move.
        position_mm: (K, B, 3) where the robot reported the tool when the frame was taken
            (after k correction moves and every test move before them), mm.
        evidence: (K, B) the frame was evidence that the goal is near (the image error a
            move can remove had shrunk by 90 % or to within the noise, the cameras agreed);
            a convergence criterion's claim stands only where it was (all True where
            `ServoConfig.require_evidence` is off: not judged).
    """

    z: FloatArray
    xi: FloatArray
    error_mm: FloatArray
    move_mm: FloatArray
    weights: FloatArray
    tool_px: FloatArray
    goal_px: FloatArray
    active: BoolArray
    camera_state: NDArray[np.int8]
    flags: NDArray[np.int8]
    mode: NDArray[np.int8]
    sigma_px: FloatArray
    held: BoolArray
    position_mm: FloatArray
    evidence: BoolArray

    @classmethod
    def empty(cls, n_runs: int, n_cameras: int) -> IterationLog:
        """The log of an approach that stopped before its first iteration (K = 0)."""
        B, J = n_runs, n_cameras

        def none(*shape: int, dtype: type = float) -> Any:
            return np.zeros((0, B, *shape), dtype=dtype)

        return cls(
            z=none(2 * J), xi=none(3), error_mm=none(3), move_mm=none(3), weights=none(J),
            tool_px=none(J, 2), goal_px=none(J, 2), active=none(dtype=bool),
            camera_state=none(J, dtype=np.int8), flags=none(J, dtype=np.int8),
            mode=none(dtype=np.int8), sigma_px=none(J), held=none(dtype=bool), position_mm=none(3),
            evidence=none(dtype=bool),
        )  # fmt: skip


class LogRecorder:
    """Builds an `IterationLog` row by row into preallocated arrays.

    Each field's array is made on its first row (shape and dtype of that row) with room
    for `capacity` rows, doubled when full; `log()` returns the leading rows, exactly
    what stacking the rows would give, without a copy per row or a final stack.
    """

    def __init__(self, capacity: int) -> None:
        self.rows = 0
        self._capacity = max(1, capacity)
        self._arrays: dict[str, NDArray[np.generic]] = {}

    def add(self, **row: NDArray[np.generic]) -> None:
        """Append one iteration: every `IterationLog` field, as a (B, ...) array."""
        if self.rows == self._capacity:
            self._capacity *= 2
            for name, old in self._arrays.items():
                self._arrays[name] = np.empty((self._capacity, *old.shape[1:]), old.dtype)
                self._arrays[name][: self.rows] = old
        for name, value in row.items():
            if name not in self._arrays:
                self._arrays[name] = np.empty(
                    (self._capacity, *np.shape(value)), np.asarray(value).dtype
                )
            self._arrays[name][self.rows] = value
        self.rows += 1

    def log(self, n_runs: int, n_cameras: int) -> IterationLog:
        """The (K, B, ...) log of the K rows added (K = 0: `IterationLog.empty`)."""
        if self.rows == 0:
            return IterationLog.empty(n_runs, n_cameras)
        return IterationLog(**{name: a[: self.rows] for name, a in self._arrays.items()})  # type: ignore[arg-type]


@dataclass(frozen=True)
class ServoResult:
    """The outcome of B runs.

    Attributes:
        status: (B,) `Status` codes (int8).
        iterations: (B,) correction moves made (test moves and iterations held still
            waiting for a camera not counted; I_max counts both).
        trajectory_mm: (T, B, 3) the tool positions the robot reported after every move,
            the start first and the test moves included, base frame, mm (its encoders,
            not vision).
        H: (B, 2J, 3) the fusion matrix in use at the end, px.
        log: the per-iteration record.
        camera_state: (B, J) each camera's `CameraState` at the run's last iteration.
        events: every ISOLATE / READMIT / BLIND decision of the camera monitor.
        reasons: (B,) why a run stopped where a status alone does not say it: which axis
            of the arm disagreed by how much, what would determine an undetermined H;
            "" elsewhere.
    """

    status: NDArray[np.int8]
    iterations: NDArray[np.int64]
    trajectory_mm: FloatArray
    H: FloatArray
    log: IterationLog
    camera_state: NDArray[np.int8]
    events: HealthEvents
    reasons: tuple[str, ...] = ()

    def status_counts(self) -> dict[Status, int]:
        """How many runs ended in each status that occurs, in `Status` order."""
        codes, counts = np.unique(self.status, return_counts=True)
        return {Status(int(c)): int(n) for c, n in zip(codes, counts, strict=True)}

    def estimated_residual_mm(self) -> FloatArray:
        """(B,) |d_e + Δ| after each run's last logged active iteration, mm (NaN: never active).

        The estimated error d_e of that iteration less the correction move Δ then made:
        the estimator's own view of what remains, not the truth (a `SimWorld` knows
        that: `world.residual_mm()`).
        """
        active = self.log.active
        K, B = active.shape
        ran = active.any(axis=0)
        last = np.where(ran, K - 1 - np.argmax(active[::-1], axis=0), 0)
        rows = (last, np.arange(B))
        d = np.linalg.norm(self.log.error_mm[rows] + self.log.move_mm[rows], axis=-1)
        return np.where(ran, d, np.nan)

    def __str__(self) -> str:
        """A few lines: runs, statuses by count, iterations, the estimated residual."""
        B, J = self.camera_state.shape
        counts = ", ".join(f"{s.name} {n}" for s, n in self.status_counts().items())
        lines = [
            f"ServoResult: {B} run{'s' if B != 1 else ''}, {J} camera{'s' if J != 1 else ''}",
            f"  status      {counts}",
            f"  iterations  mean {self.iterations.mean():.1f}, max {self.iterations.max()}",
        ]
        d = self.estimated_residual_mm()
        if np.isfinite(d).any():
            lines.append(
                f"  residual    median {np.nanmedian(d):.2f} mm, max {np.nanmax(d):.2f} mm"
                " (estimated: the last d_e less the last move)"
            )
        return "\n".join(lines)

    def __repr__(self) -> str:
        B, J = self.camera_state.shape
        counts = ", ".join(f"{s.name}: {n}" for s, n in self.status_counts().items())
        return (
            f"<ServoResult runs={B} cameras={J} status={{{counts}}} "
            f"iterations mean={self.iterations.mean():.1f} max={self.iterations.max()}>"
        )

    def statuses(self) -> list[Status]:
        return [Status(int(s)) for s in self.status]

    def count(self, status: Status) -> int:
        return int(np.sum(self.status == status))

    def isolated_at(self) -> NDArray[np.int64]:
        """(B, J) iteration at which each camera was first isolated or found blind, -1 never."""
        B, J = self.camera_state.shape
        return self.events.first((Decision.ISOLATE, Decision.BLIND), B, J)
