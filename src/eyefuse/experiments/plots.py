"""Every figure of the experiments (matplotlib, Agg backend, PNG at 150 dpi, written
atomically): Figures 1-4, Table 3, faults, compare and selfcal."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._optional import pyplot
from .common import atomic_write

__all__ = [
    "ApproachTrace",
    "approach_figure",
    "covariance_ellipse",
    "end_distribution_figure",
    "faults_figure",
    "fig4_figure",
    "orientation_figure",
    "residual_figure",
    "save_figure",
    "selfcal_figure",
    "table3_figure",
]

PLANES = (("x", "y", 0, 1), ("x", "z", 0, 2), ("y", "z", 1, 2))


def save_figure(fig: Any, path: Path) -> Path:
    """Lay out, write as PNG (150 dpi, atomically, the directory created) and close a figure."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        atomic_write(path, lambda p: fig.savefig(p, dpi=150, format="png"))
    finally:
        pyplot().close(fig)
    return path


def covariance_ellipse(points: np.ndarray, n_std: float = 1.0) -> np.ndarray:
    """(100, 2) outline of the n_std covariance ellipse of (N, 2) points, centred at their mean."""
    mean = points.mean(axis=0)
    values, vectors = np.linalg.eigh(np.cov(points.T))
    t = np.linspace(0, 2 * np.pi, 100)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    return mean + n_std * (circle * np.sqrt(np.maximum(values, 0))) @ vectors.T


def end_distribution_figure(
    end_mm: np.ndarray, path: Path, title: str, groups: np.ndarray | None = None
) -> Path:
    """End positions relative to the target (N, 3), in the three coordinate planes, with
    the 1σ covariance ellipse of each group (one group if `groups` is None)."""
    plt = pyplot()
    groups = np.zeros(len(end_mm), int) if groups is None else groups
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    for ax, (a, b, i, j) in zip(axes, PLANES, strict=True):
        for g in np.unique(groups):
            pts = end_mm[groups == g][:, [i, j]]
            ax.scatter(pts[:, 0], pts[:, 1], s=4, alpha=0.4)
            if len(pts) > 2:
                ell = covariance_ellipse(pts)
                ax.plot(ell[:, 0], ell[:, 1], lw=1.5)
        ax.plot(0, 0, "k+", ms=12)
        ax.set_xlabel(f"{a} [mm]")
        ax.set_ylabel(f"{b} [mm]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    return save_figure(fig, path)


def approach_figure(
    positions_mm: np.ndarray,
    target_mm: np.ndarray,
    tool_px: np.ndarray,
    goal_px: np.ndarray,
    path: Path,
    title: str,
) -> Path:
    """One approach: the 3D path (T, 3) and, per camera, the tool image trace (K, J, 2)
    with the goal images (K, J, 2)."""
    plt = pyplot()
    J = tool_px.shape[1]
    fig = plt.figure(figsize=(4.5 * (J + 1), 4.2))
    ax = fig.add_subplot(1, J + 1, 1, projection="3d")
    ax.plot(*positions_mm[:4].T, "o--", color="tab:orange", label="test moves")
    ax.plot(*positions_mm[3:].T, ".-", color="tab:blue", label="corrections")
    ax.scatter(*target_mm, color="k", marker="x", s=60, label="target")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    ax.legend(loc="upper left", fontsize=8)
    for j in range(J):
        a = fig.add_subplot(1, J + 1, j + 2)
        a.plot(tool_px[:, j, 0], tool_px[:, j, 1], ".-", ms=3, label="tool (measured)")
        a.scatter(
            goal_px[:, j, 0], goal_px[:, j, 1], s=4, color="k", alpha=0.3, label="target (measured)"
        )
        a.invert_yaxis()
        a.set_xlabel("u [px]")
        a.set_ylabel("v [px]")
        a.set_title(f"camera {j + 1}")
        a.set_aspect("equal", adjustable="datalim")
        a.legend(fontsize=8)
    fig.suptitle(title)
    return save_figure(fig, path)


ApproachTrace = tuple[str, np.ndarray, np.ndarray, str, int]
"""(label, positions (T, 3) mm, target (3,) mm, matplotlib format string, index of the
position before the first correction) of one approach."""


def fig4_figure(
    panels: Sequence[tuple[str, Sequence[ApproachTrace]]], path: Path, title: str
) -> Path:
    """One column per failure situation: the path in the x-z plane (top, test moves
    included) and the true distance to the target over the correction iterations
    (bottom, log scale)."""
    plt = pyplot()
    n = len(panels)
    fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 6.8), squeeze=False)
    for col, (name, traces) in enumerate(panels):
        top, bottom = axes[0, col], axes[1, col]
        for label, positions, target, style, first in traces:
            top.plot(positions[:, 0], positions[:, 2], style, ms=2.5, lw=1, label=label)
            distance = np.linalg.norm(positions[first:] - target, axis=1)
            bottom.semilogy(np.arange(len(distance)), distance, style, ms=2.5, lw=1, label=label)
        target = traces[0][2]
        top.plot(target[0], target[2], "k+", ms=12, mew=2)
        top.set_title(name, fontsize=10)
        top.set_xlabel("x [mm]")
        top.set_aspect("equal", adjustable="datalim")
        bottom.set_xlabel("correction iteration")
        bottom.axhline(5.0, color="0.6", lw=0.8, ls=":")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("z [mm]")
    axes[1, 0].set_ylabel("distance to target [mm]")
    axes[1, 0].legend(fontsize=7, loc="upper right")
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, path)


def faults_figure(rows: Sequence[dict[str, Any]], path: Path, threshold_mm: float) -> Path:
    """Mean residual (bar) and 95th percentile (whisker) per mode, detection off vs on,
    and the success rate; the two-healthy-camera baseline as a line."""
    plt = pyplot()
    modes = list(dict.fromkeys(r["mode"] for r in rows))
    by = {(r["mode"], r["detection"]): r for r in rows}
    x = np.arange(len(modes))
    fig, (left, right) = plt.subplots(1, 2, figsize=(13, 4.6))
    for k, (detect, colour) in enumerate(((False, "tab:red"), (True, "tab:blue"))):
        mean = np.array([by[(m, detect)]["d_mean"] for m in modes])
        p95 = np.array([by[(m, detect)]["d_p95"] for m in modes])
        success = np.array([by[(m, detect)]["success_rate"] for m in modes])
        label = "detection on" if detect else "detection off"
        offset = (k - 0.5) * 0.38
        left.bar(x + offset, mean, 0.38, color=colour, alpha=0.8, label=label)
        whisker = [np.zeros_like(p95), np.maximum(p95 - mean, 0.0)]
        left.errorbar(x + offset, mean, yerr=whisker, fmt="none", ecolor="k", elinewidth=0.8,
                      capsize=2)  # fmt: skip
        right.bar(x + offset, success, 0.38, color=colour, alpha=0.8, label=label)
    two = by[("two_healthy", False)]["d_mean"]
    left.axhline(two, color="0.3", ls="--", lw=1, label="two healthy cameras")
    left.set_yscale("log")
    left.set_ylabel("residual d [mm] (bar: mean, whisker: p95)")
    right.set_ylabel(f"success rate (criterion fired, d ≤ {threshold_mm:.0f} mm)")
    right.set_ylim(0, 1.05)
    for ax, where in ((left, "upper left"), (right, "lower left")):
        ax.set_xticks(x)
        ax.set_xticklabels([m.replace("_", "\n") for m in modes], fontsize=8)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8, loc=where, framealpha=0.95)
    fig.suptitle("One failing camera among three (KF, 5p|5mm)")
    return save_figure(fig, path)


def table3_figure(
    cells: Sequence[dict[str, Any]],
    paper: dict[str, tuple[float, float]],
    path: Path,
    title: str,
) -> Path:
    """Residual without and with new test moves per criterion, one panel per noise level,
    the paper's values as black markers."""
    plt = pyplot()
    levels = list(dict.fromkeys(c["noise"] for c in cells))
    criteria = list(paper)
    by = {(c["noise"], c["criterion"], c["new_tests"]): c for c in cells}
    x = np.arange(len(criteria))
    fig, axes = plt.subplots(1, len(levels), figsize=(4.4 * len(levels), 3.8), sharey=True)
    for ax, level in zip(np.atleast_1d(axes), levels, strict=True):
        for k, (new, colour) in enumerate(((False, "tab:orange"), (True, "tab:blue"))):
            d = [by[(level, c, new)]["d"] for c in criteria]
            label = "with new tests" if new else "without"
            ax.bar(x + (k - 0.5) * 0.38, d, 0.38, color=colour, alpha=0.85, label=label)
            ax.plot(x + (k - 0.5) * 0.38, [paper[c][int(new)] for c in criteria], "k_", ms=14,
                    mew=2, label="paper" if new else None)  # fmt: skip
        sigma = by[(level, criteria[0], False)]["noise_px"]
        ax.set_title(f"noise σ = {sigma:.2f} px ({level})", fontsize=10)
        ax.set_xticks(x)
        ax.set_xticklabels(criteria)
        ax.grid(alpha=0.3, axis="y")
    first = np.atleast_1d(axes)[0]
    first.set_ylabel("residual to the goal d [mm]")
    first.legend(fontsize=8)
    fig.suptitle(title, fontsize=11)
    return save_figure(fig, path)


def residual_figure(curves: dict[int, dict[str, Any]], path: Path) -> Path:
    """One panel per camera count: each method's mean true residual after n moves
    (n = 0..K) and the affine / calibrated mean-distance bounds after n frames (n = 1..K).

    Args:
        curves: J -> {"methods": {name: (K + 1,) mm}, "affine": (K,), "calibrated": (K,)}.
        path: the PNG to write.
    """
    plt = pyplot()
    fig, axes = plt.subplots(1, len(curves), figsize=(5.2 * len(curves), 4.4), squeeze=False)
    for ax, (J, c) in zip(axes[0], sorted(curves.items()), strict=True):
        for name, y in c["methods"].items():
            n = np.arange(len(y))
            ax.plot(n[1:], y[1:], lw=2.2 if name.startswith("km-") else 1.2, label=name)
        n = np.arange(1, len(c["affine"]) + 1)
        ax.plot(n, c["affine"], "k--", lw=1.5, label="CRB affine")
        ax.plot(n, c["calibrated"], "k:", lw=1.5, label="CRB calibrated")
        ax.set_yscale("log")
        ax.set_xlabel("correction moves n")
        ax.set_ylabel("mean residual ‖m − g‖ [mm]")
        ax.set_title(f"paper placement, J = {J}, σ = 5 px")
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=8)
    return save_figure(fig, path)


def orientation_figure(
    curves: dict[int, dict[str, Any]], faults: Sequence[dict[str, Any]], path: Path
) -> Path:
    """The orientation study: per camera count, each method's mean true orientation error
    after n turns with the calibrated (and affine) bound at the checkpoints; then the error
    after 50 turns with one of three cameras failing, per failure mode.

    Args:
        curves: J -> {"methods": {name: (K + 1,) deg}, "bound": {n: deg}, optionally
            "affine": {n: deg}}.
        faults: the fault rows (mode, method, angle_mean_deg).
        path: the PNG to write.
    """
    plt = pyplot()
    panels = len(curves) + (1 if faults else 0)
    fig, axes = plt.subplots(1, panels, figsize=(5.2 * panels, 4.4), squeeze=False)
    for ax, (J, c) in zip(axes[0], sorted(curves.items()), strict=False):
        for name, y in c["methods"].items():
            n = np.arange(len(y))
            ax.plot(n[1:], y[1:], lw=2.2 if name.startswith("km-") else 1.2, label=name)
        ns = sorted(c["bound"])
        ax.plot(ns, [c["bound"][n] for n in ns], "ko--", lw=1.2, label="CRB calibrated")
        if "affine" in c:
            ax.plot(ns, [c["affine"][n] for n in ns], "ks:", lw=1.2, label="CRB affine")
        ax.set_yscale("log")
        ax.set_xlabel("correction turns n")
        ax.set_ylabel("mean orientation error [deg]")
        ax.set_title(f"paper placement, J = {J}, σ = √5 px, θ = 20°")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    if faults:
        ax = axes[0][-1]
        modes = list(dict.fromkeys(r["mode"] for r in faults))
        methods = list(dict.fromkeys(r["method"] for r in faults))
        x = np.arange(len(modes))
        width = 0.8 / len(methods)
        for i, m in enumerate(methods):
            y = [
                next(
                    r["angle_mean_deg"]["50"]
                    for r in faults
                    if r["mode"] == mo and r["method"] == m
                )
                for mo in modes
            ]
            ax.bar(x + i * width, y, width, label=m)
        ax.set_xticks(x + 0.4 - width / 2)
        ax.set_xticklabels(modes, rotation=45, ha="right", fontsize=8)
        ax.set_ylabel("mean orientation error after 50 turns [deg]")
        ax.set_title("one of three cameras failing")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def selfcal_figure(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """`reproduce selfcal`: every method's mean residual after 50 moves over the
    calibrated (pinhole) bound, one group of points per cell, with the affine and the
    self-calibration bounds and the issue's 1.1 line.

    Args:
        rows: the cells' rows of selfcal.json (`methods`, `bounds`, the cell's settings).
        path: the PNG to write.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(max(8.0, 0.7 * len(rows)), 4.6))
    x = np.arange(len(rows))
    names = list(rows[0]["methods"]) if rows else []
    for k, name in enumerate(names):
        y = [r["methods"][name]["d_mean"]["50"] / r["bounds"]["calibrated"]["50"] for r in rows]
        style = "o-" if name == "selfcal" else "."
        ax.plot(x + 0.08 * (k - len(names) / 2), y, style, lw=1.0, ms=6, label=name)
    affine = [r["bounds"]["affine"]["50"] / r["bounds"]["calibrated"]["50"] for r in rows]
    ax.plot(x, affine, "k_", ms=14, mew=2, label="CRB affine")
    if rows and "self" in rows[0]["bounds"]:
        own = [r["bounds"]["self"]["50"] / r["bounds"]["calibrated"]["50"] for r in rows]
        ax.plot(x, own, "_", color="tab:purple", ms=14, mew=2, label="CRB self-calibration")
    ax.axhline(1.0, color="k", ls=":", lw=1, label="CRB calibrated")
    ax.axhline(1.1, color="tab:red", ls="--", lw=1, label="1.1 x CRB calibrated")
    ax.set_xticks(x)
    ax.set_xticklabels(
        [f"{r['distance_mm'] / 1000:g} m\n{r['baseline_deg']:g}°\nJ={r['cameras']}\n"
         f"σ={r['noise_px']:g}" for r in rows], fontsize=7,
    )  # fmt: skip
    ax.set_ylabel("mean residual after 50 moves / CRB calibrated")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, ncol=3)
    return save_figure(fig, path)
