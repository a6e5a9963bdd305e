"""The figure of `eyefuse reproduce compare`: residual against moves, with the bounds."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .plots import pyplot, save_figure

__all__ = ["residual_figure"]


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
