"""Figures for the paper experiments (matplotlib, Agg backend, PNG at 150 dpi)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import NotInstalledError

__all__ = [
    "approach_figure",
    "covariance_ellipse",
    "end_distribution_figure",
    "pyplot",
    "save_figure",
]

PLANES = (("x", "y", 0, 1), ("x", "z", 0, 2), ("y", "z", 1, 2))


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, or a NotInstalledError naming the extra."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise NotInstalledError("matplotlib", "cli") from None
    return plt


def save_figure(fig: Any, path: Path) -> Path:
    """Lay out, write as PNG (150 dpi, the directory created) and close a figure."""
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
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
