"""Figures of fig4, table3 and faults (matplotlib, Agg backend, PNG at 150 dpi)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .plots import pyplot, save_figure

__all__ = ["ApproachTrace", "faults_figure", "fig4_figure", "table3_figure"]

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
