"""Evidence for a convergence claim: what this frame's image error says about the goal.

A criterion (d2, d3, the covariance stop) may claim convergence only on a frame that is
evidence for it (`ServoConfig.require_evidence`); `evidence` judges a frame, and the servo
logs it so that criteria evaluated after the fact on one trajectory
(`experiments.paper.cells.stops_on_trajectory`) apply it too.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core.fusion import explained_error, image_error
from ..core.health import CameraMonitor

__all__ = ["SHRINK", "evidence", "removable_error"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

SHRINK = 0.1
"""A converged run has removed at least 90 % of the first frame's removable error (an
approach from 375 mm that removed less has 38 mm or more left, in any geometry)."""


def evidence(
    frame: tuple[FloatArray, FloatArray, FloatArray, FloatArray], removable_first: FloatArray
) -> BoolArray:
    """(B,) whether a frame is evidence that the goal is near; a criterion's claim of
    convergence stands only where it is.

    Args:
        frame: `removable_error` of the frame (removable part, its noise-only rms, the
            cameras' disagreement and its expected rms, px).
        removable_first: (B,) the removable part of the first frame, px.

    The part of z a move can remove (`fusion.explained_error`, the least-squares H ξ of
    the cameras in use; the cameras' disagreement is what no move removes) must have
    shrunk as the correction moves predict — each removes the fraction s of it, so a run
    that arrived has removed nearly all of the first frame's: at least `SHRINK` of it
    must be gone — or to within 3 standard deviations of what the measured pixel noise
    alone would leave; the cameras in use must not disagree by more than 3 standard
    deviations of their noise and model error (a false equilibrium where H ξ = 0 but the
    cameras see the tool in different places: a wrong H, swapped cables, a camera the
    monitor could not single out); and they must determine ξ at all. An arm that barely
    moves, a gain too small for the criterion's step threshold, or a camera whose image
    froze leave the removable error where it was, and a step criterion would take the
    short steps for arrival. (The robot itself is checked after every move: a run whose
    arm disagreed has stopped.)
    """
    removable, floor, disagreement, expected = frame
    shrunk = (removable <= SHRINK * removable_first) | (removable <= 3.0 * floor)
    return shrunk & (disagreement <= 3.0 * expected)


def removable_error(
    H: FloatArray,
    tool_px: FloatArray,
    goal_px: FloatArray,
    weights: FloatArray,
    monitor: CameraMonitor,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """`fusion.explained_error` of a frame for the cameras with `weights` > 0, px, with the
    camera monitor's σ̂ and model tolerance."""
    in_use = weights > 0
    z = image_error(tool_px, goal_px, in_use)
    sigma = np.nan_to_num(monitor.sigma_px, nan=0.0)
    alpha = monitor.settings.model_tolerance
    return explained_error(H, z, in_use.astype(float), sigma, alpha)
