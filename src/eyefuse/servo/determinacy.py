"""How well the test moves determine H, judged against the measured noise.

`measure_test_moves` makes the test moves (eq. 7) and, where `core.h_quality` finds H not
good enough against the pixel noise the camera monitor measured, makes them again, twice as
long each time (`ServoConfig.test_move_growth`); `rank_watch` judges, every iteration,
whether the cameras in use determine a move — against the measured noise, or against the
paper's fixed threshold `safety.min_conditioning` where growth is off.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..core.h_quality import HQuality, Remedy, judge_h
from ..core.health import CameraMonitor
from ..core.rank import RankWatch
from ..world import Observation
from .config import ServoConfig
from .test_moves import ServoWorld

__all__ = ["measure_test_moves", "min_score", "rank_watch"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def measure_test_moves(
    robot: ServoWorld, monitor: CameraMonitor, config: ServoConfig, runs: BoolArray, k: int
) -> tuple[FloatArray, BoolArray, Observation, BoolArray, HQuality | None, FloatArray]:
    """Make the test moves in `runs` (eq. 7) and calibrate the camera monitor on them;
    where H is not good enough against the measured noise, make them again, longer.

    Returns:
        H (B, 2J, 3) px (per the configured test moves D), the cameras that saw them
        (B, J), the last frame, (B,) the runs where a test move fitted the workspace box
        neither way, the judgement of H (None with `test_move_growth` 0), and (B,) the
        variance of H's entries in units of 2σ² (`ServoConfig.h_noise`, divided by f² where
        H came from test moves f times as long).
    """
    t = robot.test_moves(config.D, runs, config.test_repeats, config.frames_per_pose)
    monitor.calibrate(t.target_px, t.frame_valid, t.H, t.valid, runs, k)
    H, valid, last = t.H, t.valid, t.last
    h_noise = np.full(robot.B, config.h_noise)
    if not config.test_move_growth:
        return H, valid, last, runs & t.failed, None, h_noise
    quality = judge_h(H, valid.astype(float), monitor.sigma_px, h_noise, config.D)
    longest = float(np.linalg.norm(config.D, axis=0).max())
    reach = config.safety.longest_test_move_mm / longest
    for r in range(1, config.test_move_growth + 1):
        redo = runs & (quality.remedy == Remedy.LONGER_MOVES) & (robot.stopped == 0)
        factor = 2.0**r  # ε falls in proportion to the test moves' length
        if not redo.any() or factor > reach:  # (the cap, or no more than `max_pieces`)
            break
        back_to = robot.position.copy()
        longer = robot.test_moves(
            config.D * factor, redo, config.test_repeats, config.frames_per_pose
        )
        robot.move_in_pieces(back_to - robot.position, redo)
        fits = redo & ~longer.failed & (robot.stopped == 0)
        monitor.calibrate(
            longer.target_px, longer.frame_valid, longer.H / factor, longer.valid, fits, k
        )
        H = np.where(fits[:, None, None], longer.H / factor, H)
        valid = np.where(fits[:, None], longer.valid, valid)
        h_noise = np.where(fits, config.h_noise / factor**2, h_noise)
        here = robot.observe()  # the tool is back where these test moves began
        last = last.where(redo, here)
        quality = judge_h(H, valid.astype(float), monitor.sigma_px, h_noise, config.D)
    return H, valid, last, runs & t.failed, quality, h_noise


def rank_watch(
    H: FloatArray, config: ServoConfig, monitor: CameraMonitor, h_noise: FloatArray
) -> RankWatch:
    """Whether the cameras in use determine a move, per run: `determinacy` against the
    fixed `safety.min_conditioning` (`test_move_growth` 0), else `core.h_quality`'s
    judgement against the measured noise (1 determined, 0 not); `h_noise` (B,) is read
    when a run is judged, so new test moves may update it in place."""
    if not config.test_move_growth:
        return RankWatch(H)

    def determined(H: FloatArray, weights: FloatArray, runs: BoolArray) -> FloatArray:
        sigma = monitor.sigma_px[runs]
        quality = judge_h(H, weights, sigma, h_noise[runs], config.D)
        return quality.determined.astype(float)

    return RankWatch(H, determined)


def min_score(config: ServoConfig) -> float:
    """The `rank_watch` score below which a run's cameras do not determine a move."""
    return 0.5 if config.test_move_growth else config.safety.min_conditioning
